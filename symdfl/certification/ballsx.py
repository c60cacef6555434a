"""CasADi SX Functions replayed in python-flint's ball arithmetic, for the checker of DFL
certified-CCT proofs (:mod:`.dflcheck`), with its own code (the producer's interpreter is
:mod:`.interval`): every operation rounded outward; a comparison gives 1, 0 or [0, 1] when it is
undecided on the balls (fmin / fmax their union), and says so; only the operations of :mod:`.dflplant`'s formulas and their
CasADi derivatives are replayed, any other is refused.
"""

from __future__ import annotations

import casadi as ca
from flint import arb


def _lt(a: arb, b: arb) -> arb:
    if a < b:
        return arb(1)
    if a >= b:
        return arb(0)
    return arb(0.5, 0.5)                      # undecided: [0, 1]


def _le(a: arb, b: arb) -> arb:
    if a <= b:
        return arb(1)
    if a > b:
        return arb(0)
    return arb(0.5, 0.5)


def _fmin(a: arb, b: arb) -> arb:
    if a <= b:
        return a
    if b <= a:
        return b
    lo = a.lower() if a.lower() < b.lower() else b.lower()     # undecided: the union
    hi = a.upper() if a.upper() < b.upper() else b.upper()
    return arb.union(lo, hi)


def _fmax(a: arb, b: arb) -> arb:
    return -_fmin(-a, -b)


_BINARY = {ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b,
           ca.OP_MUL: lambda a, b: a * b, ca.OP_DIV: lambda a, b: a / b,
           ca.OP_POW: lambda a, b: a ** b, ca.OP_LT: _lt, ca.OP_LE: _le,
           ca.OP_FMIN: _fmin, ca.OP_FMAX: _fmax}
_UNARY = {ca.OP_NEG: lambda a: -a, ca.OP_SIN: lambda a: a.sin(), ca.OP_COS: lambda a: a.cos(),
          ca.OP_SQ: lambda a: a * a, ca.OP_TWICE: lambda a: 2 * a, ca.OP_INV: lambda a: 1 / a,
          ca.OP_SQRT: lambda a: a.sqrt(), ca.OP_EXP: lambda a: a.exp(),
          ca.OP_LOG: lambda a: a.log()}


class BallFunction:
    """A CasADi SX Function (inputs x and q) evaluated in python-flint's ``arb``: every
    operation with outward rounding; a comparison gives 1, 0 or [0, 1] when undecided on the
    balls, fmin / fmax the union of both where they overlap (and the call says so); operations
    outside the formulas of :func:`closed_loop` are refused.

    Parameters
    ----------
    f : casadi.Function
        An SX Function of (x, q) with one dense output.
    """

    def __init__(self, f: ca.Function):
        if not f.is_a("SXFunction"):
            raise TypeError("BallFunction: an SX Function expected")
        self.code, self.n_out = [], f.nnz_out(0)
        self.n_work = f.sz_w()
        for k in range(f.n_instructions()):
            op, o, i = f.instruction_id(k), f.instruction_output(k), f.instruction_input(k)
            if op == ca.OP_CONST:
                self.code.append((op, o[0], arb(float(f.instruction_constant(k)))))
            elif op == ca.OP_INPUT:
                self.code.append((op, o[0], (i[0], i[1])))
            elif op == ca.OP_OUTPUT:
                self.code.append((op, o[1], i[0]))
            elif op == ca.OP_ASSIGN:
                self.code.append((op, o[0], i[0]))
            elif op in _BINARY:
                self.code.append((op, o[0], (_BINARY[op], i[0], i[1])))
            elif op in _UNARY:
                self.code.append((op, o[0], (_UNARY[op], i[0])))
            else:
                raise TypeError(f"BallFunction: CasADi operation {op} is not replayed")
        self._run = _compiled(self.code, self.n_work, self.n_out)

    def __call__(self, x: list, q: list) -> tuple[list, bool]:
        """(outputs, decided): the output balls (column-major), and whether every comparison
        was decided on the balls (the expression is one smooth branch there).

        Parameters
        ----------
        x, q : list of arb
            The state and parameter balls.
        """
        return self._run(x, q)


def _compiled(code: list, n_work: int, n_out: int):
    """The instruction list as one Python function (x, q) -> (outputs, decided): a line per
    instruction, each operation the same function of the table above (the interpretive loop
    cost ~3 times the arithmetic)."""
    env, lines = {"_zero": arb(0)}, []
    for k, (op, o, a) in enumerate(code):
        if op == ca.OP_CONST:
            env[f"_c{k}"] = a
            lines.append(f"w{o} = _c{k}")
        elif op == ca.OP_INPUT:
            lines.append(f"w{o} = {'xq'[a[0]]}[{a[1]}]")
        elif op == ca.OP_OUTPUT:
            lines.append(f"out[{o}] = w{a}")
        elif op == ca.OP_ASSIGN:
            lines.append(f"w{o} = w{a}")
        elif len(a) == 3:
            env[f"_f{op}"] = a[0]
            u, v = f"w{a[1]}", f"w{a[2]}"
            if op in (ca.OP_FMIN, ca.OP_FMAX):
                lines.append(f"if not ({u} <= {v} or {v} <= {u}): dec = False")
            lines.append(f"w{o} = _f{op}({u}, {v})")
            if op in (ca.OP_LT, ca.OP_LE):
                lines.append(f"if w{o}.rad() > 0: dec = False")
        else:
            env[f"_f{op}"] = a[0]
            lines.append(f"w{o} = _f{op}(w{a[1]})")
    head = ["def run(x, q):", "    dec = True", f"    out = [_zero] * {n_out}"]
    if n_work:
        head.append("    " + " = ".join(f"w{i}" for i in range(n_work)) + " = _zero")
    src = "\n".join(head + ["    " + ln for ln in lines] + ["    return out, dec"])
    exec(compile(src, "<ballsx>", "exec"), env)       # noqa: S102 -- our own instruction list
    return env["run"]
