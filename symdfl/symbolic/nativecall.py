"""Direct calls into a compiled CasADi Function (numpy in, numpy out), and the same interface
for CasADi's virtual machine.

The work buffers of a direct call are per thread, so one compiled Function can be called from
several threads at once.
"""

from __future__ import annotations

import ctypes
import os
import threading
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import CodegenError

_LOCK = threading.Lock()


def _fresh_lock() -> None:
    global _LOCK
    _LOCK = threading.Lock()


os.register_at_fork(after_in_child=_fresh_lock)     # a forked worker gets it unlocked


class NativeCall:
    """Call a compiled Function through its C entry point with numpy buffers (ctypes).

    ``ca.external`` goes through CasADi's DM types: about 35 us per call plus about 35 ns
    per output number to convert back to numpy, which dominated short simulations.  Here
    inputs and outputs are dense column-major numpy arrays passed by pointer.  The work
    arrays are allocated once per thread (a call from another thread gets its own), so
    calls from several threads at once do not share them.  Only dense inputs and outputs
    are supported.

    Parameters
    ----------
    library : Path
        The compiled library.
    fun : casadi.Function
        The Function it was generated from (its name and shapes).
    """

    def __init__(self, library: Path, fun: ca.Function):
        self.lib = ctypes.CDLL(str(library))
        name = fun.name()
        self.f = getattr(self.lib, name)
        self.f.restype = ctypes.c_int
        szs = [ctypes.c_longlong() for _ in range(4)]
        getattr(self.lib, f"{name}_work")(*[ctypes.byref(s) for s in szs])
        self.sizes = tuple(int(s.value) for s in szs)
        if hasattr(self.lib, f"{name}_incref"):
            getattr(self.lib, f"{name}_incref")()
        self._checkout = getattr(self.lib, f"{name}_checkout", None)
        self.shape_in = [fun.size_in(i) for i in range(fun.n_in())]
        self.shape_out = [fun.size_out(i) for i in range(fun.n_out())]
        for i in range(fun.n_in()):
            if not fun.sparsity_in(i).is_dense():
                raise CodegenError(f"{name}: input {i} is sparse; NativeCall needs dense inputs")
        for i in range(fun.n_out()):
            if not fun.sparsity_out(i).is_dense():
                raise CodegenError(f"{name}: output {i} is sparse; NativeCall needs dense outputs")
        self.name = name
        self._local = threading.local()
        self._n_in = [r * c for r, c in self.shape_in]
        sizes = [r * c for r, c in self.shape_out]
        self._out = [(int(o), int(o) + sz, shp) for o, sz, shp in
                     zip(np.cumsum([0] + sizes[:-1]), sizes, self.shape_out)]
        self._out_total = max(sum(sizes), 1)

    def _buffers(self):
        b = getattr(self._local, "b", None)
        if b is None:
            n_arg, n_res, n_iw, n_w = self.sizes
            with _LOCK:
                mem = int(self._checkout()) if self._checkout is not None else 0
            iw, w = np.zeros(max(n_iw, 1), dtype=np.int64), np.zeros(max(n_w, 1))
            b = (iw, w, (ctypes.c_void_p * max(n_arg, 1))(), (ctypes.c_void_p * max(n_res, 1))(),
                 ctypes.c_int(mem), ctypes.c_void_p(iw.ctypes.data), ctypes.c_void_p(w.ctypes.data))
            self._local.b = b
        return b

    def __call__(self, *inputs):
        _, _, arg, res, mem, iw_p, w_p = self._buffers()
        keep = []
        for i, (a, size) in enumerate(zip(inputs, self._n_in, strict=True)):
            if not (type(a) is np.ndarray and a.dtype == np.float64 and a.flags.f_contiguous
                    and a.size == size):
                # anything else: as a column-major array of this shape (a wrong size raises)
                a = np.asfortranarray(np.asarray(a, dtype=float).reshape(self.shape_in[i], order="F"))
                keep.append(a)
            arg[i] = _address(a)
        block = np.empty(self._out_total)           # the outputs: views of one block
        base = _address(block)
        for i, (o, _, _) in enumerate(self._out):
            res[i] = base + 8 * o
        rc = self.f(arg, res, iw_p, w_p, mem)
        if rc != 0:
            raise CodegenError(f"{self.name}: generated code returned {rc}")
        return [block[o:e].reshape(shp, order="F") for o, e, shp in self._out]


def _address(a: np.ndarray) -> int:
    """The address of a contiguous array's data (through the buffer protocol: ``a.ctypes.data``
    costs 1.4 us, a third of a small Function's call; read-only, empty or F-ordered 2-D
    arrays take that way)."""
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))
    except (TypeError, ValueError, BufferError):
        return a.ctypes.data


def numpy_call(f: ca.Function):
    """``f`` called with numpy arguments, returning a list of numpy arrays (the VM backend).

    Parameters
    ----------
    f : casadi.Function
        The Function.
    """
    single = f.n_out() == 1

    def call(*args):
        out = f(*args)
        return [np.asarray(out)] if single else [np.asarray(v) for v in out]
    return call
