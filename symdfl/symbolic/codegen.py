"""Generated C code for CasADi Functions, compiled once and cached.

The cache lives outside the source tree (``$SYMDFL_CACHE``, default
``~/.cache/symdfl``) and is keyed by the sha256 of the generated C code,
the compiler, its flags and the CasADi version.  A library is written to a
temporary name and moved into place with ``os.replace`` (atomic), beside a
``.sha256`` file with its checksum: a cached library whose bytes do not match
(truncated, corrupted) is rebuilt, never loaded.  A cache directory that cannot
be used (read-only, a file, not creatable) is replaced by a temporary one for
this process, with one warning.  Without a C compiler the Function runs in
CasADi's virtual machine, with one warning and ``backend == "vm"`` in the
result, never silently.

The direct C calls (:class:`NativeCall`) keep their work buffers per thread, so
one compiled Function can be called from several threads at once.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..errors import CodegenError
from .nativecall import NativeCall

log = logging.getLogger(__name__)

#: Compiler flags: -O2 and nothing machine-specific (the cache may be shared).
DEFAULT_FLAGS = ("-O2", "-fPIC", "-shared")

_WARNED: set[str] = set()
_LOCK = threading.Lock()


def _fresh_lock() -> None:
    global _LOCK
    _LOCK = threading.Lock()


os.register_at_fork(after_in_child=_fresh_lock)     # a forked worker gets it unlocked
_FALLBACK_DIR: list[Path] = []


def _warn_once(key: str, message: str) -> None:
    with _LOCK:
        if key in _WARNED:
            return
        _WARNED.add(key)
    warnings.warn(message, RuntimeWarning, stacklevel=3)


@dataclass(frozen=True)
class Compiled:
    """A Function ready to call: ``backend`` is ``"c"`` (generated code) or ``"vm"``."""

    function: ca.Function
    backend: str
    library: Path | None
    compiled_now: bool
    compile_seconds: float
    code_bytes: int
    source: ca.Function | None = None

    def native(self) -> "NativeCall | None":
        """A direct C call (numpy in, numpy out), or None on the VM backend."""
        if self.library is None or self.source is None:
            return None
        return NativeCall(self.library, self.source)


def _usable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=d, prefix=".probe", delete=True)
        probe.close()
        return True
    except OSError:
        return False


def cache_dir() -> Path:
    """The code cache directory, created: ``$SYMDFL_CACHE`` (empty: unset), default
    ``~/.cache/symdfl``; one that cannot be written is replaced by a temporary directory
    for this process, with one warning."""
    env = os.environ.get("SYMDFL_CACHE", "").strip()
    d = Path(env).expanduser() if env else Path.home() / ".cache" / "symdfl"
    if _usable(d):
        return d.resolve()
    with _LOCK:
        if not _FALLBACK_DIR:
            _FALLBACK_DIR.append(Path(tempfile.mkdtemp(prefix="symdfl-cache-")))
        tmp = _FALLBACK_DIR[0]
    _warn_once(f"cache:{d}", f"symdfl: code cache {d} is not a writable directory; using "
                             f"{tmp} for this process (set SYMDFL_CACHE to a writable directory)")
    return tmp


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _cached_library(lib: Path) -> bool:
    """Whether ``lib`` is in the cache whole: its checksum file matches its bytes.  A library
    that does not match is removed (it is rebuilt)."""
    sig = lib.with_name(lib.name + ".sha256")
    try:
        if not lib.is_file():
            return False
        if sig.is_file() and sig.read_text().strip() == _sha256(lib):
            return True
    except OSError:
        pass
    (log.warning if sig.exists() else log.info)(
        "codegen cache: %s %s; rebuilding", lib,
        "does not match its checksum" if sig.exists() else "has no checksum")
    for p in (lib, sig):
        try:
            p.unlink()
        except OSError:
            pass
    return False


def compiler() -> str | None:
    """The C compiler to use (``$CC``, else cc or gcc), or None if there is none."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("cc") or shutil.which("gcc")


@functools.lru_cache(maxsize=8)
def compiler_id(cc: str) -> str:
    """The compiler's first line of ``--version`` (its identity in the cache key), or its path.

    Parameters
    ----------
    cc : str
        The compiler's path.
    """
    try:
        p = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return cc
    return (p.stdout.splitlines() or [cc])[0]


def generated_code(fun: ca.Function | list) -> str:
    """The C code CasADi generates for ``fun`` (what is compiled, and what the cache key hashes).

    Parameters
    ----------
    fun : casadi.Function or list of casadi.Function
        The Function, or several generated into one file (a Function they share, such as the
        step inside several roll-outs, is generated once).
    """
    funs = fun if isinstance(fun, list) else [fun]
    gen = ca.CodeGenerator(f"{funs[0].name()}.c", {"with_header": False})
    for f in funs:
        gen.add(f)
    return gen.dump()


def cache_key(code: str, cc: str, flags: tuple[str, ...], extra: str = "") -> str:
    """The cache key of generated code: sha256 of the C code (a deterministic rendering of the
    expressions: hashing it instead of the Function's serialization took 0.04 s instead of
    1.5 s and 204 MB at 100 machines), the compiler (path and version), the flags, the platform
    (system, machine), the CasADi version and ``extra`` (the simulator's baked options): a
    cache shared by several machines (Dask workers on a network file system) never loads a
    library built elsewhere.

    Parameters
    ----------
    code : str
        The generated C code (:func:`generated_code`).
    cc : str
        The compiler's path.
    flags : tuple of str
        The compiler flags.
    extra : str
        Anything else the code depends on.

    Returns
    -------
    str
        32 hex digits.
    """
    h = hashlib.sha256(code.encode())
    h.update(("\0".join((cc, compiler_id(cc), *flags, platform.system(), platform.machine(),
                          ca.__version__, extra))).encode())
    return h.hexdigest()[:32]


def compile_function(fun: ca.Function, *, flags: tuple[str, ...] = DEFAULT_FLAGS,
                     key_extra: str = "") -> Compiled:
    """Generate C for ``fun``, compile it (or reuse the cache) and load it.

    Parameters
    ----------
    fun : casadi.Function
        The Function to compile.
    flags : tuple of str
        Compiler flags (part of the cache key).
    key_extra : str
        More text for the cache key (the simulator's baked options).

    Returns
    -------
    Compiled

    Raises
    ------
    CodegenError
        The compiler failed (its output is in the message) or the library does not load.
    """
    return compile_functions([fun], flags=flags, key_extra=key_extra)[0]


def compile_functions(funs: list, *, flags: tuple[str, ...] = DEFAULT_FLAGS,
                      key_extra: str = "", sources: tuple[str, ...] = ()) -> list:
    """Generate C for several Functions into one file, compile it once (or reuse the cache) and
    load each.  Roll-outs of one step share its code: an RK4 integrator of 100 machines (two
    roll-outs and the step) took 11.5 s as three libraries.

    Parameters
    ----------
    funs : list of casadi.Function
        The Functions (distinct names).
    flags : tuple of str
        Compiler flags (part of the cache key).
    key_extra : str
        More text for the cache key (the simulator's baked options).
    sources : tuple of str
        Hand-written C appended to the generated code (hashed with it): the definitions of
        external Functions the Functions call (:mod:`symdfl.sim.blocklu`).

    Returns
    -------
    list of Compiled
        In the order of ``funs``.

    Raises
    ------
    CodegenError
        The compiler failed (its output is in the message) or the library does not load.
    """
    names = [f.name() for f in funs]
    if not names or len(set(names)) != len(names):
        raise CodegenError(f"compile_functions: needs one or more Functions of distinct names, "
                           f"got {names}")
    cc = compiler()
    if cc is None:
        _warn_once("nocc", "symdfl: no C compiler found (set CC or install gcc); running the "
                           "generated functions in CasADi's virtual machine, which is much slower")
        return [Compiled(f, "vm", None, False, 0.0, 0) for f in funs]
    name = funs[0].name()
    code = generated_code(list(funs)) + "".join(sources)
    lib, now, dt, size = _build(name, code, cc, flags, key_extra)
    what = "generated library" if now else "cached library"
    return [Compiled(_load(f, lib, what), "c", lib, now, dt, size, f) for f in funs]


def compile_source(name: str, code: str, *, flags: tuple[str, ...] = DEFAULT_FLAGS) -> Path:
    """Compile hand-written C (``code``, with CasADi's external entry points) into the cache,
    or find it there: the library's path, for :func:`casadi.external`.

    Parameters
    ----------
    name : str
        The library's name (a prefix of its file name).
    code : str
        The C source.
    flags : tuple of str
        Compiler flags (part of the cache key).

    Raises
    ------
    CodegenError
        There is no C compiler, or it failed.
    """
    cc = compiler()
    if cc is None:
        raise CodegenError(f"compiling {name}: no C compiler found (set CC or install gcc)")
    return _build(name, code, cc, flags, "source")[0]


def _build(name: str, code: str, cc: str, flags: tuple, key_extra: str):
    """(library, compiled now, seconds, bytes of C) of ``code``, from the cache or compiled
    into it (written to a temporary name and moved into place, with its checksum)."""
    key = cache_key(code, cc, flags, key_extra)
    root = cache_dir()
    lib = root / f"{name}_{key}.so"
    if _cached_library(lib):
        log.debug("codegen cache hit %s", lib)
        return lib, False, 0.0, 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        csrc = Path(tmp) / f"{name}.c"
        csrc.write_text(code)                       # exactly the code the key hashes
        tmp_lib = Path(tmp) / (lib.name + ".tmp")
        proc = subprocess.run([cc, *flags, str(csrc), "-o", str(tmp_lib), "-lm"],
                              capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise CodegenError(f"compiling {name} with {cc} {' '.join(flags)} failed:\n"
                               f"{proc.stderr.strip()[:2000]}")
        size = csrc.stat().st_size
        tmp_sig = Path(tmp) / (lib.name + ".sha256")
        tmp_sig.write_text(_sha256(tmp_lib) + "\n")
        os.replace(tmp_lib, lib)
        os.replace(tmp_sig, lib.with_name(lib.name + ".sha256"))
    dt = time.perf_counter() - t0
    log.info("compiled %s in %.2f s (%d bytes of C)", name, dt, size)
    return lib, True, dt, size


def _load(fun: ca.Function, lib: Path, what: str) -> ca.Function:
    try:
        return ca.external(fun.name(), str(lib))
    except RuntimeError as exc:
        raise CodegenError(f"{what} {lib} does not load: {exc}") from None
