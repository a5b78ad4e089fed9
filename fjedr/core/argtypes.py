"""argparse value types shared by the ``fjedr`` subcommands: a bad number is a usage error (exit 2)."""
from __future__ import annotations

import argparse
import contextlib
import math
from typing import Iterator, Mapping

from ..errors import ParamError

__all__ = ["positive_float", "int_at_least", "out_dir", "flag_errors"]


def positive_float(text: str) -> float:
    """A positive finite number (seconds, rates, factors)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number")
    return v


def int_at_least(low: int):
    """The type of an integer option whose value must be >= ``low``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{text!r} must be an integer >= {low}")
        return v
    parse.__name__ = f"integer >= {low}"
    return parse


def out_dir(text: str) -> str:
    """An output folder: an existing folder, or one that can be created (checked before any work is done)."""
    import os
    from pathlib import Path

    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder")
    parent = p
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: {parent} is not a writable folder")
    return text


@contextlib.contextmanager
def flag_errors(flags: Mapping[str, str]) -> Iterator[None]:
    """Re-word a library :class:`ParamError` about a function parameter as one about its command-line flag.

    Library functions name their parameters (``make_cases(): robust = -1: ...``); a command that
    passes an option through wraps the call, ``with flag_errors({"robust": "--robust"}): ...``, so the
    user reads ``--robust = -1: ...``.  Errors about other keys pass unchanged.
    """
    try:
        yield
    except ParamError as exc:
        flag = flags.get(exc.key)
        if flag is None:
            raise
        raise ParamError(flag, flag, exc.value, exc.rule) from None
