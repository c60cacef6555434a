"""Command-line front end: ``symdfl powerflow|audit|design|certify|synthesize|modes|check-proof|
cct|compare|study|simulate|run``.

Exit status: 0 success, 1 audit failed or a certificate rejected, 2 bad input (one line
naming the file and field), 3 design has a machine without solution, 4 not certified at the
stated bounds, 5 solver failure.  Library messages name the parameter (``gains: ...``); here
they are given the command-line flag that set it (``--gains: ...``).
"""

from __future__ import annotations

import logging
import os
import sys
import warnings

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


#: Exit status after an interrupt (Ctrl-C) and after the reader of stdout went away.
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    text = " ".join(str(message).split())
    print(f"symdfl: warning: {text.removeprefix('symdfl: ')}", file=sys.stderr, flush=True)


def _quiet_stdout() -> None:
    """After a broken pipe: send what is left for stdout to /dev/null (no error at exit)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Run the command line.

    Warnings are printed one per line (``symdfl: warning: ...``); an interrupt ends with
    :data:`EXIT_INTERRUPTED` and one line, a closed stdout (``| head``) quietly with
    :data:`EXIT_BROKEN_PIPE`.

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
    warnings.showwarning = _one_line_warning
    logging.basicConfig(level=logging.WARNING, format="symdfl: warning: %(message)s")
    try:
        return _run(args)
    except KeyboardInterrupt:
        print("symdfl: interrupted", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE


def _run(args) -> int:
    try:
        out = int(args.func(args))
        sys.stdout.flush()
        return out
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
    except BrokenPipeError:
        raise
    except OSError as exc:              # an output that cannot be written after all
        print(f"symdfl: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
