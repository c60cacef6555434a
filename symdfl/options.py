"""Tunables of the simulator as one frozen, hashable options object.

:class:`SimOptions` replaces module globals: it is passed to :func:`symdfl.simulate`
(and through it to the integrator factories), and the fields that are baked into
generated C code (:meth:`SimOptions.codegen_key`) are part of the code-cache key.
Every default is the value measured in BENCHMARKS.md / the tests named beside it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from .errors import DataError


@dataclass(frozen=True)
class SimOptions:
    """Integrator tolerances, guards and step bounds.

    Parameters
    ----------
    h_max : float
        RK4 step bound (s).  With the limiter switches located, 5 ms keeps the delta error
        against Radau (rtol 1e-10) below 2.6e-7 rad on every built-in scenario and
        controller (tests/test_accuracy.py); 10 ms gives 4.1e-6 in case 1 without control.
    h_max_exc : float
        RK4 step bound (s) with the conventional exciters (``avr``, ``avr_pss``): in case 3
        (line 0.05) the error is 1.2e-6 rad at 5 ms, 6.1e-7 at 4 ms, 2.5e-7 at 2.5 ms.
    rk4_stab : float
        h |fastest closed-loop eigenvalue| is kept at or below this (RK4 is stable to
        2.785; on case 1 with the robust design the error is 2.5e-6 rad at 1.0, 1.8e-7 at 0.5).
    stiff_h : float
        ``method="auto"`` integrates with Rodas4 when RK4's stability-limited step is below
        this (s): the robust designs (up to ``sx_max_n`` machines ``auto`` takes the method
        measured per controller, ``symdfl.sim.simulate.AUTO_METHOD``, in any case).
    rodas_tol : float
        Rodas4's rtol = atol: delta error <= 1.1e-7 rad against Radau (tests/test_rosenbrock.py).
    dopri_tol : float
        Dormand-Prince 5(4)'s rtol = atol (``method="dopri5"``, and ``auto``'s choice with the
        conventional exciters): with AVR + PSS delta error <= 1.4e-7 rad against Radau over all
        83 built-in scenarios at 1e-9 (at 1e-8: 1.4e-6 on Kundur's tie_7_8 run; at 1e-7: 1.6e-6
        on the 39-bus case); with the plain AVR 1e-10, because at 1e-9 a stable 39-bus run
        (L1-2@1) reached 1.1e-6 (7.6e-8 at 1e-10; measured 2026-12-21, benchmarks/bench_auto.py).
    rodas_h_max, rodas_h0, rodas_h_min : float
        For both adaptive methods (Rodas4, Dormand-Prince): the largest step, the first step
        of a stage, and the step below which the run gives up (s).
    rodas_dt_out : float
        Output spacing of adaptive runs (s): longer steps get cubic Hermite samples in between.
    rodas_roll : int
        Adaptive step attempts per compiled roll-out (baked into generated code).
    rodas_stages : int
        Network stages an adaptive roll-out carries, up to ``sx_max_n`` machines (one above: the
        roll-out copies every stage's parameters, with the n x n network, into each attempt),
        so a run of up to this many stages is one call into the generated code (baked).
    rodas_max_attempts : int
        An adaptive run gives up (SolverError) after this many attempts in one run.
    rodas_max_n : int
        ``method="auto"`` uses Rodas4 (where RK4 is stiff) up to this many machines.  With the
        sparse network solve (``sparse_min_n``) Rodas4 was faster than RK4 at every n measured
        on the robust design's 5 s run: 0.23 / 1.78 s at n = 39, 1.85 / 14.4 s at n = 100,
        6.9 / 78.7 s at n = 200 (2026-12-22, benchmarks/bench_sim_scale.py); with the dense
        solve it had been 9.6 s against RK4's 8.9 s at n = 100, hence the former limit of 60.
    sparse_min_n : int
        Above ``sx_max_n`` machines, from this many on Rodas4's linear solve goes through the
        unreduced network's sparse matrix (:func:`symdfl.sim.netsolve.sparse_network_solver`);
        below, through the reduced network's dense 2n x 2n inverse (set it above any n for
        that reference everywhere).  Measured against the dense solve (the 5 s robust run):
        equal at n = 13 and 16, 1.6 x faster at 20, 3.1 x at 39, 7.7 x at 100.
    rk4_auto_max_steps : int
        Above ``rodas_max_n`` machines ``auto`` still uses Rodas4 where RK4 would need more steps
        than this (the 45-machine NPCC grid's 10 s run: 655,000).
    chunks : tuple of int
        Sizes of the compiled RK4 roll-outs (baked into generated code).
    sx_max_n : int
        Up to this many machines the right-hand side is expanded to SX (baked).
    switch_iter : int
        Regula falsi iterations locating a limiter switch inside an RK4 step (baked).
    switch_depth : int
        Limiter switches located per RK4 step, at most; the depth used is
        ``min(switch_depth, max(2, n))`` (baked; 39-bus AVR+PSS error 3.8e-5 rad with 2,
        6.8e-7 with 8).
    iq_guard : float
        Guard of the law's singularity: |I_q| is kept at least this (p.u.; baked).
    los_deg : float
        Loss of synchronism: the run stops when two internal nodes are more than this apart (deg).
    max_t_end : float
        The longest run (s); longer ones are refused (a case file's times are limited the same).
    max_output_values : int
        A fixed-step run whose samples would hold more numbers than this (about 8 bytes each)
        is refused before it starts, an adaptive one as soon as its accepted steps do, so
        memory stays bounded.
    """

    h_max: float = 5.0e-3
    h_max_exc: float = 2.5e-3
    rk4_stab: float = 0.4
    stiff_h: float = 1.0e-3
    rodas_tol: float = 1.0e-7
    dopri_tol: float = 1.0e-10
    rodas_h_max: float = 0.1
    rodas_dt_out: float = 0.02
    rodas_h0: float = 1.0e-4
    rodas_h_min: float = 1.0e-10
    rodas_roll: int = 256
    rodas_stages: int = 4
    rodas_max_attempts: int = 1_000_000
    rodas_max_n: int = 1000
    sparse_min_n: int = 13
    rk4_auto_max_steps: int = 200_000
    chunks: tuple[int, ...] = (400, 40)
    sx_max_n: int = 12
    switch_iter: int = 3
    switch_depth: int = 8
    iq_guard: float = 1e-3
    los_deg: float = 180.0
    max_t_end: float = 600.0
    max_output_values: int = 50_000_000

    #: The fields that generated code depends on.
    CODEGEN_FIELDS = ("rodas_roll", "rodas_stages", "chunks", "sx_max_n", "switch_iter", "switch_depth",
                      "iq_guard")

    #: Upper bounds of the baked counts: the generated code grows linearly with each (a
    #: roll-out of 512 attempts of 12 machines took 23.6 s to compile, 2026-12-22), so a larger
    #: value is refused rather than left to a build that runs for many minutes.
    BAKED_MAX = {"rodas_roll": 2048, "rodas_stages": 16, "chunks": 4000, "switch_iter": 50,
                 "switch_depth": 64}

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if not vals or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                   and x == x and x > 0 and x != float("inf") for x in vals):
                raise DataError(f"options: {f.name}: must be finite and > 0, got {v!r}")
            if "int" in str(f.type) and not all(isinstance(x, int) for x in vals):
                raise DataError(f"options: {f.name}: must be a whole number, got {v!r}")
            top = self.BAKED_MAX.get(f.name)
            if top is not None and max(vals) > top:
                raise DataError(f"options: {f.name}: at most {top} (it is baked into generated "
                                f"code, which grows with it), got {v!r}")

    def codegen_key(self) -> str:
        """The baked fields as text, for the code-cache key."""
        d = asdict(self)
        return ";".join(f"{k}={d[k]!r}" for k in self.CODEGEN_FIELDS)

    def chunks_for(self, n: int) -> tuple[int, ...]:
        """RK4 roll-out sizes for ``n`` machines: all of ``chunks`` up to ``sx_max_n``
        machines; above, only the smallest (CasADi built the 400-step roll-out of 100 machines
        in 2.5 s, against 0.17 s for 40 steps, and there one step costs far more than a call).

        Parameters
        ----------
        n : int
            Machines.
        """
        return self.chunks if n <= self.sx_max_n else (min(self.chunks),)

    def rodas_roll_for(self, n: int) -> int:
        """Adaptive step attempts per roll-out for ``n`` machines: ``rodas_roll`` up to
        ``sx_max_n`` machines, at most 16 above (one attempt there costs far more than a call,
        and a run that ends early would leave the rest of a long roll-out's outputs unused).

        Parameters
        ----------
        n : int
            Machines.
        """
        return self.rodas_roll if n <= self.sx_max_n else min(self.rodas_roll, 16)

    def stages_for(self, n: int) -> int:
        """Network stages per adaptive roll-out for ``n`` machines (``rodas_stages``).

        Parameters
        ----------
        n : int
            Machines.
        """
        return self.rodas_stages if n <= self.sx_max_n else 1

    def switch_depth_for(self, n: int) -> int:
        """Limiter switches located per RK4 step for ``n`` machines.

        Parameters
        ----------
        n : int
            Machines.
        """
        return min(self.switch_depth, max(2, n))


#: The defaults.
DEFAULT_OPTIONS = SimOptions()
