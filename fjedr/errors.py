"""fjedr's error classes that every layer raises (the bottom of the package: imports nothing of fjedr)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ParamError"]


class ParamError(ValueError):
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
