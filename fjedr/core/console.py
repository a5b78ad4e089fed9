"""How much the command line tells while it works: ``fjedr -q`` (results and errors only), default, ``-v``.

Results (summary tables, written paths) always print.  :func:`info` lines are the
progress of a command (stdout), :func:`detail` lines the finer progress of ``-v``
(stderr).  With ``-q``, :func:`quiet_stderr` also silences the progress other parts
of fjedr write on stderr (analysis, tuning, campaigns) while a command runs.
"""
from __future__ import annotations

import contextlib
import os
import sys

__all__ = ["QUIET", "NORMAL", "VERBOSE", "set_verbosity", "verbosity", "info", "detail", "quiet_stderr"]

QUIET, NORMAL, VERBOSE = 0, 1, 2
_level = NORMAL


def set_verbosity(level: int) -> None:
    """Set the level: :data:`QUIET`, :data:`NORMAL` or :data:`VERBOSE` (higher values count as verbose)."""
    global _level
    _level = max(QUIET, int(level))


def verbosity() -> int:
    """The current level."""
    return _level


def info(message: str) -> None:
    """A progress line on stdout, unless quiet."""
    if _level >= NORMAL:
        print(message, flush=True)


def detail(message: str) -> None:
    """A fine-grained progress line on stderr, only when verbose."""
    if _level >= VERBOSE:
        print(message, file=sys.stderr, flush=True)


@contextlib.contextmanager
def quiet_stderr(active: bool):
    """While active, send ``sys.stderr`` to the null device (restored on exit, also on error)."""
    if not active:
        yield
        return
    saved = sys.stderr
    with open(os.devnull, "w") as null:
        sys.stderr = null
        try:
            yield
        finally:
            sys.stderr = saved
