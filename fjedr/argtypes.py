"""argparse value types shared by the ``fjedr`` subcommands: a bad number is a usage error (exit 2)."""
from __future__ import annotations

import argparse
import math

__all__ = ["positive_float", "int_at_least"]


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
