"""Rigorous enclosures of CasADi expressions: an SX Function evaluated over boxes in ball
arithmetic (python-flint's ``arb``).

:class:`IntervalFunction` reads the instruction list of a CasADi SX Function (the same
expression graph that is differentiated and compiled elsewhere, so nothing is typed in twice)
and replays it with every operation done in ``arb``: each result is a ball that contains
every value the exact operation takes for arguments in the argument balls (outward rounding
is arb's).  Piecewise operations are enclosed on both sides when an argument ball straddles
the switch: a comparison gives 0, 1 or the ball [0, 1] when undecided, ``if_else_zero(c, x)``
the union of 0 and x, ``fmin``/``fmax``/``fabs`` arb's own enclosures.  An operation the
interpreter does not know is an error, never a guess.

This is the engine of the certified critical clearing time (issue 15); python-flint is a
runtime dependency.
"""

from __future__ import annotations

import math

import casadi as ca
from flint import arb, ctx

from ..errors import SymdflError

#: Working precision (bits) of the ball arithmetic.  python-flint's precision is one global
#: setting (not per thread), so it is raised to this once, when the module is imported, and
#: never switched per evaluation: threads that switched it would change one another's
#: precision mid-computation (sound either way, since balls are rigorous at any precision, but
#: not reproducible).  Every symdfl enclosure then runs at the same precision.
PREC_BITS = 80
ctx.prec = max(ctx.prec, PREC_BITS)

_UNDECIDED = arb(0.5, 0.5)              # the ball [0, 1]: a comparison that is not decided


def _truth(yes: bool, no: bool) -> arb:
    return arb(1) if yes else (arb(0) if no else _UNDECIDED)


def _lt(a: arb, b: arb) -> arb:
    return _truth(a < b, a >= b)


def _le(a: arb, b: arb) -> arb:
    return _truth(a <= b, a > b)


def _eq(a: arb, b: arb) -> arb:
    return _truth(a == b, a != b)


def _not(a: arb) -> arb:
    return _truth(a == 0, a != 0)


def _and(a: arb, b: arb) -> arb:
    return _truth(a != 0 and b != 0, a == 0 or b == 0)


def _or(a: arb, b: arb) -> arb:
    return _truth(a != 0 or b != 0, a == 0 and b == 0)


def _if_else_zero(c: arb, x: arb) -> arb:
    if c == 0:
        return arb(0)
    if c != 0 and not c.contains(0):
        return x
    return x.union(arb(0))


def _fabs(a: arb) -> arb:
    return abs(a)


def _sign(a: arb) -> arb:
    if a > 0:
        return arb(1)
    if a < 0:
        return arb(-1)
    return arb(0) if a == 0 else arb(0, 1)


def _constpow(a: arb, b: arb) -> arb:
    if b.is_exact() and b.is_integer():
        return a ** int(b.unique_fmpz())
    return a ** b


_BINARY = {
    ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b,
    ca.OP_MUL: lambda a, b: a * b, ca.OP_DIV: lambda a, b: a / b,
    ca.OP_POW: lambda a, b: a ** b, ca.OP_CONSTPOW: _constpow,
    ca.OP_LT: _lt, ca.OP_LE: _le, ca.OP_EQ: _eq, ca.OP_NE: lambda a, b: _not(_eq(a, b)),
    ca.OP_AND: _and, ca.OP_OR: _or, ca.OP_IF_ELSE_ZERO: _if_else_zero,
    ca.OP_FMIN: lambda a, b: a.min(b), ca.OP_FMAX: lambda a, b: a.max(b),
    ca.OP_ATAN2: lambda a, b: arb.atan2(a, b),
    ca.OP_HYPOT: lambda a, b: (a * a + b * b).sqrt(),
}
_UNARY = {
    ca.OP_ASSIGN: lambda a: a, ca.OP_NEG: lambda a: -a, ca.OP_EXP: lambda a: a.exp(),
    ca.OP_LOG: lambda a: a.log(), ca.OP_SQRT: lambda a: a.sqrt(), ca.OP_SQ: lambda a: a * a,
    ca.OP_TWICE: lambda a: 2 * a, ca.OP_SIN: lambda a: a.sin(), ca.OP_COS: lambda a: a.cos(),
    ca.OP_TAN: lambda a: a.tan(), ca.OP_ASIN: lambda a: a.asin(),
    ca.OP_ACOS: lambda a: a.acos(), ca.OP_ATAN: lambda a: a.atan(), ca.OP_NOT: _not,
    ca.OP_FABS: _fabs, ca.OP_SIGN: _sign, ca.OP_INV: lambda a: 1 / a,
    ca.OP_SINH: lambda a: a.sinh(), ca.OP_COSH: lambda a: a.cosh(),
    ca.OP_TANH: lambda a: a.tanh(), ca.OP_FLOOR: lambda a: a.floor(),
    ca.OP_CEIL: lambda a: a.ceil(),
}
_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
_COMPARISONS = {ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_AND, ca.OP_OR}
_KINKED_UNARY = {ca.OP_FABS, ca.OP_SIGN, ca.OP_FLOOR, ca.OP_CEIL, ca.OP_NOT}


def _at_kink(op: int, a: arb) -> bool:
    """Whether ``a`` may hold a kink (or jump) of the unary ``op``."""
    if op in (ca.OP_FABS, ca.OP_SIGN):
        return a.contains(0)
    if op == ca.OP_NOT:
        return not a.is_exact()
    fl, ce = a.floor(), a.ceil()                 # floor, ceil: smooth strictly between integers
    return not (fl.is_exact() and ce.is_exact() and ce - fl == 1)


_OP_SELECTOR = -1                       # a/(a + b) of complementary comparisons (docstring)


def _selector(a: arb, b: arb) -> arb:
    q = a / b
    return q if q.is_finite() else _UNDECIDED


_BINARY[_OP_SELECTOR] = _selector


def _selectors(f: ca.Function) -> set[int]:
    """Indices of the instructions a/(a + b) with a = (x <= y) and b = (y <= x) (or one of
    them strict): a value-numbering pass over the instruction list, whose work registers are
    reused."""
    reg, desc, found = {}, {}, set()
    for k in range(f.n_instructions()):
        op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_OUTPUT:
            continue
        v = k                                       # the value's number: its instruction
        args = [] if op in (ca.OP_INPUT, ca.OP_CONST) else [reg.get(r) for r in i]
        if op in (ca.OP_LE, ca.OP_LT):
            desc[v] = (op, args[0], args[1])
        elif op == ca.OP_ADD:
            desc[v] = ("add", args[0], args[1])
        elif op == ca.OP_DIV:
            num, den = desc.get(args[0]), desc.get(args[1])
            if num and den and den[0] == "add" and args[0] in den[1:]:
                other = desc.get(den[2] if den[1] == args[0] else den[1])
                if (other and other[0] in (ca.OP_LE, ca.OP_LT) and num[1:] == other[2:0:-1]
                        and ca.OP_LE in (num[0], other[0])):
                    found.add(k)
        reg[o[0]] = v
    return found


class IntervalError(SymdflError, ArithmeticError):
    """An expression could not be enclosed (an unknown operation, or a ball that lost all
    accuracy: a division by a ball containing 0, a square root of a negative ball)."""


class IntervalFunction:
    """A CasADi Function replayed in ball arithmetic (module docstring).

    Parameters
    ----------
    f : casadi.Function
        The Function (MX Functions are expanded to SX first).  Its inputs and outputs are
        taken as dense column vectors of their nonzeros.

    Raises
    ------
    IntervalError
        The Function uses an operation this interpreter does not enclose.
    """

    def __init__(self, f: ca.Function):
        if not f.is_a("SXFunction"):
            f = f.expand()
        # each common subexpression once (the law repeats the plant's sin, cos and quotients):
        # the same enclosures, measured on case 1's stage flow with 1.4-1.8x fewer instructions
        ins = f.sx_in()
        f = ca.Function(f.name(), ins, ca.cse(f.call(ins)), f.name_in(), f.name_out())
        self.name = f.name()
        self.n_in = [f.nnz_in(i) for i in range(f.n_in())]
        self.n_out = [f.nnz_out(i) for i in range(f.n_out())]
        self.program = []
        selectors = _selectors(f)
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            if op not in _BINARY and op not in _UNARY and op not in (ca.OP_CONST, ca.OP_INPUT,
                                                                     ca.OP_OUTPUT):
                raise IntervalError(f"{self.name}: operation {_NAMES.get(op, op)} cannot be "
                                    f"enclosed by symdfl's interval interpreter")
            const = f.instruction_constant(k) if op == ca.OP_CONST else None
            if k in selectors:
                op = _OP_SELECTOR
            self.program.append((op, tuple(f.instruction_input(k)),
                                 tuple(f.instruction_output(k)), const))
        self.work = f.sz_w()
        self._run = _compiled(self.program, max(self.work, 1), self.n_out)

    def __call__(self, *inputs) -> list[list[arb]]:
        """Enclosures of every output nonzero.

        Parameters
        ----------
        *inputs : sequence of arb (or numbers)
            One sequence per input, its nonzeros in order.

        Returns
        -------
        list of list of arb
            One list per output.
        """
        return self.evaluate(*inputs)[0]

    def evaluate(self, *inputs) -> tuple[list[list[arb]], bool]:
        """Enclosures of every output nonzero, and whether the expression is one smooth branch
        on the argument balls: no comparison undecided, no ``fmin``/``fmax`` of overlapping
        balls, no ``fabs``/``sign``/``floor``/``ceil`` at its kink.  Where it is, the Function
        is analytic on the balls (a Taylor remainder may use its higher derivatives there).

        Parameters
        ----------
        *inputs : sequence of arb (or numbers)
            One sequence per input, its nonzeros in order.

        Returns
        -------
        (list of list of arb, bool)
            One list per output; the smoothness verdict.
        """
        if len(inputs) != len(self.n_in):
            raise IntervalError(f"{self.name}: {len(self.n_in)} inputs expected, got {len(inputs)}")
        args = []
        for i, (x, n) in enumerate(zip(inputs, self.n_in, strict=True)):
            x = [v if isinstance(v, arb) else arb(v) for v in x]
            if len(x) != n:
                raise IntervalError(f"{self.name}: input {i} has {n} entries, got {len(x)}")
            args.append(x)
        return self._run(args)


def _compiled(program: list, n_work: int, n_out: list):
    """The program as one Python function (args) -> (outputs, smooth): a line per instruction,
    each operation the same function of the tables above and the same smoothness tests as
    :meth:`IntervalFunction.evaluate` documents (an interpretive loop cost ~3 times the
    arithmetic)."""
    env = {"_zero": arb(0), "_at_kink": _at_kink}
    lines = [f"out{j} = [_zero] * {m}" for j, m in enumerate(n_out)]
    lines.append(" = ".join(f"w{r}" for r in range(n_work)) + " = _zero")
    for k, (op, i, o, const) in enumerate(program):
        if op == ca.OP_INPUT:
            lines.append(f"w{o[0]} = args[{i[0]}][{i[1]}]")
        elif op == ca.OP_OUTPUT:
            lines.append(f"out{o[0]}[{o[1]}] = w{i[0]}")
        elif op == ca.OP_CONST:
            env[f"_c{k}"] = arb(const)
            lines.append(f"w{o[0]} = _c{k}")
        elif op in _UNARY:
            env[f"_f{k}"] = _UNARY[op]
            if op in _KINKED_UNARY:
                lines.append(f"if smooth and _at_kink({op}, w{i[0]}): smooth = False")
            lines.append(f"w{o[0]} = _f{k}(w{i[0]})")
        else:
            env[f"_f{k}"] = _BINARY[op]
            a, b = f"w{i[0]}", f"w{i[1]}"
            if op in (ca.OP_FMIN, ca.OP_FMAX):
                lines.append(f"if smooth and {a}.overlaps({b}): smooth = False")
            elif op == ca.OP_IF_ELSE_ZERO:
                lines.append(f"if smooth and not ({a} == 0 or not {a}.contains(0)): smooth = False")
            lines.append(f"w{o[0]} = _f{k}({a}, {b})")
            if op in _COMPARISONS:
                lines.append(f"if smooth and not w{o[0]}.is_exact(): smooth = False")
    outs = ", ".join(f"out{j}" for j in range(len(n_out)))
    src = "\n".join(["def run(args):", "    smooth = True"] + ["    " + ln for ln in lines]
                     + [f"    return [{outs}], smooth"])
    exec(compile(src, "<interval>", "exec"), env)     # noqa: S102 -- our own instruction list
    return env["run"]


def box(mid, rad) -> list[arb]:
    """Balls ``mid_k +- rad_k`` (the radii rounded outward).

    Parameters
    ----------
    mid, rad : sequence of float
        Centres and radii.

    Returns
    -------
    list of arb
    """
    return [arb(float(m), float(r)) for m, r in zip(mid, rad, strict=True)]


def bounds(balls) -> tuple[list[float], list[float]]:
    """(lower, upper) float bounds of balls, rounded outward.

    Parameters
    ----------
    balls : sequence of arb
        The balls.

    Returns
    -------
    (list of float, list of float)
        A ball that is not finite (arb's NaN: a division by a ball containing 0) gives
        (-inf, inf).
    """
    lo, hi = [], []
    for b in balls:
        if not b.is_finite():                   # an indeterminate ball: any real number
            lo.append(-math.inf)
            hi.append(math.inf)
            continue
        a, z = b.lower(), b.upper()
        fa, fz = float(a), float(z)
        lo.append(math.nextafter(fa, -math.inf) if arb(fa) > a else fa)
        hi.append(math.nextafter(fz, math.inf) if arb(fz) < z else fz)
    return lo, hi
