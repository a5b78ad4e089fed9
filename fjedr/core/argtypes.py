"""argparse value types shared by the ``fjedr`` subcommands: a bad number is a usage error (exit 2)."""
from __future__ import annotations

import argparse
import math

__all__ = ["positive_float", "int_at_least", "out_dir"]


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
