"""Command-line front end: ``symdfl powerflow|audit|design|certify|synthesize|modes|check-proof|
cct|compare|study|simulate|run``.

Exit status: 0 success, 1 audit failed or a certificate rejected, 2 bad input (one line
naming the file and field), 3 design has a machine without solution, 4 not certified at the
stated bounds, 5 solver failure.  Library messages name the parameter (``gains: ...``); here
they are given the command-line flag that set it (``--gains: ...``).
"""

from __future__ import annotations

import sys

from ..errors import DataError, NetworkError, PowerFlowError, RiccatiError, SolverError, SymdflError
from .parser import build_parser

#: Library parameter names and the flags that set them.
FLAGS = {"gains": "--gains", "kappa": "--kappa", "alpha": "--alpha", "controller": "--controller",
         "integrator": "--integrator", "t_end": "--t-end", "reading": "--reading"}


def with_flag(message: str) -> str:
    """A library message with its leading parameter name replaced by the flag.

    Parameters
    ----------
    message : str
        The error's text.

    Returns
    -------
    str
    """
    head, sep, rest = message.partition(": ")
    return f"{FLAGS[head]}: {rest}" if sep and head in FLAGS else message


def main(argv: list[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except DataError as exc:
        print(f"symdfl: error: {with_flag(str(exc))}", file=sys.stderr)
        return 2
    except (PowerFlowError, NetworkError, SolverError) as exc:
        print(f"symdfl: solver failed: {exc}", file=sys.stderr)
        return 5
    except RiccatiError as exc:
        print(f"symdfl: design failed: {exc}", file=sys.stderr)
        return 3
    except SymdflError as exc:
        print(f"symdfl: error: {exc}", file=sys.stderr)
        return 2
