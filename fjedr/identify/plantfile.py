"""Writing a plant file (TOML) that :func:`fjedr.params.load_plant` reads back to the same values."""
from __future__ import annotations

import dataclasses

from ..core.params import PlantParams

__all__ = ["plant_toml"]


def _value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(float(v))          # repr: the float read back is the float written


def _table(obj, skip=()) -> list[str]:
    return [f"{f.name} = {_value(getattr(obj, f.name))}" for f in dataclasses.fields(obj) if f.name not in skip]


def plant_toml(p: PlantParams, header: list[str]) -> str:
    """TOML text of plant ``p`` with ``header`` lines as the leading comment (URDF plants are not written here)."""
    lines = [("# " + h).rstrip() for h in header]
    lines += [f"name = {_value(p.name)}", f"description = {_value(p.description)}", f"n = {p.n}", "",
              "[rigid]", f"kind = {_value(p.kind)}"] + _table(p.rigid)
    lines += ["", "[joint]"] + _table(p.joint)
    lines += ["", "[measurement]"] + _table(p.measurement)
    return "\n".join(lines) + "\n"
