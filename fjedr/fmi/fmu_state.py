"""FMU states: plain data in, plain data out, never pickle; serialized with a checked header.

The FMUs of ``fmu_src/`` save their whole internal state (parameters, inputs,
plant state vector, controller weights and filter memories, time and sample
counter) as one nested dict of str / int / float / bool / None / list / dict.
Strict JSON has no NaN or infinities, and a rejected NaN input may still sit in
an FMU's input buffer, so non-finite floats are written as ``{"float": "nan"}``,
``{"float": "inf"}`` or ``{"float": "-inf"}``.  Finite floats go through
``repr`` (the shortest string that reads back to the same double), so a
serialise / deserialise round trip is bit-identical.

Serialized layout (version 2), one ASCII header line then the JSON payload::

    FJEDR-FMU-STATE <version> <model> <crc32 of payload, 8 hex digits> <payload length>\n<payload>

The native loader of the linux64 binaries (``fmu_src/fjedr_fmi_loader.c``) checks
the same header in ``fmi2DeSerializeFMUstate`` before Python sees the bytes, so
random bytes, a truncated state or the state of another FMU (another n) are
refused with fmi2Error at that call.
"""
from __future__ import annotations

import json
import math
import re
import zlib
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["FORMAT", "VERSION", "MAGIC", "StateError", "jsonable", "from_jsonable", "to_bytes", "from_bytes",
           "header", "check_header"]

FORMAT = "fjedr.fmu-state"
"""Value of the ``format`` key of every FMU state."""
VERSION = 2
"""Layout version of the FMU state (2: serialized with the checked header line)."""
MAGIC = b"FJEDR-FMU-STATE "
"""First bytes of every serialized FMU state."""
_HEAD = re.compile(rb"FJEDR-FMU-STATE (\d+) (\S+) ([0-9a-f]{8}) (\d+)")

_NONFINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


class StateError(InputError, ValueError):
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
    """Serialise a state made by :func:`jsonable` (with :func:`header` keys): header line + strict JSON."""
    payload = json.dumps(state, allow_nan=False, separators=(",", ":")).encode("utf-8")
    model = str(state.get("model") or "unknown")
    if not re.fullmatch(r"\S{1,255}", model):
        raise StateError(f"FMU model name {model!r} cannot go into a state header")
    head = f"{MAGIC.decode()}{VERSION} {model} {zlib.crc32(payload):08x} {len(payload)}\n".encode("ascii")
    return head + payload


def from_bytes(data: bytes, model: str | None = None) -> dict:
    """Parse bytes written by :func:`to_bytes`; header, ``model`` (if given), length and CRC-32 are checked."""
    data = bytes(data)
    nl = data.find(b"\n", 0, 512)
    m = _HEAD.fullmatch(data[:nl]) if data.startswith(MAGIC) and nl > 0 else None
    if m is None:
        raise StateError(f"not a fjedr FMU state (no {MAGIC.decode().strip()!r} header)")
    version, owner, crc, length = int(m[1]), m[2].decode("ascii", "replace"), int(m[3], 16), int(m[4])
    payload = data[nl + 1:]
    if version != VERSION:
        raise StateError(f"fjedr FMU state of layout version {version}, this FMU reads version {VERSION}")
    if model is not None and owner != model:
        raise StateError(f"the state belongs to FMU {owner}, not {model}")
    if length != len(payload):
        raise StateError(f"truncated or padded state: {length} payload bytes announced, {len(payload)} given")
    if zlib.crc32(payload) != crc:
        raise StateError("damaged state: CRC-32 mismatch")
    try:
        state = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StateError(f"serialized FMU state is not valid JSON: {exc}") from None
    if not isinstance(state, dict):
        raise StateError("serialized FMU state is not a JSON object")
    return state


def header(model: str, build_id: str) -> dict:
    """The identifying keys every FMU state starts with."""
    return {"format": FORMAT, "version": VERSION, "model": model, "build": build_id}


def check_header(state: Any, model: str) -> None:
    """Raise :class:`StateError` unless ``state`` is a state of this layout :data:`VERSION` of FMU ``model``."""
    if not isinstance(state, dict):
        raise StateError(f"FMU state must be a dict, got {type(state).__name__}")
    if state.get("format") != FORMAT or state.get("version") != VERSION:
        raise StateError(f"not an fjedr FMU state of version {VERSION} "
                         f"(format={state.get('format')!r}, version={state.get('version')!r})")
    if state.get("model") != model:
        raise StateError(f"state belongs to FMU {state.get('model')!r}, not {model!r}")
