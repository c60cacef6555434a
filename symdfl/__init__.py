"""symdfl: the robust decentralized DFL excitation controller of Wang, Guo & Hill
(Automatica 33(9), 1997), derived symbolically, certified by LMIs and simulated with
generated C code.

The pipeline, in data-flow order, and its public calls::

    case = symdfl.load_case("wang1997")                    # case data
    op = symdfl.solve_power_flow(case, case.operating_points[0])   # operating point
    deriv = symdfl.derive(case.n)                          # symbolic model and DFL law
    audit = symdfl.audit(case)                             # derivation against the paper
    des = symdfl.design(case)                              # bounds, Riccati (21), gains (23)
    cert = symdfl.certify(case, "designed", out=path)      # LMI certificate
    symdfl.check_certificate(path)                         # exact re-check, no solver
    tr = symdfl.simulate(case, "case1", "robust")          # generated-code simulation
    cct = symdfl.critical_clearing_time(case, "case1", "robust")
    cmp = symdfl.compare(case, ["robust", "avr_pss"])      # every scenario x controller

Every error raised on purpose is a :class:`SymdflError`.
"""

from .analysis.audit import AuditResult
from .analysis.audit import run_audit as audit
from .analysis.cct import critical_clearing_time
from .analysis.certified import certified_cct
from .analysis.compare import Comparison, compare
from .analysis.hypotheses import audit_assumptions
from .analysis.modes import modes
from .analysis.study import study
from .certification.certify import CertifyResult, certify, synthesize
from .certification.verify import check_certificate
from .control.controllers import CONTROLLERS, applicable_controllers, controller_gains
from .control.robust import DesignResult, MachineResult
from .control.robust import design_case as design
from .data.load import BUILTIN_CASES, load_case, loads_case
from .data.types import Case
from .errors import (CertificateError, CodegenError, DataError, NetworkError, PowerFlowError,
                     RiccatiError, SingularLawError, SolverError, SymdflError)
from .grid.powerflow import OperatingPoint, solve_power_flow
from .options import DEFAULT_OPTIONS, SimOptions
from .report.mainjob import run
from .sim.simulate import simulate
from .sim.trajectory import Trajectory
from .symbolic.dfl import DFLDerivation, derive

__all__ = [
    "load_case", "loads_case", "solve_power_flow", "derive", "audit", "design", "certify",
    "check_certificate", "synthesize", "simulate", "critical_clearing_time", "certified_cct",
    "compare", "modes",
    "study", "audit_assumptions", "controller_gains", "applicable_controllers", "run",
    "Case", "OperatingPoint", "DFLDerivation", "AuditResult", "DesignResult", "MachineResult",
    "CertifyResult", "Trajectory", "Comparison", "SimOptions", "DEFAULT_OPTIONS",
    "CONTROLLERS", "BUILTIN_CASES",
    "SymdflError", "DataError", "PowerFlowError", "NetworkError", "SingularLawError",
    "RiccatiError", "SolverError", "CertificateError", "CodegenError", "__version__",
]

__version__ = "0.1.0"
