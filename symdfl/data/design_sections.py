"""Parsers of the controller-related sections: ``[design]`` (with ``[design.avr]`` and
``[design.pss]``), ``[paper_gains]``, ``[paper_gains_alt]`` and ``[paper]``."""

from __future__ import annotations

from typing import Any

from .fields import LIMITS as L
from .fields import Table, finite_number
from .types import DesignSpec, ExciterSpec, MachineDesign, PaperClaim, PaperReference


def parse_exciter(top: Table, mnames: list[str]) -> ExciterSpec:
    """``[design.avr]`` and ``[design.pss]`` (both optional, defaults of ExciterSpec).

    Parameters
    ----------
    top : Table
        The whole file.
    mnames : list of str
        The machine names.
    """
    base = ExciterSpec()
    if not top.has("design"):
        return base
    d = top.sub("design")
    kw: dict[str, Any] = {}
    if d.has("avr"):
        a = d.sub("avr")
        a.unknown({"K_A", "T_R"})
        kw["K_A"] = a.num("K_A", base.K_A, positive=True, lim=L["K_A"])
        kw["T_R"] = a.num("T_R", base.T_R, positive=True, lim=L["T_R"], unit="s")
    if d.has("pss"):
        p = d.sub("pss")
        p.unknown({"T_W", "T2", "zeta", "K_S", "T1"})
        kw["T_W"] = p.num("T_W", base.T_W, positive=True, lim=L["T_W"], unit="s")
        kw["T2"] = p.num("T2", base.T2, positive=True, lim=L["T_lead"], unit="s")
        kw["zeta"] = p.num("zeta", base.zeta, positive=True, lim=L["zeta"])
        for key in ("K_S", "T1"):
            if p.has(key):
                t = p.sub(key)
                t.unknown(set(mnames))
                lim = L["K_S"] if key == "K_S" else L["T_lead"]
                kw[key] = tuple((mn, t.num(mn, positive=True, lim=lim)) for mn in mnames if t.has(mn))
    return ExciterSpec(**kw)


def parse_gain_rows(top: Table, key: str, mnames: list[str], *, partial: bool):
    """[k_delta, k_omega, k_Pe] per machine: every machine, or (``partial``) a dict of some.

    Parameters
    ----------
    top : Table
        The whole file.
    key : str
        The section (``paper_gains`` or ``paper_gains_alt``).
    mnames : list of str
        The machine names.
    partial : bool
        Some machines may be missing.
    """
    pg = top.sub(key)
    pg.unknown(set(mnames))
    rows = {}
    for mn in mnames:
        if mn not in pg.data:
            if partial:
                continue
            raise pg.err(mn, "required field is missing (a gain row for every machine)")
        row = pg.data[mn]
        if not isinstance(row, list) or len(row) != 3 or not all(finite_number(k) for k in row):
            raise pg.err(mn, f"expected [k_delta, k_omega, k_Pe] (3 finite numbers), got {row!r}")
        if max(abs(float(k)) for k in row) > L["gain"][1]:
            raise pg.err(mn, f"gains must be within +-{L['gain'][1]:g}, got {row!r}")
        rows[mn] = tuple(float(k) for k in row)
    return rows if partial else tuple(rows[mn] for mn in mnames)


def parse_design(top: Table, mnames: list[str], classical: frozenset[str] = frozenset()) -> DesignSpec:
    """``[design]``: the uncertainty data and every flux-decay machine's choices (Section 4).

    A classical machine has no excitation to design: it must not have a
    ``[design.machine.NAME]`` table, and its row of :attr:`DesignSpec.machines` is a placeholder
    (Q = I, |Pe|max = 1, the section's v and lambda) that every consumer skips.

    Parameters
    ----------
    top : Table
        The whole file.
    mnames : list of str
        The machine names.
    classical : frozenset of str
        The classical machines' names.
    """
    d = top.sub("design")
    d.unknown({"v", "lambda", "Td0_uncertainty", "Ef_ceiling_factor", "machine", "paper_v",
               "avr", "pss"})
    v = d.num("v", positive=True, lim=L["v"])
    lam = d.num("lambda", positive=True, lim=L["lambda"])
    if not lam < 1:
        raise d.err("lambda", f"must be < 1 (lambda E^T E < I with E = 1), got {lam}")
    unc = d.num("Td0_uncertainty", nonneg=True, lim=L["Td0_uncertainty"])
    if not unc < 1:
        raise d.err("Td0_uncertainty", f"must be < 1 (a fraction of T'd0), got {unc}")
    ceil = d.num("Ef_ceiling_factor", hi=L["Ef_ceiling"][1])
    if not ceil > 1:
        raise d.err("Ef_ceiling_factor", f"must be > 1 (E_f may reach this multiple of E_q), got {ceil}")
    mt = d.sub("machine")
    mt.unknown(set(mnames))
    rows = []
    for mn in mnames:
        if mn in classical:
            if mn in mt.data:
                raise mt.err(mn, "a classical machine is not excited: it has no design choices "
                                 "(remove this table)")
            rows.append(MachineDesign(mn, (1.0, 1.0, 1.0), 1.0, v, lam))
            continue
        if mn not in mt.data:
            raise mt.err(mn, "required table is missing ([design.machine.NAME] for every "
                             "flux-decay machine)")
        t = mt.sub(mn)
        t.unknown({"Q", "Pe_max", "v", "lambda", "loss_factor"})
        Q = t.data.get("Q")
        if (not isinstance(Q, list) or len(Q) != 3
                or not all(finite_number(q) and L["Q"][0] <= q <= L["Q"][1] for q in Q)):
            raise t.err("Q", f"expected the diagonal of Q_i as 3 numbers in [{L['Q'][0]:g}, "
                             f"{L['Q'][1]:g}], got {Q!r}")
        lam_i = t.num("lambda", lam, positive=True, lim=L["lambda"])
        if not lam_i < 1:
            raise t.err("lambda", f"must be < 1, got {lam_i}")
        rho = t.num("loss_factor", 1.0, hi=L["loss_factor"][1])
        if not rho >= 1:
            raise t.err("loss_factor", f"must be >= 1 (|Y_ij| / |B_ij| is never below 1), got {rho}")
        rows.append(MachineDesign(mn, tuple(float(q) for q in Q),
                                  t.num("Pe_max", positive=True, lim=L["Pe_max"], unit="p.u."),
                                  t.num("v", v, positive=True, lim=L["v"]), lam_i, rho))
    paper_v = d.num("paper_v", positive=True, lim=L["v"]) if d.has("paper_v") else None
    return DesignSpec(unc, ceil, tuple(rows), paper_v)


def parse_paper_gains(top: Table, mnames: list[str]):
    """``(paper_gains, paper_gains_alt)``: the printed gains and the other OCR reading (which
    overrides some of their rows), each None when absent.

    Parameters
    ----------
    top : Table
        The whole file.
    mnames : list of str
        The machine names.
    """
    paper_gains = parse_gain_rows(top, "paper_gains", mnames, partial=False) if top.has("paper_gains") else None
    paper_gains_alt = None
    if top.has("paper_gains_alt"):
        if paper_gains is None:
            raise top.err("paper_gains_alt", "needs [paper_gains] (it overrides some of its rows)")
        over = parse_gain_rows(top, "paper_gains_alt", mnames, partial=True)
        paper_gains_alt = tuple(over.get(mn, row) for mn, row in zip(mnames, paper_gains, strict=True))
    return paper_gains, paper_gains_alt


def parse_paper(top: Table, mnames: list[str], op_names: set[str],
                scenario_names: set[str]) -> PaperReference | None:
    """``[paper]``: what the source publication prints, to compare against (optional).

    Parameters
    ----------
    top : Table
        The whole file.
    mnames : list of str
        The machine names.
    op_names : set of str
        The operating points' names.
    scenario_names : set of str
        The scenarios' names.
    """
    if not top.has("paper"):
        return None
    p = top.sub("paper")
    p.unknown({"source", "printed_delta_deg", "operating_point_note", "claim", "claims_note"})
    printed = []
    if p.has("printed_delta_deg"):
        pd = p.sub("printed_delta_deg")
        pd.unknown(op_names)
        for opn in pd.data:
            row = pd.sub(opn)
            row.unknown(set(mnames))
            printed.append((opn, tuple(row.num(m, lim=L["angle_deg"]) for m in mnames)))
    claims = []
    for t in p.array("claim", required=False):
        t.path = "paper." + t.path
        t.unknown({"figure", "scenario", "controller", "claim", "t_end", "label"})
        sc = t.str("scenario")
        if sc not in scenario_names:
            raise t.err("scenario", f"no scenario named {sc!r}")
        ctl = t.str("controller", "paper")
        if ctl not in ("paper", "none"):
            raise t.err("controller", f"expected 'paper' or 'none', got {ctl!r}")
        claims.append(PaperClaim(t.str("figure"), sc, ctl, t.str("claim"),
                                 t.num("t_end", positive=True, lim=L["t"], unit="s") if t.has("t_end") else None,
                                 t.str("label", sc)))
    def text(key: str) -> str:
        return p.str(key) if p.has(key) else ""
    return PaperReference(text("source"), tuple(printed), text("operating_point_note"),
                          tuple(claims), text("claims_note"))
