"""Every public function and method documents every parameter, numpydoc style.

Public: a function or class of a symdfl module whose name has no leading underscore, and
the public methods of such classes.  Its docstring must exist and, when it takes
parameters, have a ``Parameters`` section (numpydoc) naming each one (``a, b : type``
groups are allowed).  Read from the source (AST)."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "symdfl"


def _documented(doc: str) -> set[str]:
    """Parameter names of a numpydoc Parameters section."""
    m = re.search(r"^\s*Parameters\s*\n\s*-{3,}\s*\n(.*?)(?:^\s*\n\s*\w[\w ]*\n\s*-{3,}|\Z)", doc,
                  re.S | re.M)
    if not m:
        return set()
    names = set()
    for line in m.group(1).splitlines():
        head = re.match(r"^\s{0,8}([*\w][\w, *]*?)\s*(?::|$)", line)
        if head and not line.startswith(" " * 8):
            names.update(x.strip().lstrip("*") for x in head.group(1).split(","))
    return names


def _params(fn: ast.FunctionDef) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
    return [n for n in names if n not in ("self", "cls")]


def _public_functions():
    for path in sorted(PKG.rglob("*.py")):
        tree = ast.parse(path.read_text())
        rel = path.relative_to(ROOT)
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
                yield f"{rel}:{node.name}", node
            elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                for sub in node.body:
                    if (isinstance(sub, ast.FunctionDef) and not sub.name.startswith("_")
                            and not any(isinstance(d, ast.Name) and d.id in ("property",
                                                                              "cached_property")
                                        for d in sub.decorator_list)):
                        yield f"{rel}:{node.name}.{sub.name}", sub


def test_every_public_function_documents_its_parameters():
    bad = []
    for where, fn in _public_functions():
        doc = ast.get_docstring(fn)
        if not doc:
            bad.append(f"{where}: no docstring")
            continue
        params = _params(fn)
        missing = [p for p in params if p not in _documented(doc)]
        if missing:
            bad.append(f"{where}: undocumented parameter(s) {', '.join(missing)}")
    assert not bad, f"{len(bad)} public functions:\n" + "\n".join(bad)


def test_the_parser_of_this_test_reads_numpydoc():
    doc = """Summary.

    Parameters
    ----------
    a, b : float
        Two.
    c : int
        Three; ``x : y`` in the text is not a parameter.
    *args
        Rest.

    Returns
    -------
    float
    """
    assert _documented(ast.get_docstring(ast.parse(f'def f():\n    """{doc}"""').body[0])) == {
        "a", "b", "c", "args"}
