"""Synthetic n-machine cases for scaling studies (benchmarks only; not a published system).

Each machine has its own terminal bus and step-up transformer to an HV bus; every HV bus is
tied to the infinite bus, and the HV buses form a ring with random chords.  Machine data are the
Wang et al. (1997) machine 1 with inertia and T'd0 varied by +-20 %; lossless; every machine
at Pm = 0.8, Vt = 1.0; one scenario: a fault near the first HV bus on its ring line.
"""

from __future__ import annotations

import numpy as np

from .load import loads_case
from .types import Case


def synthetic_case_text(n: int, seed: int = 0) -> str:
    """The TOML text of a synthetic case (module docstring).

    Parameters
    ----------
    n : int
        Machines.
    seed : int
        The random network's and data's seed.

    Returns
    -------
    str
    """
    rng = np.random.default_rng(seed)
    out = [f'[system]\nname = "synthetic{n}"\nomega0 = 314.159\n']
    for i in range(n):
        out.append(f'[[bus]]\nid = "T{i}"\n[[bus]]\nid = "H{i}"\n')
    out.append('[[bus]]\nid = "INF"\n')
    lines = []
    for i in range(n):
        lines.append((f"X{i}", f"T{i}", f"H{i}", 0.12))                       # transformer
        lines.append((f"I{i}", f"H{i}", "INF", float(rng.uniform(0.3, 0.6))))  # tie to the grid
        if n > 2 or i == 0:
            lines.append((f"R{i}", f"H{i}", f"H{(i + 1) % n}", float(rng.uniform(0.3, 0.6))))
    for k in range(n // 3):                                                   # random chords
        a, b = (int(v) for v in rng.choice(n, 2, replace=False))
        lines.append((f"C{k}", f"H{a}", f"H{b}", float(rng.uniform(0.4, 0.8))))
    for name, a, b, x in lines:
        out.append(f'[[line]]\nname = "{name}"\nfrom = "{a}"\nto = "{b}"\nx = {x:.4f}\n')
    for i in range(n):
        out.append(f'[[machine]]\nname = "G{i}"\nbus = "T{i}"\nH = {4.0 * rng.uniform(0.8, 1.2):.3f}\n'
                   f'D = 5.0\nxd = 1.863\nxd_p = 0.257\nTd0_p = {6.9 * rng.uniform(0.8, 1.2):.3f}\n'
                   f'kc = 1.0\nxad = 1.712\nEf_min = -3.0\nEf_max = 6.0\n')
    out.append('[infinite_bus]\nbus = "INF"\nV = 1.0\nangle_deg = 0.0\n')
    pm = ", ".join(f"G{i} = 0.8" for i in range(n))
    vt = ", ".join(f"G{i} = 1.0" for i in range(n))
    out.append(f'[[operating_point]]\nname = "base"\nPm = {{ {pm} }}\nVt = {{ {vt} }}\n')
    out.append('[[scenario]]\nname = "fault_R0"\noperating_point = "base"\n'
               'fault = { line = "R0", location = 0.05, t_fault = 0.1, t_open = 0.2 }\nt_end = 5.0\n')
    out.append('[design]\nv = 0.05\nlambda = 0.99\nTd0_uncertainty = 0.1\nEf_ceiling_factor = 5.0\n')
    for i in range(n):
        out.append(f'[design.machine.G{i}]\nQ = [500, 10, 2000]\nPe_max = 1.2\n')
    return "".join(out)


def synthetic_case(n: int, seed: int = 0) -> Case:
    """A synthetic case, loaded (:func:`synthetic_case_text`).

    Parameters
    ----------
    n : int
        Machines.
    seed : int
        The seed.

    Returns
    -------
    Case
    """
    return loads_case(synthetic_case_text(n, seed), f"<synthetic n={n} seed={seed}>")
