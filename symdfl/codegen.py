"""Generated C code for CasADi Functions, compiled once and cached.

The cache lives outside the source tree (``$SYMDFL_CACHE``, default
``~/.cache/symdfl``) and is keyed by the sha256 of ``Function.serialize()``,
the compiler, its flags and the CasADi version.  A library is written to a
temporary name and moved into place with ``os.replace`` (atomic).  Without a C
compiler the Function is used in CasADi's virtual machine, with a warning and
``backend == "vm"`` in the result, never silently.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .errors import CodegenError

log = logging.getLogger(__name__)

#: Compiler flags: -O2 and nothing machine-specific (the cache may be shared).
DEFAULT_FLAGS = ("-O2", "-fPIC", "-shared")


@dataclass(frozen=True)
class Compiled:
    """A Function ready to call: ``backend`` is ``"c"`` (generated code) or ``"vm"``."""

    function: ca.Function
    backend: str
    library: Path | None
    compiled_now: bool
    compile_seconds: float
    code_bytes: int


def cache_dir() -> Path:
    d = Path(os.environ.get("SYMDFL_CACHE", Path.home() / ".cache" / "symdfl"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def compiler() -> str | None:
    """The C compiler to use (``$CC``, else cc or gcc), or None if there is none."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("cc") or shutil.which("gcc")


def cache_key(fun: ca.Function, cc: str, flags: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    h.update(fun.serialize().encode() if isinstance(fun.serialize(), str) else fun.serialize())
    h.update(("\0".join((cc, *flags, ca.__version__))).encode())
    return h.hexdigest()[:32]


def compile_function(fun: ca.Function, *, flags: tuple[str, ...] = DEFAULT_FLAGS) -> Compiled:
    """Generate C for ``fun``, compile it (or reuse the cache) and load it.

    Raises
    ------
    CodegenError
        The compiler failed (its output is in the message) or the library does not load.
    """
    import time
    cc = compiler()
    if cc is None:
        warnings.warn("symdfl: no C compiler found (set CC or install gcc); running "
                      f"{fun.name()} in CasADi's virtual machine, which is much slower",
                      RuntimeWarning, stacklevel=2)
        return Compiled(fun, "vm", None, False, 0.0, 0)
    key = cache_key(fun, cc, flags)
    lib = cache_dir() / f"{fun.name()}_{key}.so"
    if lib.is_file():
        log.debug("codegen cache hit %s", lib)
        return Compiled(ca.external(fun.name(), str(lib)), "c", lib, False, 0.0, 0)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=cache_dir()) as tmp:
        cfile = f"{fun.name()}.c"
        gen = ca.CodeGenerator(cfile, {"with_header": False})
        gen.add(fun)
        cwd_file = gen.generate(tmp + os.sep)
        csrc = Path(cwd_file)
        tmp_lib = Path(tmp) / (lib.name + ".tmp")
        proc = subprocess.run([cc, *flags, str(csrc), "-o", str(tmp_lib), "-lm"],
                              capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise CodegenError(f"compiling {fun.name()} with {cc} {' '.join(flags)} failed:\n"
                               f"{proc.stderr.strip()[:2000]}")
        size = csrc.stat().st_size
        os.replace(tmp_lib, lib)
    dt = time.perf_counter() - t0
    log.info("compiled %s in %.2f s (%d bytes of C)", fun.name(), dt, size)
    try:
        loaded = ca.external(fun.name(), str(lib))
    except RuntimeError as exc:
        raise CodegenError(f"generated library {lib} does not load: {exc}") from None
    return Compiled(loaded, "c", lib, True, dt, size)
