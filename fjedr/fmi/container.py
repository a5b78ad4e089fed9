"""The closed loop as one container FMU: the JSON description ``fmucontainer`` (PyPI
``fmu-manipulation-toolbox``) assembles from an SSP system structure."""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

from .ssd import SystemStructure, format_value

__all__ = ["container_description"]


def container_description(s: SystemStructure, *, sequential: bool, step_size: float,
                          outputs: Iterable[tuple[str, str, str]] = (), name: str | None = None) -> dict:
    """The JSON description for ``fmucontainer`` of the loop ``s`` (one container FMU).

    The embedded FMUs are named by their source file names; links are the SSD
    connections, start values its parameter bindings (the toolbox's own SSP reader
    drops those, and its scheduling flag too, hence JSON).  ``sequential`` steps
    the FMUs one after the other in component order (controller first: each sees
    the outputs just computed = Gauss-Seidel); otherwise all step on the previous
    step's outputs (Jacobi).  ``outputs`` = (component, variable, exposed name).
    """
    fmu_of = {c.name: Path(c.source).name for c in s.components.values()}
    return {
        "name": name or f"{s.name}_{'sequential' if sequential else 'parallel'}.fmu",
        "step_size": step_size,
        "sequential": bool(sequential),
        "mt": False,
        "auto_link": False, "auto_input": False, "auto_output": False, "auto_parameter": False,
        "fmu": list(fmu_of.values()),
        "link": [[fmu_of[c.start_element], c.start_connector, fmu_of[c.end_element], c.end_connector]
                 for c in s.connections],
        "output": [[fmu_of[comp], var, exposed] for comp, var, exposed in outputs],
        "start": [[fmu_of[comp.name], var, format_value(value)] for comp in s.components.values()
                  for var, value in comp.parameters.items()],
    }
