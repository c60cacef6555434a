"""A sparse LU of the bus network's matrix in 2 x 2 blocks, factorized once per Rodas4 attempt.

Rodas4's sparse solve (:func:`symdfl.sim.netsolve.sparse_network_solver`) solves H v = r six
times per attempt with one matrix H: the bus admittance matrix in real form with a 2 x 2
update at each machine's bus, 2 x buses rows, in blocks [[Re, -Im], [Im, Re]]-like per bus
pair.  CasADi's sparse QR factorized H again for each of the six (``ca.solve`` has no
factorization to share between calls), and the QR's fill is that of Cholesky of HᵀH: on the
synthetic ring at n = 100 (400 rows, 2,664 nonzeros) 5,952 nonzeros in R and 3,406 in V.

Here H is factorized once per attempt by a block LU in a minimum-degree order of the buses
(no pivoting: the blocks of an admittance matrix with shunts are diagonally dominant, and the
attempt's residual test, ``LU_RESIDUAL`` in :mod:`.rosenbrock`, rejects a step whose solve is
not accurate): 407 off-diagonal blocks of L and 1,431 block updates at n = 100, 64,123 at
n = 500.  The factorization and the solve are C functions written here for the pattern (its
index arrays as static data, loops over them: the code grows like the pattern, not like the
operations written out), compiled once into the code cache and loaded as CasADi external
Functions; the roll-out's generated code calls them and is compiled with their source.

Without a C compiler there are no such functions (:func:`block_lu` returns None) and the
solve stays CasADi's QR, in its virtual machine.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..concurrency import locked_cache
from ..symbolic import codegen


@dataclass(frozen=True)
class BlockLU:
    """The block LU of one pattern: ``factor(h) -> lu`` (h: H's nonzeros in CasADi's order),
    ``solve(lu, b) -> H⁻¹ b`` (b: 2 x buses, the real parts first), both CasADi external
    Functions, and ``source``, their C code (what the roll-out is compiled with)."""

    factor: ca.Function
    solve: ca.Function
    source: str
    buses: int
    slots: int
    updates: int


def elimination(buses: int, edges) -> tuple[list, list]:
    """A minimum-degree order of the buses (ties: the lowest index) and, in that order, each
    pivot's neighbours eliminated after it in the filled graph (sorted).

    Parameters
    ----------
    buses : int
        The number of buses.
    edges : iterable of (int, int)
        The pattern's bus pairs (either order; the diagonal is ignored).
    """
    g = [set() for _ in range(buses)]
    for i, j in edges:
        if i != j:
            g[i].add(j)
            g[j].add(i)
    alive, order, later = set(range(buses)), [], []
    while alive:
        k = min(alive, key=lambda v: (len(g[v]), v))
        nk = sorted(g[k])
        for a in nk:
            g[a] |= g[k]
            g[a].discard(a)
            g[a].discard(k)
        alive.discard(k)
        order.append(k)
        later.append(nk)
    return order, later


def plan(buses: int, sparsity: ca.Sparsity) -> dict:
    """The index arrays of the factorization and the solve for H's ``sparsity`` (2 x buses
    square): slots (one 2 x 2 block each: the buses' diagonal blocks first, then every pair
    of the filled pattern), the map of H's nonzeros into them, and per pivot its later
    neighbours, their L and U slots and the slots their updates go to.

    Parameters
    ----------
    buses : int
        The number of buses.
    sparsity : casadi.Sparsity
        H's pattern.
    """
    rows, cols = sparsity.get_triplet()
    br, bc = np.asarray(rows) % buses, np.asarray(cols) % buses
    order, later = elimination(buses, zip(br.tolist(), bc.tolist()))
    slot = {(i, i): i for i in range(buses)}

    def at(i, j):
        return slot.setdefault((i, j), len(slot))
    for k, nk in zip(order, later):
        for i in nk:
            at(i, k)
            at(k, i)
            for j in nk:
                at(i, j)
    pos = (np.asarray(rows) >= buses) + 2 * (np.asarray(cols) >= buses)
    hmap = [4 * slot[(int(i), int(j))] + int(q) for i, j, q in zip(br, bc, pos)]
    ptr = np.cumsum([0] + [len(nk) for nk in later]).tolist()
    uptr = np.cumsum([0] + [len(nk) ** 2 for nk in later]).tolist()
    return {"hmap": hmap, "piv": order, "nptr": ptr, "uptr": uptr,
            "nbus": [i for nk in later for i in nk],
            "lslot": [slot[(i, k)] for k, nk in zip(order, later) for i in nk],
            "uslot": [slot[(k, i)] for k, nk in zip(order, later) for i in nk],
            "upd": [slot[(i, j)] for nk in later for i in nk for j in nk],
            "slots": len(slot), "buses": buses, "nnz": len(hmap)}


def _array(name: str, values) -> str:
    body = ",".join(map(str, values)) or "0"
    return f"static const casadi_int {name}[{max(len(values), 1)}] = {{{body}}};\n"


def c_source(name: str, p: dict) -> str:
    """The C code of ``<name>_factor`` and ``<name>_solve`` for the plan ``p`` (:func:`plan`),
    with the entry points CasADi's ``external`` loads (inputs and outputs dense columns).

    Parameters
    ----------
    name : str
        The functions' prefix (a C identifier).
    p : dict
        The plan.
    """
    nb, ns, nnz = p["buses"], p["slots"], p["nnz"]
    a = "".join(_array(f"{name}_{k}", p[k]) for k in ("hmap", "piv", "nptr", "nbus", "lslot",
                                                       "uslot", "uptr", "upd"))
    return _HEADER + a + _BODY.replace("NAME", name).replace("NBUS", str(nb)).replace(
        "NSLOT", str(ns)).replace("NNZ", str(nnz)) + _entry(name, "factor", [nnz], 4 * ns) \
        + _entry(name, "solve", [4 * ns, 2 * nb], 2 * nb)


def _entry(name: str, fun: str, sizes_in: list, size_out: int) -> str:
    """The metadata functions of one external (dense column inputs and output, no work)."""
    f = f"{name}_{fun}"
    sp = "".join(f"static const casadi_int {f}_s{k}[3] = {{{m}, 1, 1}};\n"
                 for k, m in enumerate([*sizes_in, size_out]))
    cases = "".join(f"    case {k}: return {f}_s{k};\n" for k in range(len(sizes_in)))
    return (sp + f"casadi_int {f}_n_in(void) {{ return {len(sizes_in)}; }}\n"
            f"casadi_int {f}_n_out(void) {{ return 1; }}\n"
            f"const casadi_int* {f}_sparsity_in(casadi_int i) {{\n  switch (i) {{\n{cases}"
            f"    default: return 0;\n  }}\n}}\n"
            f"const casadi_int* {f}_sparsity_out(casadi_int i) {{ return i == 0 ? "
            f"{f}_s{len(sizes_in)} : 0; }}\n"
            f"int {f}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, "
            f"casadi_int *sz_w) {{\n  if (sz_arg) *sz_arg = {len(sizes_in)};\n  if (sz_res) "
            f"*sz_res = 1;\n  if (sz_iw) *sz_iw = 0;\n  if (sz_w) *sz_w = 0;\n  return 0;\n}}\n")


_HEADER = """
/* symdfl: block LU of the bus network's matrix (symdfl/sim/blocklu.py) */
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
"""

# 2 x 2 blocks are column-major [a0 a2; a1 a3]; bus i's two rows are i and NBUS + i.
_BODY = """
int NAME_factor(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const casadi_real* h = arg[0];
  casadi_real* a = res[0];
  casadi_int i, p, q, r, k;
  if (!a) return 0;
  for (i = 0; i < 4 * NSLOT; ++i) a[i] = 0;
  if (h) for (i = 0; i < NNZ; ++i) a[NAME_hmap[i]] = h[i];
  for (p = 0; p < NBUS; ++p) {
    casadi_real *D = a + 4 * NAME_piv[p], det, t0, t1, t2, t3;
    det = D[0] * D[3] - D[2] * D[1];
    t0 = D[3] / det; t1 = -D[1] / det; t2 = -D[2] / det; t3 = D[0] / det;
    D[0] = t0; D[1] = t1; D[2] = t2; D[3] = t3;
    for (q = NAME_nptr[p]; q < NAME_nptr[p + 1]; ++q) {
      casadi_real *L = a + 4 * NAME_lslot[q], l0 = L[0], l1 = L[1], l2 = L[2], l3 = L[3];
      L[0] = l0 * t0 + l2 * t1; L[1] = l1 * t0 + l3 * t1;
      L[2] = l0 * t2 + l2 * t3; L[3] = l1 * t2 + l3 * t3;
    }
    k = NAME_uptr[p];
    for (q = NAME_nptr[p]; q < NAME_nptr[p + 1]; ++q) {
      const casadi_real *L = a + 4 * NAME_lslot[q];
      for (r = NAME_nptr[p]; r < NAME_nptr[p + 1]; ++r, ++k) {
        const casadi_real *U = a + 4 * NAME_uslot[r];
        casadi_real *T = a + 4 * NAME_upd[k];
        T[0] -= L[0] * U[0] + L[2] * U[1]; T[1] -= L[1] * U[0] + L[3] * U[1];
        T[2] -= L[0] * U[2] + L[2] * U[3]; T[3] -= L[1] * U[2] + L[3] * U[3];
      }
    }
  }
  return 0;
}

int NAME_solve(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const casadi_real *a = arg[0], *b = arg[1];
  casadi_real* y = res[0];
  casadi_real zero = 0;
  casadi_int i, p, q, k;
  if (!y) return 0;
  for (i = 0; i < 2 * NBUS; ++i) y[i] = b ? b[i] : 0;
  if (!a) {                                   /* an all-zero matrix: singular */
    for (i = 0; i < 2 * NBUS; ++i) y[i] = zero / zero;
    return 0;
  }
  for (p = 0; p < NBUS; ++p) {                /* forward: L (unit block diagonal) */
    casadi_real x0, x1;
    k = NAME_piv[p]; x0 = y[k]; x1 = y[NBUS + k];
    for (q = NAME_nptr[p]; q < NAME_nptr[p + 1]; ++q) {
      const casadi_real *L = a + 4 * NAME_lslot[q];
      i = NAME_nbus[q];
      y[i] -= L[0] * x0 + L[2] * x1; y[NBUS + i] -= L[1] * x0 + L[3] * x1;
    }
  }
  for (p = NBUS - 1; p >= 0; --p) {           /* backward: U, its diagonal blocks inverted */
    const casadi_real *D;
    casadi_real s0, s1;
    k = NAME_piv[p]; s0 = y[k]; s1 = y[NBUS + k];
    for (q = NAME_nptr[p]; q < NAME_nptr[p + 1]; ++q) {
      const casadi_real *U = a + 4 * NAME_uslot[q];
      i = NAME_nbus[q];
      s0 -= U[0] * y[i] + U[2] * y[NBUS + i]; s1 -= U[1] * y[i] + U[3] * y[NBUS + i];
    }
    D = a + 4 * k;
    y[k] = D[0] * s0 + D[2] * s1; y[NBUS + k] = D[1] * s0 + D[3] * s1;
  }
  return 0;
}
"""


def block_lu(buses: int, sparsity_key: tuple) -> BlockLU | None:
    """The block LU for H's pattern (``sparsity_key``: (rows, colind) of its
    :class:`casadi.Sparsity`, 2 x buses square), compiled into the code cache; None
    without a C compiler.

    Parameters
    ----------
    buses : int
        The number of buses.
    sparsity_key : tuple
        (row indices, column pointers) of H's pattern, as tuples.
    """
    if codegen.compiler() is None:
        return None
    return _compiled(buses, sparsity_key)


@locked_cache(maxsize=16)
def _compiled(buses: int, sparsity_key: tuple) -> BlockLU:
    row, colind = sparsity_key
    sp = ca.Sparsity(2 * buses, 2 * buses, list(colind), list(row))
    p = plan(buses, sp)
    digest = hashlib.sha256(repr((buses, row, colind)).encode()).hexdigest()[:16]
    name = f"symdfl_blu_{digest}"
    source = c_source(name, p)
    lib = codegen.compile_source(name, source)
    return BlockLU(ca.external(f"{name}_factor", str(lib)), ca.external(f"{name}_solve", str(lib)),
                   source, buses, p["slots"], len(p["upd"]))
