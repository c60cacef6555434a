"""Error hierarchy of symdfl.

Every error a user can trigger with bad input or a failing solver is a
:class:`SymdflError`; builtins are mixed in so that ``except ValueError``
still works for bad values.
"""

from __future__ import annotations

import numpy as np


class SymdflError(Exception):
    """Root of every error raised on purpose by symdfl."""


class DataError(SymdflError, ValueError):
    """Bad case data: the message names the file, the field and what is wrong."""


class PowerFlowError(SymdflError, RuntimeError):
    """The power flow did not converge (message: largest mismatch and where)."""


class NetworkError(SymdflError, ValueError):
    """A network that cannot be reduced (isolated bus, singular admittance)."""


class SingularLawError(SymdflError, ArithmeticError):
    """The DFL law is evaluated where it is singular (I_q = 0)."""


class RiccatiError(SymdflError, np.linalg.LinAlgError):
    """No stabilizing Riccati solution: the message names the machine and why."""


class SolverError(SymdflError, RuntimeError):
    """A numerical solver (LMI, integrator) failed or returned a non-optimal status."""


class CertificateError(SymdflError):
    """A certificate failed verification."""


class CodegenError(SymdflError, RuntimeError):
    """Generated C code failed to compile or load."""
