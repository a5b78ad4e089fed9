"""fjedr's one error hierarchy (the bottom of the package: imports nothing of fjedr).

Every error fjedr raises on purpose derives from :class:`FjedrError` and carries the exit code
the command line ends with:

- :class:`InputError` (exit 2): a bad file, parameter, limit, archive, port map, FMU state or study;
- :class:`RunError` (exit 1): the run itself failed (an FMU error, a build that cannot be done here,
  a runaway loop, a timeout).

Each concrete class keeps the standard-library base it had (``ValueError``, ``RuntimeError``,
``TimeoutError`` ...), so code that catches those still works.  ``fjedr.cli.main`` maps the
hierarchy once: one line ``fjedr: error: ...`` on stderr and :attr:`FjedrError.exit_code`;
``KeyboardInterrupt`` ends in 130.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FjedrError", "InputError", "RunError", "ParamError", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE",
           "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
"""Exit codes: done; the run itself failed; bad input (command line, file, parameter, limit); SIGINT."""


class FjedrError(Exception):
    """The base of every error fjedr raises on purpose; :attr:`exit_code` is the command line's exit status."""

    exit_code: int = EXIT_FAILED


class InputError(FjedrError):
    """Bad input: a file, key, value or option that breaks a rule; the message names it (exit 2)."""

    exit_code = EXIT_USAGE


class RunError(FjedrError):
    """The run itself failed (an FMU error, a build that cannot be done here, a runaway, a timeout; exit 1)."""

    exit_code = EXIT_FAILED


class ParamError(InputError, ValueError):
    """One invalid parameter: names the file, the key, the value and the rule."""

    def __init__(self, file: str | Path | None, key: str, value: Any, rule: str):
        self.file, self.key, self.value, self.rule = str(file or "<params>"), key, value, rule
        super().__init__(f"{self.file}: {key} = {_show(value)}: {rule}")


def _show(value: Any) -> str:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, tuple):
        value = list(value)
    return repr(value)
