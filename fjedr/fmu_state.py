"""JSON-safe FMU states: plain data in, plain data out, never pickle.

The FMUs of ``fmu_src/`` save their whole internal state (parameters, inputs,
plant state vector, controller weights and filter memories, time and sample
counter) as one nested dict of str / int / float / bool / None / list / dict.
Strict JSON has no NaN or infinities, and a rejected NaN input may still sit in
an FMU's input buffer, so non-finite floats are written as ``{"float": "nan"}``,
``{"float": "inf"}`` or ``{"float": "-inf"}``.  Finite floats go through
``repr`` (the shortest string that reads back to the same double), so a
serialise / deserialise round trip is bit-identical.
"""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["FORMAT", "VERSION", "StateError", "jsonable", "from_jsonable", "to_bytes", "from_bytes", "header",
           "check_header"]

FORMAT = "fjedr.fmu-state"
"""Value of the ``format`` key of every FMU state."""
VERSION = 1
"""Layout version of the FMU state."""

_NONFINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


class StateError(ValueError):
    """An FMU state that this FMU cannot restore (wrong FMU, wrong version, damaged)."""


def jsonable(obj: Any) -> Any:
    """Plain JSON-safe copy of ``obj`` (numpy arrays and scalars become lists and Python numbers)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isfinite(x):
            return x
        return {"float": "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")}
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"not JSON-safe state data: {type(obj).__name__} {obj!r}")


def from_jsonable(obj: Any) -> Any:
    """Inverse of :func:`jsonable` (non-finite float markers back to floats)."""
    if isinstance(obj, dict):
        if len(obj) == 1 and "float" in obj and obj["float"] in _NONFINITE:
            return _NONFINITE[obj["float"]]
        return {k: from_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_jsonable(v) for v in obj]
    return obj


def to_bytes(state: dict) -> bytes:
    """Serialise a state made by :func:`jsonable` to UTF-8 strict JSON."""
    return json.dumps(state, allow_nan=False, separators=(",", ":")).encode("utf-8")


def from_bytes(data: bytes) -> dict:
    """Parse bytes written by :func:`to_bytes`."""
    try:
        state = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StateError(f"serialized FMU state is not valid JSON: {exc}") from None
    if not isinstance(state, dict):
        raise StateError("serialized FMU state is not a JSON object")
    return state


def header(model: str, build_id: str) -> dict:
    """The identifying keys every FMU state starts with."""
    return {"format": FORMAT, "version": VERSION, "model": model, "build": build_id}


def check_header(state: Any, model: str) -> None:
    """Raise :class:`StateError` unless ``state`` is a version-1 state of FMU ``model``."""
    if not isinstance(state, dict):
        raise StateError(f"FMU state must be a dict, got {type(state).__name__}")
    if state.get("format") != FORMAT or state.get("version") != VERSION:
        raise StateError(f"not an fjedr FMU state of version {VERSION} "
                         f"(format={state.get('format')!r}, version={state.get('version')!r})")
    if state.get("model") != model:
        raise StateError(f"state belongs to FMU {state.get('model')!r}, not {model!r}")
