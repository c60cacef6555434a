"""Generated C code for CasADi Functions, compiled once and cached.

The cache lives outside the source tree (``$SYMDFL_CACHE``, default
``~/.cache/symdfl``) and is keyed by the sha256 of ``Function.serialize()``,
the compiler, its flags and the CasADi version.  A library is written to a
temporary name and moved into place with ``os.replace`` (atomic).  Without a C
compiler the Function is used in CasADi's virtual machine, with a warning and
``backend == "vm"`` in the result, never silently.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import CodegenError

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
    source: ca.Function | None = None

    def native(self) -> "NativeCall | None":
        """A direct C call (numpy in, numpy out), or None on the VM backend."""
        if self.library is None or self.source is None:
            return None
        return NativeCall(self.library, self.source)


def cache_dir() -> Path:
    """The code cache directory (``$SYMDFL_CACHE``, default ``~/.cache/symdfl``), created."""
    d = Path(os.environ.get("SYMDFL_CACHE", Path.home() / ".cache" / "symdfl"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def compiler() -> str | None:
    """The C compiler to use (``$CC``, else cc or gcc), or None if there is none."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("cc") or shutil.which("gcc")


def cache_key(fun: ca.Function, cc: str, flags: tuple[str, ...], extra: str = "") -> str:
    """The cache key of a Function: sha256 of its serialization, the compiler, the flags, the
    CasADi version and ``extra`` (the simulator's baked options).

    Parameters
    ----------
    fun : casadi.Function
        The Function.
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
    h = hashlib.sha256()
    ser = fun.serialize()
    h.update(ser.encode() if isinstance(ser, str) else ser)
    h.update(("\0".join((cc, *flags, ca.__version__, extra))).encode())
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
    cc = compiler()
    if cc is None:
        warnings.warn("symdfl: no C compiler found (set CC or install gcc); running "
                      f"{fun.name()} in CasADi's virtual machine, which is much slower",
                      RuntimeWarning, stacklevel=2)
        return Compiled(fun, "vm", None, False, 0.0, 0)
    key = cache_key(fun, cc, flags, key_extra)
    lib = cache_dir() / f"{fun.name()}_{key}.so"
    if lib.is_file():
        log.debug("codegen cache hit %s", lib)
        return Compiled(ca.external(fun.name(), str(lib)), "c", lib, False, 0.0, 0, fun)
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
    return Compiled(loaded, "c", lib, True, dt, size, fun)


class NativeCall:
    """Call a compiled Function through its C entry point with numpy buffers (ctypes).

    ``ca.external`` goes through CasADi's DM types: about 35 us per call plus about 35 ns
    per output number to convert back to numpy, which dominated short simulations.  Here
    inputs and outputs are dense column-major numpy arrays passed by pointer; the work
    arrays are allocated once.  Only dense inputs and outputs are supported.
    """

    def __init__(self, library: Path, fun: ca.Function):
        self._np, self._ct = np, ctypes
        self.lib = ctypes.CDLL(str(library))
        name = fun.name()
        self.f = getattr(self.lib, name)
        self.f.restype = ctypes.c_int
        szs = [ctypes.c_longlong() for _ in range(4)]
        getattr(self.lib, f"{name}_work")(*[ctypes.byref(s) for s in szs])
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in szs)
        for k in ("incref",):
            if hasattr(self.lib, f"{name}_{k}"):
                getattr(self.lib, f"{name}_{k}")()
        self.mem = int(getattr(self.lib, f"{name}_checkout")()) if hasattr(self.lib, f"{name}_checkout") else 0
        self.iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self.w = np.zeros(max(n_w, 1))
        self.arg = (ctypes.c_void_p * max(n_arg, 1))()
        self.res = (ctypes.c_void_p * max(n_res, 1))()
        self.shape_in = [fun.size_in(i) for i in range(fun.n_in())]
        self.shape_out = [fun.size_out(i) for i in range(fun.n_out())]
        for i in range(fun.n_in()):
            if not fun.sparsity_in(i).is_dense():
                raise CodegenError(f"{name}: input {i} is sparse; NativeCall needs dense inputs")
        for i in range(fun.n_out()):
            if not fun.sparsity_out(i).is_dense():
                raise CodegenError(f"{name}: output {i} is sparse; NativeCall needs dense outputs")
        self.name = name

    def __call__(self, *inputs):
        np, ct = self._np, self._ct
        keep = []
        for i, (a, shp) in enumerate(zip(inputs, self.shape_in, strict=True)):
            arr = np.asfortranarray(np.broadcast_to(np.asarray(a, dtype=float).reshape(shp, order="F"), shp))
            keep.append(arr)
            self.arg[i] = arr.ctypes.data
        outs = [np.empty(shp, order="F") for shp in self.shape_out]
        for i, o in enumerate(outs):
            self.res[i] = o.ctypes.data
        rc = self.f(self.arg, self.res, self.iw.ctypes.data_as(ct.c_void_p),
                    self.w.ctypes.data_as(ct.c_void_p), ct.c_int(self.mem))
        if rc != 0:
            raise CodegenError(f"{self.name}: generated code returned {rc}")
        return outs


def numpy_call(f: ca.Function):
    """``f`` called with numpy arguments, returning numpy arrays (the VM backend).

    Parameters
    ----------
    f : casadi.Function
        The Function.
    """
    def call(*args):
        return [np.asarray(v) for v in f(*args)]
    return call
