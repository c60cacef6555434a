"""The architecture as a test: layers in data-flow order, no cycles, no private names across
modules, imports inside functions only for heavy third-party packages (with a reason), size
limits, and the README's module list matching the code.  Everything is read from the source
(AST); nothing is imported."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "symdfl"

#: The layers, lowest first.  A module may import only from its own layer or lower ones.
LAYERS = [
    ("errors", "options", "numerics", "parallel", "concurrency", "outputs", "chatter"),
    ("data",),
    ("grid",),
    ("symbolic",),
    ("control",),
    ("certification",),
    ("sim",),
    ("analysis",),
    ("report",),
    ("cli",),
    ("__init__",),                                      # the public API re-exports everything
]
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        out[".".join(["symdfl", *parts]) if parts != ["__init__"] else "symdfl"] = p
    return out


MODULES = _modules()


def _layer(mod: str) -> int:
    parts = mod.split(".")
    key = "__init__" if len(parts) == 1 else parts[1]
    for k, names in enumerate(LAYERS):
        if key in names:
            return k
    raise AssertionError(f"{mod}: not in any layer of LAYERS (add it)")


def _is_package(mod: str) -> bool:
    return MODULES[mod].name == "__init__.py"


def _resolve(mod: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".")
    if not _is_package(mod):
        base = base[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(mod: str):
    """(target module, imported names, node, inside a function) for every import of ``mod``."""
    tree = ast.parse(MODULES[mod].read_text())
    funcs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    inner = {id(n) for f in funcs for n in ast.walk(f) if n is not f}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node, id(node) in inner
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(mod, node)
            names = [a.name for a in node.names]
            sub = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
            if sub:                                      # "from . import rosenbrock"
                for s in sub:
                    yield s, [], node, id(node) in inner
            else:
                yield target, names, node, id(node) in inner


def _internal(target: str) -> str | None:
    """The symdfl module an import refers to (None for third-party and stdlib)."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def _graph() -> dict[str, set[str]]:
    g = {m: set() for m in MODULES}
    for m in MODULES:
        for target, _, _, _ in _imports(m):
            t = _internal(target)
            if t and t != m:
                g[m].add(t)
    return g


def test_every_module_is_in_a_layer():
    for m in MODULES:
        _layer(m)


def test_no_upward_import():
    bad = []
    for m in MODULES:
        for target, _, node, _ in _imports(m):
            t = _internal(target)
            if t and _layer(t) > _layer(m):
                bad.append(f"{m}:{node.lineno} imports {t} (layer {_layer(t)} > {_layer(m)})")
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    """Tarjan's strongly connected components over every import, function-level ones included
    (a package's __init__ importing its own modules is not a cycle)."""
    g = _graph()
    for m in list(g):
        if _is_package(m):                               # __init__ -> its own modules
            g[m] = {t for t in g[m] if not t.startswith(m + ".")}
    index, low, stack, on, comps = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            comps.append(comp)
    for v in g:
        if v not in index:
            strong(v)
    cycles = [sorted(c) for c in comps if len(c) > 1]
    assert not cycles, cycles


def test_no_private_name_across_modules():
    bad = []
    for m in MODULES:
        for target, names, node, _ in _imports(m):
            t = _internal(target)
            if t and t != m:
                bad += [f"{m}:{node.lineno} imports {t}.{n}" for n in names
                        if n.startswith("_") and not n.startswith("__")]
    assert not bad, "\n".join(bad)


def test_function_level_imports_are_heavy_third_party_with_a_reason():
    bad = []
    for m in MODULES:
        lines = MODULES[m].read_text().splitlines()
        for target, _, node, inside in _imports(m):
            if not inside:
                continue
            if _internal(target) or target.startswith("."):
                bad.append(f"{m}:{node.lineno}: symdfl import inside a function ({target})")
                continue
            here, before = lines[node.lineno - 1], lines[node.lineno - 2] if node.lineno > 1 else ""
            if "#" not in here and not before.strip().startswith("#"):
                bad.append(f"{m}:{node.lineno}: import of {target} inside a function without a "
                           f"comment saying why")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("mod", ["proofcheck", "certparse", "lumpedcheck"])
def test_the_checker_uses_the_standard_library_only(mod):
    """proofs/check.py loads the checkers and the reading they share by path with
    ``python -S``: each imports the standard library and, by name, certparse only."""
    tree = ast.parse(MODULES[f"symdfl.certification.{mod}"].read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.module == "certparse" and mod != "certparse":
                continue                        # ".certparse" in the package, "certparse" by path
            assert node.level == 0, f"relative import at line {node.lineno}"
            assert node.module.split(".")[0] in {"__future__", "fractions", "hashlib", "json",
                                                 "pathlib", "sys", "tomllib", "typing", "math"}, node.module
        elif isinstance(node, ast.Import):
            for a in node.names:
                assert a.name.split(".")[0] in {"fractions", "hashlib", "json", "sys", "tomllib",
                                                "math"}, a.name


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_size_limits(mod):
    text = MODULES[mod].read_text()
    n = len(text.splitlines())
    assert n <= MAX_MODULE_LINES, f"{mod}: {n} lines > {MAX_MODULE_LINES}"
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            assert length <= MAX_FUNCTION_LINES, f"{mod}.{node.name}: {length} lines"


def test_readme_architecture_lists_every_module():
    """The README's architecture section has one line per module, in the form
    `` `symdfl/path.py` — what it does``, and exactly the modules of the package."""
    text = (ROOT / "README.md").read_text()
    sec = text.split("## Architecture", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"`(symdfl/[\w/]+\.py)`", sec))
    actual = {str(p.relative_to(ROOT)) for p in PKG.rglob("*.py")}
    assert listed == actual, (f"missing from README: {sorted(actual - listed)}; "
                              f"not in the code: {sorted(listed - actual)}")
