"""The case data model: frozen dataclasses, validated once by :mod:`symdfl.data.load`.

Per unit on the system base and seconds; angles in radians (the only degree field of a
case file is ``infinite_bus.angle_deg``, converted on reading).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..errors import DataError


@dataclass(frozen=True, slots=True)
class Bus:
    """A network bus; ``load_p``/``load_q`` (p.u.) become constant impedances; ``gs + j bs``
    (p.u. at 1 p.u. voltage) is a shunt admittance to ground (a reactor, a capacitor bank)."""

    id: str
    load_p: float = 0.0
    load_q: float = 0.0
    gs: float = 0.0
    bs: float = 0.0


@dataclass(frozen=True, slots=True)
class Line:
    """A line or transformer, pi model: series ``r + j x``, total shunt ``b`` (p.u.);
    ``tap``: off-nominal ratio of an ideal transformer at the ``from`` end (1: none);
    ``shift``: its phase shift (rad; 0: none)."""

    name: str
    from_bus: str
    to_bus: str
    x: float
    r: float = 0.0
    b: float = 0.0
    tap: float = 1.0
    shift: float = 0.0


@dataclass(frozen=True, slots=True)
class Saturation:
    """Saturation of SPEC.md section 4: k_s = 1 + (b/a) E'_q^(n-1)."""

    a: float
    b: float
    n: float


#: Machine models: ``flux_decay`` (1)-(10) with excitation; ``classical``: constant E' behind
#: x'_d, swing equation only, not excited (PSS/E GENCLS).
MACHINE_MODELS = ("flux_decay", "classical")


@dataclass(frozen=True, slots=True)
class Machine:
    """Machine data (p.u. on the system base, seconds).

    A ``classical`` machine has only H, D and x'_d; its other fields hold the values that make
    (1)-(10) reduce to it without special cases in the network and power flow: x_d = x_ad = x'_d
    (E_q = E'_q), T'_d0 = inf (E'_q constant), k_c = 1, E_f limits -inf/inf, no saturation.
    Code that divides by T'_d0 or uses the excitation checks :attr:`classical` first.
    """

    name: str
    bus: str
    H: float
    D: float
    xd: float
    xd_p: float
    Td0_p: float
    kc: float
    xad: float
    Ef_min: float
    Ef_max: float
    saturation: Saturation | None = None
    model: str = "flux_decay"

    @property
    def classical(self) -> bool:
        """True for a classical machine (constant E', not excited)."""
        return self.model == "classical"

    @classmethod
    def classical_machine(cls, name: str, bus: str, H: float, D: float, xd_p: float) -> "Machine":
        """A classical machine (class docstring for the values of the unused fields).

        Parameters
        ----------
        name, bus : str
            The machine and its terminal bus.
        H, D : float
            Inertia constant (s) and damping (p.u.).
        xd_p : float
            x'_d, the reactance behind which E' is constant (p.u.).
        """
        inf = float("inf")
        return cls(name, bus, H, D, xd_p, xd_p, inf, 1.0, xd_p, -inf, inf, None, "classical")


@dataclass(frozen=True, slots=True)
class InfiniteBus:
    """The infinite bus: a node of fixed voltage ``V`` at angle ``angle`` (rad)."""

    bus: str
    V: float
    angle: float


@dataclass(frozen=True, slots=True)
class OperatingPointSpec:
    """Mechanical power and terminal voltage per machine (machine order)."""

    name: str
    Pm: tuple[float, ...]
    Vt: tuple[float, ...]
    line_x: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True)
class Fault:
    """A three-phase fault on ``line`` at fraction ``location`` from its from-bus."""

    line: str
    location: float
    t_fault: float
    t_open: float
    t_reclose: float | None


@dataclass(frozen=True, slots=True)
class Scenario:
    """A fault sequence run from an operating point.

    ``line_x`` and ``lines_out`` change the network of every stage of this
    scenario (on top of the operating point's ``line_x``); the operating point
    is re-solved on that network.
    """

    name: str
    operating_point: str
    fault: Fault
    t_end: float
    line_x: tuple[tuple[str, float], ...] = ()
    lines_out: tuple[str, ...] = ()
    description: str = ""


@dataclass(frozen=True, slots=True)
class MachineDesign:
    """Designer's choices for one machine (Section 4): ``Q_i`` diagonal, ``|Pe_i|max``,
    ``v_i`` and ``lambda_i`` (for all of machine i's channels), and the loss factor
    ``rho_i >= 1`` that bounds |Y_ij| <= rho_i |B_ij| on a lossy network (1: lossless)."""

    name: str
    Q: tuple[float, float, float]
    Pe_max: float
    v: float
    lam: float
    loss_factor: float = 1.0


@dataclass(frozen=True, slots=True)
class DesignSpec:
    """The ``[design]`` section: uncertainty data and every machine's choices."""

    Td0_uncertainty: float
    Ef_ceiling_factor: float
    machines: tuple[MachineDesign, ...]
    paper_v: float | None = None


@dataclass(frozen=True, slots=True)
class ExciterSpec:
    """Conventional excitation of the ``avr`` / ``avr_pss`` baselines (``[design.avr]``,
    ``[design.pss]``; every field has a documented default, docs/case-format.md).

    AVR: a static exciter (IEEE ST1A with T_A = 0, T_B = T_C, no rate feedback):
    ``E_f = K_A (V_ref - v_m + v_s)`` within [Ef_min, Ef_max], ``T_R dv_m/dt = V_t - v_m``.
    PSS: ``v_s = K_S [sT_W/(1+sT_W)] [(1+sT_1)/(1+sT_2)]^2 (omega/omega0)``; T_1 and K_S
    per machine by the tuning rule of ``symdfl.control.exciter`` unless given here."""

    K_A: float = 200.0
    T_R: float = 0.02
    T_W: float = 10.0
    T2: float = 0.05
    zeta: float = 0.15
    K_S: tuple[tuple[str, float], ...] = ()
    T1: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True)
class PaperClaim:
    """An outcome the source publication states for one of its figures: ``scenario`` run with
    ``controller`` (``paper``: the printed gains; ``none``: constant E_f) to ``t_end`` (the
    scenario's when None) should be ``claim``; ``label`` names the run in reports."""

    figure: str
    scenario: str
    controller: str
    claim: str
    t_end: float | None = None
    label: str = ""


@dataclass(frozen=True, slots=True)
class PaperReference:
    """The ``[paper]`` section: printed values to compare against (the 1997 example's)."""

    source: str
    printed_delta_deg: tuple[tuple[str, tuple[float, ...]], ...] = ()
    operating_point_note: str = ""
    claims: tuple[PaperClaim, ...] = ()
    claims_note: str = ""

    def printed_delta(self, operating_point: str) -> tuple[float, ...] | None:
        """Printed rotor angles (deg, machine order) of an operating point, or None.

        Parameters
        ----------
        operating_point : str
            The operating point's name.
        """
        return dict(self.printed_delta_deg).get(operating_point)


@dataclass(frozen=True, slots=True)
class Case:
    """A whole validated case.  ``raw`` keeps the parsed TOML for later stages."""

    name: str
    omega0: float
    buses: tuple[Bus, ...]
    lines: tuple[Line, ...]
    machines: tuple[Machine, ...]
    infinite_bus: InfiniteBus
    operating_points: tuple[OperatingPointSpec, ...]
    scenarios: tuple[Scenario, ...]
    source: str
    sha256: str
    paper_gains: tuple[tuple[float, float, float], ...] | None = None
    paper_gains_alt: tuple[tuple[float, float, float], ...] | None = None
    design: DesignSpec | None = None
    exciter: ExciterSpec = ExciterSpec()
    paper: PaperReference | None = None
    raw: dict[str, Any] = field(repr=False, compare=False, hash=False, default_factory=dict)

    @property
    def n(self) -> int:
        """Number of machines (the infinite bus not counted)."""
        return len(self.machines)

    @property
    def machine_names(self) -> tuple[str, ...]:
        """Machine names in case order."""
        return tuple(m.name for m in self.machines)

    @property
    def classical(self) -> tuple[bool, ...]:
        """Per machine (case order): True for a classical machine."""
        return tuple(m.classical for m in self.machines)

    @property
    def classical_names(self) -> tuple[str, ...]:
        """The classical machines' names (empty when every machine is flux-decay)."""
        return tuple(m.name for m in self.machines if m.classical)

    def operating_point(self, name: str) -> OperatingPointSpec:
        """The operating point called ``name`` (DataError naming the known ones otherwise).

        Parameters
        ----------
        name : str
            The operating point's name.
        """
        for op in self.operating_points:
            if op.name == name:
                return op
        known = ", ".join(op.name for op in self.operating_points)
        raise DataError(f"{self.source}: no operating point named {name!r} (known: {known})")

    def scenario(self, name: str) -> Scenario:
        """The scenario called ``name`` (DataError naming the known ones otherwise).

        Parameters
        ----------
        name : str
            The scenario's name.
        """
        for sc in self.scenarios:
            if sc.name == name:
                return sc
        names = [sc.name for sc in self.scenarios]
        close = [n for n in names if n.split("@")[0] == name.split("@")[0]]
        shown = (close or names)[:12]
        more = f", ... ({len(names)} in all)" if len(names) > len(shown) else ""
        raise DataError(f"{self.source}: no scenario named {name!r} (known: "
                        f"{', '.join(shown)}{more})")

    def line(self, name: str) -> Line:
        """The line called ``name`` (DataError otherwise).

        Parameters
        ----------
        name : str
            The line's name.
        """
        for ln in self.lines:
            if ln.name == name:
                return ln
        raise DataError(f"{self.source}: no line named {name!r}")
