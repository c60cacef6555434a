"""The closed loop as one CasADi Function: plant (1)-(10), controller, limiter.

:func:`closed_loop` builds ``rhs(x, p, m)`` for a compiled *kind* of controller; every
number it needs is in the packed parameter vector ``p`` (:class:`Layout`), so one Function
(and one compiled library) serves every fault stage, operating point and gain.  Kinds:

- ``dfl``: the derived DFL law (15) with v = v0 - K z (23), z = [delta - delta0, omega, Pe - Pm0];
- ``lin``: E_f = E_f0 - K z (the LQR baseline);
- ``const``: constant E_f = E_f0;
- ``avr`` / ``pss``: a static exciter on V_t, without and with a speed-input PSS.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..concurrency import locked_cache
from ..data.types import Case
from ..errors import DataError
from .codegen import compile_function
from .nativecall import numpy_call
from .dfl import derive_law
from .model import MACHINE_FIELDS, build_model, emf_jacobian, infinite_bus_phasor, network_jacobian

#: The compiled kinds of controller.
KINDS = ("dfl", "lin", "const", "avr", "pss")
#: Controller states per machine of each compiled kind: the AVR's voltage transducer v_m;
#: with the PSS also its washout and two lead-lag states.
EXTRA_STATES = {"dfl": 0, "const": 0, "lin": 0, "avr": 1, "pss": 4}
#: Columns of the exciter parameters in ``p`` (``symdfl.control.exciter``).
EXC_FIELDS = ("K_A", "T_R", "V_ref", "K_S", "T_W", "T1", "T2")


def n_states(n: int, kind: str) -> int:
    """State dimension of the closed loop: [delta, omega, E'_q] and the controller's states.

    Parameters
    ----------
    n : int
        Machines.
    kind : str
        The compiled kind (:data:`KINDS`).
    """
    return (3 + EXTRA_STATES[kind]) * n


@dataclass(frozen=True)
class Layout:
    """Positions of the parameters in the packed vector ``p`` of the step function."""

    n: int

    @property
    def parts(self) -> tuple[tuple[str, tuple[int, int]], ...]:
        n, m = self.n, len(MACHINE_FIELDS)
        return (("mach", (n, m)), ("mach_law", (n, m)), ("G", (n + 1, n + 1)),
                ("B", (n + 1, n + 1)), ("e_inf", (2, 1)), ("K", (n, 3)), ("delta_ref", (n, 1)),
                ("v0", (n, 1)), ("u0", (n, 1)), ("Ef_min", (n, 1)), ("Ef_max", (n, 1)),
                ("exc", (n, len(EXC_FIELDS))))

    @property
    def size(self) -> int:
        return sum(r * c for _, (r, c) in self.parts)

    def unpack(self, p: ca.MX) -> dict[str, ca.MX]:
        """The blocks of a symbolic ``p``, by name.

        Parameters
        ----------
        p : casadi.MX
            The packed parameter vector.
        """
        out, k = {}, 0
        for name, (r, c) in self.parts:
            out[name] = ca.reshape(p[k:k + r * c], r, c)
            k += r * c
        return out

    def offset(self, name: str) -> int:
        """Index in p of the first entry of block ``name`` (blocks are column-major).

        Parameters
        ----------
        name : str
            A block of :attr:`parts`.
        """
        k = 0
        for nm, (r, c) in self.parts:
            if nm == name:
                return k
            k += r * c
        raise DataError(f"layout: no block named {name!r} (blocks: {', '.join(p for p, _ in self.parts)})")

    def pack(self, **vals: np.ndarray) -> np.ndarray:
        """``p`` from the blocks' values (column-major, as CasADi reads it).

        Parameters
        ----------
        **vals : ndarray
            Every block of :attr:`parts`, by name.
        """
        chunks = []
        for name, (r, c) in self.parts:
            a = np.asarray(vals[name], dtype=float).reshape(r, c)
            chunks.append(a.reshape(-1, order="F"))     # CasADi is column-major
        return np.concatenate(chunks)

    def pack_stages(self, networks, **vals: np.ndarray) -> list:
        """``p`` for each stage's network (G, B), the other blocks shared (packed once: the
        stages of a run differ only in the network).

        Parameters
        ----------
        networks : sequence of (ndarray, ndarray)
            Each stage's G and B, (n + 1) x (n + 1).
        **vals : ndarray
            Every other block of :attr:`parts`, by name.
        """
        n1 = self.n + 1
        base = self.pack(G=np.zeros((n1, n1)), B=np.zeros((n1, n1)), **vals)
        kG, kB, out = self.offset("G"), self.offset("B"), []
        for j, (G, B) in enumerate(networks):
            q = base.copy()
            for k, name, M in ((kG, "G", G), (kB, "B", B)):
                M = np.asarray(M, dtype=float)
                if M.shape != (n1, n1):
                    raise DataError(f"layout: stage {j}: {name} must be {n1} x {n1} (the machines "
                                    f"and the infinite bus), got shape {M.shape}")
                q[k:k + n1 * n1] = M.reshape(-1, order="F")
            out.append(q)
        return out


def closed_loop(n: int, controller: str, *, iq_guard: float = 1e-3,
                mapped: bool = False) -> ca.Function:
    """rhs(x, p, m) -> (xdot, Pe, Vt, Ef, guard, Ef_raw) for a compiled kind: 'dfl', 'lin',
    'const', 'avr' or 'pss' (:data:`KINDS`).

    Parameters
    ----------
    n : int
        Machines.
    controller : str
        The compiled kind.
    iq_guard : float
        The guard of the law's singularity (p.u.).
    mapped : bool
        Build the machine-level part (plant machine layer, law, limiter) once for one machine
        (SX) and map it over the n machines: the same function, with generated code and
        derivatives of one machine's size instead of n copies (for large n).

    ``Ef_raw = k_c u`` before the limiter; ``iq_guard`` bounds |I_q| away from 0 in the law
    (15) (the guard flag says where it acted).  The mode vector ``m`` selects, per machine,
    ``Ef = Ef_max`` (m = 1), ``Ef = Ef_min`` (m = -1), ``Ef = Ef_raw`` unclipped (m = 0,
    the smooth extension used inside a step) or the clipped value (m = 2, the physical limiter).
    Every machine's right-hand side depends on its own states and its own network current only
    (the law is decentralized), which is what ``mapped`` uses.
    """
    model, lay = build_model(n), Layout(n)
    k = 3 + EXTRA_STATES[controller]
    x = ca.MX.sym("x", n_states(n, controller))
    p, m = ca.MX.sym("p", lay.size), ca.MX.sym("m", n)
    P = lay.unpack(p)
    I_re, I_im = model.network(x[:n], x[2 * n:3 * n], P["G"], P["B"], P["e_inf"])
    if not mapped:
        X = [x[j * n:(j + 1) * n] for j in range(k)]
        xdot, Pe, Vt, Ef, guard, Ef_raw = _machine_loop(n, controller, iq_guard, X, I_re, I_im, P, m)
        guard_any = ca.mmax(guard)
    else:
        one = _machine_loop_function(controller, iq_guard).map(n)
        out = one(*_per_machine_columns(x, P, I_re, I_im, m, n, k))
        xdot = ca.reshape(out[0].T, k * n, 1)
        Pe, Vt, Ef, Ef_raw = (out[j].T for j in (1, 2, 3, 5))
        guard_any = ca.mmax(out[4])
    return ca.Function(f"rhs_{controller}_{n}", [x, p, m], [xdot, Pe, Vt, Ef, guard_any, Ef_raw],
                       ["x", "p", "m"], ["xdot", "Pe", "Vt", "Ef", "guard", "Ef_raw"])


def closed_loop_jacobian_factors(n: int, controller: str, *, iq_guard: float = 1e-3) -> ca.Function:
    r"""The factors of :func:`closed_loop_jacobian`: (x, p, m) -> (Jx, JI, De, G, B), with
    J = blockdiag(Jx_i) + diag(JI_i) [[G, -B], [B, G]] diag(De_i) (in machine coordinates).

    Parameters
    ----------
    n : int
        Machines.
    controller : str
        The compiled kind.
    iq_guard : float
        The guard of the law's singularity (p.u.).

    Columns are machines: ``Jx`` (k^2 x n) is vec(df_i/dx_i) (k x k, column-major; k states per
    machine), ``JI`` (2k x n) vec(df_i/d(I_re, I_im)), ``De`` (4 x n) vec(de_i/d(delta, E'_q))
    with e_i = E'_qi e^{j delta_i} (:func:`symdfl.symbolic.model.emf`); ``G``, ``B`` (n x n)
    the machines' block of the network.  CasADi's derivatives of one machine (SX), mapped.
    """
    lay, k = Layout(n), 3 + EXTRA_STATES[controller]
    one = _machine_loop_function(controller, iq_guard)
    xi, Ii, qi, mi = (ca.SX.sym(nm, *one.sparsity_in(j).shape) for j, nm in enumerate("xIqm"))
    fi = one(xi, Ii, qi, mi)[0]
    parts = ca.Function("machine_jac", [xi, Ii, qi, mi],
                        [ca.vec(ca.jacobian(fi, xi)), ca.vec(ca.jacobian(fi, Ii))]).map(n)
    x, p, m = ca.MX.sym("x", n_states(n, controller)), ca.MX.sym("p", lay.size), ca.MX.sym("m", n)
    P = lay.unpack(p)
    delta, Eq_p = x[:n], x[2 * n:3 * n]
    I_re, I_im = build_model(n).network(delta, Eq_p, P["G"], P["B"], P["e_inf"])
    Jx, JI = parts(*_per_machine_columns(x, P, I_re, I_im, m, n, k))
    De = emf_jacobian(delta, Eq_p)
    return ca.Function(f"jacf_{controller}_{n}", [x, p, m],
                       [Jx, JI, De, P["G"][:n, :n], P["B"][:n, :n]], ["x", "p", "m"],
                       ["Jx", "JI", "De", "G", "B"])


def closed_loop_jacobian(n: int, controller: str, *, iq_guard: float = 1e-3) -> ca.Function:
    """J(x, p, m) = d xdot / dx of :func:`closed_loop`, assembled by the chain rule from CasADi's
    derivatives of one machine, so that its size grows like the n x n network and not like n
    copies of a machine's derivative graph.

    Parameters
    ----------
    n : int
        Machines.
    controller : str
        The compiled kind.
    iq_guard : float
        The guard of the law's singularity (p.u.).

    Machine i's right-hand side is f_i(x_i, I_i) (its own states and its own network current,
    :func:`closed_loop`), and I = Y e(delta, E'_q) with the linear network Y = G + jB and the
    EMFs e_j = E'_qj e^{j delta_j} (:func:`symdfl.symbolic.model.emf`), so
    J = blockdiag(df_i/dx_i) + diag(df/dI) Y diag(de/d(delta, E'_q)); the factors are
    :func:`closed_loop_jacobian_factors`.
    """
    k = 3 + EXTRA_STATES[controller]
    x, p, m = ca.MX.sym("x", n_states(n, controller)), ca.MX.sym("p", Layout(n).size), ca.MX.sym("m", n)
    Jx, JI, De, G, B = closed_loop_jacobian_factors(n, controller, iq_guard=iq_guard)(x, p, m)
    dI = network_jacobian(De, G, B)                 # d[I_re; I_im]/d delta, /d E'_q
    dIre, dIim = [d[:n, :] for d in dI], [d[n:, :] for d in dI]
    blocks = []
    for a in range(k):
        line = []
        for b in range(k):
            blk = ca.diag(Jx[a + k * b, :].T)
            if b in (0, 2):                        # delta and E'_q reach the network
                c = 0 if b == 0 else 1
                blk = blk + ca.repmat(JI[a, :].T, 1, n) * dIre[c] + ca.repmat(JI[a + k, :].T, 1, n) * dIim[c]
            line.append(blk)
        blocks.append(line)
    return ca.Function(f"jac_{controller}_{n}", [x, p, m], [ca.blockcat(blocks)], ["x", "p", "m"], ["J"])


def _per_machine_columns(x, P: dict, I_re, I_im, m, n: int, k: int) -> tuple:
    """The mapped machine function's arguments, one column per machine: states (k x n), network
    current (2 x n), parameters (rows of :data:`_PER_MACHINE`, stacked) and limiter mode."""
    Q = ca.horzcat(*(P[b] for b in _PER_MACHINE)).T
    return ca.reshape(x, n, k).T, ca.horzcat(I_re, I_im).T, Q, m.T


#: The per-machine blocks of the parameter vector (one row per machine), in the order the
#: mapped machine function takes them.
_PER_MACHINE = ("mach", "mach_law", "K", "delta_ref", "v0", "u0", "Ef_min", "Ef_max", "exc")


@locked_cache(maxsize=16)
def _machine_loop_function(controller: str, iq_guard: float) -> ca.Function:
    """One machine's part of the closed loop (SX): (x_i, [I_re; I_im], q_i, m_i) -> (xdot_i,
    Pe_i, Vt_i, Ef_i, guard_i, Ef_raw_i), q_i the machine's rows of :data:`_PER_MACHINE`."""
    k = 3 + EXTRA_STATES[controller]
    parts = dict(Layout(1).parts)
    names, widths = _PER_MACHINE, [parts[b][1] for b in _PER_MACHINE]
    x, I, m = ca.SX.sym("x", k), ca.SX.sym("I", 2), ca.SX.sym("m")
    q = ca.SX.sym("q", sum(widths))
    P, at = {}, 0
    for b, w in zip(names, widths, strict=True):
        P[b] = q[at:at + w].T
        at += w
    xdot, Pe, Vt, Ef, guard, Ef_raw = _machine_loop(1, controller, iq_guard, [x[j] for j in range(k)],
                                                   I[0], I[1], P, m)
    return ca.Function(f"machine_{controller}", [x, I, q, m], [xdot, Pe, Vt, Ef, guard, Ef_raw])


def _machine_loop(n: int, controller: str, iq_guard: float, X: list, I_re, I_im, P: dict, m):
    """The machine-level closed loop on n-vectors (every operation elementwise): states X (one
    n-vector per state kind), network currents, parameter blocks P, modes m ->
    (xdot, Pe, Vt, Ef, guard per machine, Ef_raw)."""
    model, deriv = build_model(n), derive_law(n)
    delta, omega, Eq_p, xc = X[0], X[1], X[2], X[3:]
    kc = P["mach"][:, MACHINE_FIELDS.index("kc")]
    guard = ca.DM.zeros(n)
    xc_dot = []
    if controller in ("dfl", "lin"):
        # the measured signals of both feedbacks: z = [delta - delta0, omega, Pe - Pm0]
        Pe = Eq_p * (I_re * ca.cos(delta) + I_im * ca.sin(delta))
        Pm = P["mach_law"][:, MACHINE_FIELDS.index("Pm")]
        z = ca.horzcat(delta - P["delta_ref"], omega, Pe - Pm)
    if controller == "dfl":
        v = P["v0"] - ca.sum2(P["K"] * z)                         # (23)
        _, b_loc, numer = deriv.law_local(delta, omega, Eq_p, I_re, I_im, v, P["mach_law"])
        kc_l = P["mach_law"][:, MACHINE_FIELDS.index("kc")]
        Td0_l = P["mach_law"][:, MACHINE_FIELDS.index("Td0_p")]
        b_min = kc_l * iq_guard / Td0_l                           # b = k_c I_q / T'd0
        flux = P["mach_law"][:, MACHINE_FIELDS.index("flux")]
        guard = ca.logic_and(ca.fabs(b_loc) < b_min, flux > 0.5)  # classical: no law (b = 0)
        b_g = ca.if_else(guard, ca.if_else(b_loc >= 0, b_min, -b_min), b_loc)
        u_raw = numer / b_g                                       # (15), guarded
    elif controller == "lin":                                     # E_f = E_f0 - K z
        u_raw = P["u0"] - ca.sum2(P["K"] * z) / kc
    elif controller in ("avr", "pss"):
        E = {f: P["exc"][:, k] for k, f in enumerate(EXC_FIELDS)}
        v_m, v_s = xc[0], 0
        if controller == "pss":                                   # washout, two lead-lags
            x_w, x_1, x_2 = xc[1], xc[2], xc[3]
            u_p = E["K_S"] * omega / P["mach"][:, MACHINE_FIELDS.index("omega0")]
            y_w = u_p - x_w
            a = E["T1"] / E["T2"]
            y_1 = a * y_w + (1 - a) * x_1
            v_s = a * y_1 + (1 - a) * x_2
            xc_dot = [y_w / E["T_W"], (y_w - x_1) / E["T2"], (y_1 - x_2) / E["T2"]]
        u_raw = E["K_A"] * (E["V_ref"] - v_m + v_s) / kc          # static exciter (ST1A)
    else:
        u_raw = P["u0"]
    # a classical machine is not excited: its E_f stays E_f0 (and (3) is multiplied by 0)
    u_raw = ca.if_else(P["mach"][:, MACHINE_FIELDS.index("flux")] > 0.5, u_raw, P["u0"])
    Ef_raw = kc * u_raw
    Ef_clip = ca.fmin(ca.fmax(Ef_raw, P["Ef_min"]), P["Ef_max"])  # excitation limits
    Ef = ca.if_else(m > 1.5, Ef_clip, ca.if_else(m > 0.5, P["Ef_max"],
                                                 ca.if_else(m < -0.5, P["Ef_min"], Ef_raw)))
    dd, dw, dE, Pe, _, _, _, Vt, _ = model.machine(delta, omega, Eq_p, I_re, I_im, Ef / kc, P["mach"])
    xdot = [dd, dw, dE]
    if controller in ("avr", "pss"):
        xdot += [(Vt - v_m) / E["T_R"], *xc_dot]                  # voltage transducer
    return ca.vertcat(*xdot), Pe, Vt, Ef, guard, Ef_raw


@locked_cache(maxsize=16)
def _law_call(n: int, sx_max_n: int):
    """The derived law, expanded to SX and compiled (a VM call through CasADi's DM types cost
    about 0.35 ms; it is evaluated twice per run for v0)."""
    law = derive_law(n).law.expand() if n <= sx_max_n else derive_law(n).law
    return compile_function(law).native() or numpy_call(law)


def bumpless_v0(case: Case, op, net, mach_law, x0, *, sx_max_n: int = 12) -> np.ndarray:
    """v such that the law (15) gives E_f0 at the pre-fault state (the law is affine in v).

    Parameters
    ----------
    case : Case
        The case (its machines' k_c and the infinite bus).
    op : OperatingPoint
        The operating point (its E_f0).
    net : ReducedNetwork
        The pre-fault reduced network.
    mach_law : ndarray
        The law's machine parameters (:data:`MACHINE_FIELDS` columns).
    x0 : ndarray
        The pre-fault state [delta; omega; E'_q].
    sx_max_n : int
        Up to this many machines the law is expanded to SX before compiling.

    Returns
    -------
    ndarray
        v0 per machine, with u(x0, v0) = E_f0 / k_c.
    """
    law = _law_call(case.n, sx_max_n)
    args = [np.asarray(x0, dtype=float), None,     # column-major once, not in each call
            *(np.asfortranarray(a, dtype=float) for a in (mach_law, net.G, net.B)),
            infinite_bus_phasor(case)]
    u_0 = np.asarray(law(args[0], np.zeros(case.n), *args[2:])[0]).ravel()
    u_1 = np.asarray(law(args[0], np.ones(case.n), *args[2:])[0]).ravel()
    kc = np.array([m.kc for m in case.machines])
    fd = ~np.array(case.classical, dtype=bool)         # a classical machine has no law: v0 = 0
    v0 = np.zeros(case.n)
    v0[fd] = (op.Ef0[fd] / kc[fd] - u_0[fd]) / (u_1[fd] - u_0[fd])
    return v0
