"""The plant of a certified-CCT proof, rebuilt by the checker (:mod:`.cctcheck`) with its own
code from the parsed case: the exact complex-rational bus admittance matrix and Kron reduction
of each stage to (internal node, infinite bus), the closed-form operating point in ball
arithmetic, the fault-on right-hand side with its Jacobian and J f, and the energy of a stage
(the formulas are in :mod:`.cctcheck`'s docstring).  Nothing here is shared with the producer.
"""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction

from flint import acb, arb, ctx, fmpq

#: Working precision (bits); raised once at import, never lowered (python-flint's is global).
PREC_BITS = 80
ctx.prec = max(ctx.prec, PREC_BITS)


class CctRejected(Exception):
    """A proof check failed (the message says which part)."""


# --- exact complex rationals: (re, im) pairs of Fractions -----------------------------------
def ball(q) -> arb:
    """The ball of an exact rational (a Fraction or a binary64 number).

    Parameters
    ----------
    q : Fraction or float or int
        The number.
    """
    q = Fraction(q)
    return arb(fmpq(q.numerator, q.denominator))


def crat(x: complex | float) -> tuple:
    """An exact complex rational (re, im) of a binary64 complex number.

    Parameters
    ----------
    x : complex or float
        The number.
    """
    x = complex(x)
    return Fraction(x.real), Fraction(x.imag)


def cadd(p, q):
    """p + q of exact complex rationals.

    Parameters
    ----------
    p, q : tuple of Fraction
        (re, im) pairs.
    """
    return p[0] + q[0], p[1] + q[1]


def cmul(p, q):
    """p q of exact complex rationals.

    Parameters
    ----------
    p, q : tuple of Fraction
        (re, im) pairs.
    """
    return p[0] * q[0] - p[1] * q[1], p[0] * q[1] + p[1] * q[0]


def cinv(p):
    """1 / p of an exact complex rational (a zero is a rejected case: a zero impedance).

    Parameters
    ----------
    p : tuple of Fraction
        (re, im).
    """
    d = p[0] * p[0] + p[1] * p[1]
    if d == 0:
        raise CctRejected("case: a zero impedance (r = x = 0) in the network")
    return p[0] / d, -p[1] / d


def cneg(p):
    """-p of an exact complex rational.

    Parameters
    ----------
    p : tuple of Fraction
        (re, im).
    """
    return -p[0], -p[1]


def kron_exact(Y: dict, nodes: list, keep: list) -> dict:
    """Eliminate every node not in ``keep`` from the admittance dict {(i, j): y}, exactly.

    Parameters
    ----------
    Y : dict
        Admittances (exact complex rationals) by node pair.
    nodes : list
        Every node.
    keep : list
        The nodes kept.
    """
    Y = dict(Y)
    nodes = list(nodes)
    for k in [v for v in nodes if v not in keep]:
        ykk = Y.get((k, k), (Fraction(0), Fraction(0)))
        if ykk == (0, 0):
            raise CctRejected(f"case: bus {k!r} is isolated in a stage (its admittance is 0)")
        nodes.remove(k)
        ik = cinv(ykk)
        for i in nodes:
            yik = Y.get((i, k))
            if yik is None:
                continue
            for j in nodes:
                ykj = Y.get((k, j))
                if ykj is not None:
                    Y[(i, j)] = cadd(Y.get((i, j), (Fraction(0), Fraction(0))),
                                     cneg(cmul(cmul(yik, ik), ykj)))
        Y = {key: v for key, v in Y.items() if k not in key}
    return Y


def ybus_exact(case, lines, shunts: dict, grounded: set) -> dict:
    """The bus admittance matrix as a dict {(i, j): y} of exact complex rationals.

    Parameters
    ----------
    case : Case
        The parsed case (its buses' shunts).
    lines : list of Line
        The lines in service.
    shunts : dict
        Extra shunt admittances by bus (exact complex rationals).
    grounded : set
        Buses held at zero voltage (a bolted fault): their rows and columns are dropped.
    """
    Y: dict = {}

    def put(i, j, y):
        if i in grounded or j in grounded:
            return
        Y[(i, j)] = cadd(Y.get((i, j), (Fraction(0), Fraction(0))), y)

    for ln in lines:
        if ln.shift != 0.0:
            raise CctRejected(f"case: line {ln.name!r} has a phase shift (not covered by this "
                              f"checker)")
        y, ysh, t = cinv(crat(complex(ln.r, ln.x))), (Fraction(0), Fraction(ln.b) / 2), Fraction(ln.tap)
        put(ln.from_bus, ln.from_bus, ((y[0] + ysh[0]) / t / t, (y[1] + ysh[1]) / t / t))
        put(ln.to_bus, ln.to_bus, cadd(y, ysh))
        put(ln.from_bus, ln.to_bus, (-y[0] / t, -y[1] / t))
        put(ln.to_bus, ln.from_bus, (-y[0] / t, -y[1] / t))
    for b in case.buses:
        put(b.id, b.id, (Fraction(b.gs), Fraction(b.bs)))
    for bus, y in shunts.items():
        put(bus, bus, y)
    return Y


def scenario_lines(case, scenario, op):
    """The lines in service in a scenario, with the operating point's and the scenario's
    reactance overrides.

    Parameters
    ----------
    case : Case
        The parsed case.
    scenario : Scenario
        The scenario.
    op : OperatingPointSpec
        Its operating point.
    """
    over = dict(op.line_x) | dict(scenario.line_x)
    return [ln if ln.name not in over else _with_x(ln, over[ln.name])
            for ln in case.lines if ln.name not in set(scenario.lines_out)]


def _with_x(ln, x):
    return replace(ln, x=x)


def _stage(case, lines, shunts, grounded, m, ib) -> tuple:
    """(y11, y12) of the stage reduced to (internal node, infinite bus)."""
    Y = ybus_exact(case, lines, shunts, grounded)
    node = ("internal", m.name)
    ym = cinv(crat(complex(0.0, m.xd_p)))
    for key, y in (((node, node), ym), ((m.bus, m.bus), ym), ((node, m.bus), cneg(ym)),
                   ((m.bus, node), cneg(ym))):
        if m.bus not in grounded or key == (node, node):
            Y[key] = cadd(Y.get(key, (Fraction(0), Fraction(0))), y)
    nodes = sorted({k for key in Y for k in key}, key=str)
    R = kron_exact(Y, nodes, [node, ib.bus])
    zero = (Fraction(0), Fraction(0))
    return R.get((node, node), zero), R.get((node, ib.bus), zero)


def fault_network(case, sc, lines) -> tuple:
    """The fault stage's network as the case format defines it: (lines in the fault stage,
    the other lines, extra shunts, grounded buses).  A fault at an end grounds that bus and
    keeps the line (its far end sees the grounded bus through it); inside a line, the two
    segments become shunts at its ends.

    Parameters
    ----------
    case : Case
        The parsed case.
    sc : Scenario
        The scenario.
    lines : list of Line
        The lines in service (:func:`scenario_lines`).
    """
    f, ib = sc.fault, case.infinite_bus
    faulted = next(ln for ln in lines if ln.name == f.line)
    others = [ln for ln in lines if ln.name != f.line]
    sh, grounded = {}, set()
    if f.location in (0.0, 1.0) and (faulted.from_bus, faulted.to_bus)[int(f.location)] == ib.bus:
        raise CctRejected(f"scenario {sc.name!r}: a fault at the infinite bus is not defined")
    if f.location == 0.0:
        grounded.add(faulted.from_bus)
    elif f.location == 1.0:
        grounded.add(faulted.to_bus)
    else:
        lam, z = Fraction(f.location), crat(complex(faulted.r, faulted.x))
        for bus, part in ((faulted.from_bus, lam), (faulted.to_bus, 1 - lam)):
            y = cadd(cinv((z[0] * part, z[1] * part)), (Fraction(0), Fraction(faulted.b) * part / 2))
            sh[bus] = cadd(sh.get(bus, (Fraction(0), Fraction(0))), y)
    return (lines if grounded else others), others, sh, grounded


def plant_model(case, scenario_name: str) -> dict:
    """The plant's numbers, rebuilt from the parsed case (module docstring).

    Parameters
    ----------
    case : Case
        The parsed case (one classical machine against an infinite bus).
    scenario_name : str
        The scenario.

    Returns
    -------
    dict
        ``Pm, H, D, omega0, theta, delta0, E`` (balls) and ``coeff``: (a, b, c) of P_e per stage
        (``fault``, ``post`` and, if the line recloses, ``reclosed``).
    """
    if case.n != 1 or not case.classical_names:
        raise CctRejected("case: this checker covers one classical machine against an infinite bus")
    sc = case.scenario(scenario_name)
    f = sc.fault
    loaded = [b.id for b in case.buses if b.load_p or b.load_q]
    if loaded:
        raise CctRejected(f"case: loads at {', '.join(loaded)} (not covered by this checker: the "
                          f"load admittances need a power flow)")
    m, ib = case.machines[0], case.infinite_bus
    op = case.operating_point(sc.operating_point)
    lines = scenario_lines(case, sc, op)
    fault_lines, others, sh, grounded = fault_network(case, sc, lines)
    stages = {"fault": _stage(case, fault_lines, sh, grounded, m, ib),
              "post": _stage(case, others, {}, set(), m, ib)}
    if f.t_reclose is not None:                 # the intact network again after the reclosing
        stages["reclosed"] = _stage(case, lines, {}, set(), m, ib)
    # the operating point: the pre-fault network reduced to (terminal, infinite bus)
    Y = ybus_exact(case, lines, {}, set())
    R = kron_exact(Y, sorted({k for key in Y for k in key}, key=str), [m.bus, ib.bus])
    zero = (Fraction(0), Fraction(0))
    ytt, yti = R.get((m.bus, m.bus), zero), R.get((m.bus, ib.bus), zero)
    Pm, Vt, V = ball(op.Pm[0]), ball(op.Vt[0]), ball(ib.V)
    th_inf = ball(ib.angle)
    G, B = ball(yti[0]), ball(yti[1])
    Yabs = (G * G + B * B).sqrt()
    s = (Pm - Vt * Vt * ball(ytt[0])) / (Vt * V * Yabs)
    if not abs(s) < 1:
        raise CctRejected("case: no power-flow solution for the operating point (checker)")
    theta_t = th_inf + s.asin() - arb.atan2(G, B)
    Vtc = acb(Vt * theta_t.cos(), Vt * theta_t.sin())
    Vic = acb(V * th_inf.cos(), V * th_inf.sin())
    It = acb(ball(ytt[0]), ball(ytt[1])) * Vtc + acb(G, B) * Vic
    Ep = Vtc + acb(0, ball(m.xd_p)) * It
    E = abs(Ep)
    coeff = {}
    for name, (y11, y12) in stages.items():
        coeff[name] = (E * E * ball(y11[0]), E * V * ball(y12[0]), E * V * ball(y12[1]))
    return {"Pm": Pm, "H": ball(m.H), "D": ball(m.D),
            "omega0": ball(case.omega0), "theta": th_inf, "delta0": Ep.arg(), "E": E,
            "coeff": coeff}


def fault_rhs(mod: dict, X: list) -> tuple[list, list, list]:
    """(f, J, J f) of the fault-on stage over the balls X = [delta, omega].

    Parameters
    ----------
    mod : dict
        :func:`plant_model`'s result.
    X : list of arb
        The balls.
    """
    a, b, c = mod["coeff"]["fault"]
    k = mod["omega0"] / (2 * mod["H"])
    dmp = mod["D"] / (2 * mod["H"])
    phi = X[0] - mod["theta"]
    Pe = a + b * phi.cos() + c * phi.sin()
    dPe = -b * phi.sin() + c * phi.cos()
    f = [X[1], k * (mod["Pm"] - Pe) - dmp * X[1]]
    J = [[arb(0), arb(1)], [-k * dPe, -dmp]]
    return f, J, [J[0][0] * f[0] + J[0][1] * f[1], J[1][0] * f[0] + J[1][1] * f[1]]


def energy(mod: dict, stage: str = "post"):
    """W(φ, ω) = ½ M ω² − (P_m − a) φ + b sin φ − c cos φ of a stage, in ball arithmetic.

    Parameters
    ----------
    mod : dict
        :func:`plant_model`'s result.
    stage : str
        ``post`` (after the clearing) or ``reclosed``.
    """
    a, b, c = mod["coeff"][stage]
    M = 2 * mod["H"] / mod["omega0"]
    Pa = mod["Pm"] - a

    def W(phi, omega):
        return M * omega * omega / 2 - Pa * phi + b * phi.sin() - c * phi.cos()
    return W
