"""Small helpers shared by the command implementations: progress lines, name lists, the
controller subset and the Dask scheduler address."""

from __future__ import annotations

import os
import sys

from ..control.controllers import CONTROLLERS, applicable_controllers
from ..errors import DataError
from ..parallel import SCHEDULER_ENV


def progress(msg: str) -> None:
    """Print a progress line on stderr.

    Parameters
    ----------
    msg : str
        The line.
    """
    print(msg, file=sys.stderr, flush=True)


def name_list(arg: str) -> list[str]:
    """A comma-separated option value as a list of names.

    Parameters
    ----------
    arg : str
        The option's value.
    """
    return [x.strip() for x in arg.split(",") if x.strip()]


def controller_list(case, arg: str | None) -> list[str]:
    """--controllers: a comma-separated subset (checked), default every applicable one.

    Parameters
    ----------
    case : Case
        The case.
    arg : str or None
        The option's value.
    """
    if not arg:
        return applicable_controllers(case)
    ctls = name_list(arg)
    for c in ctls:
        if c not in CONTROLLERS:
            raise DataError(f"--controllers: unknown controller {c!r} (choose from {', '.join(CONTROLLERS)})")
    return ctls


def scheduler_address(args) -> str | None:
    """--scheduler, else $DASK_SCHEDULER_ADDRESS, else None (local processes).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    addr = getattr(args, "scheduler", None) or os.environ.get(SCHEDULER_ENV) or None
    return addr.strip() if addr else None


def ran_on_line(backend: str, where: str, placed) -> str:
    """One line saying where a batch ran.

    Parameters
    ----------
    backend : str
        ``"local"`` or ``"dask"``.
    where : str
        The place (processes or the scheduler's address).
    placed : iterable of str
        The worker (host:pid) of each result.
    """
    return f"ran on: {where} ({backend}; {len(set(placed))} worker(s))"
