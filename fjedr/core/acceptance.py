"""Acceptance: the tracking bounds a run is checked against, the disturbed plant of the robustness study, a tuning case."""
from __future__ import annotations

import dataclasses

import numpy as np

from .params import DisturbanceParams, PlantParams

__all__ = ["BOUNDS", "WEIGHT_BOUND", "violations", "disturbed_plant", "Case"]

BOUNDS = {"rms_error": 0.02, "max_abs_error": 0.05, "saturation_fraction_after_2s": 0.05}
"""Tracking bounds of the controller issue (rad, rad, share of samples), per joint, errors over 10-20 s."""

WEIGHT_BOUND = 1e3
"""A weight-matrix norm above this counts as unbounded (divergent adaptation)."""


def violations(summary: dict, relax: float = 1.0) -> list[str]:
    """The bounds of :data:`BOUNDS` (times ``relax``) a run summary violates, as readable text."""
    if not summary.get("finite", False):
        return ["states not finite (the run diverged)"]
    out = [f"{key} = {max(summary[key]):.4g} > {relax * bound:.4g}"
           for key, bound in BOUNDS.items() if max(summary[key]) > relax * bound]
    out += [f"max_abs_u[{i + 1}] = {u:.4g} V > u_max = {um:.4g} V"
            for i, (u, um) in enumerate(zip(summary.get("max_abs_u", ()), summary.get("u_max", ()))) if u > um]
    worst_w = max(summary.get("max_weight_norm", {}).values(), default=0.0)
    if not worst_w < WEIGHT_BOUND:
        out.append(f"max weight norm = {worst_w:.4g} >= {WEIGHT_BOUND:g}")
    return out


def disturbed_plant(plant: PlantParams, share: float) -> PlantParams:
    """``plant`` with a constant disturbance phi of ``share`` times its smallest u_max (V)."""
    amp = float(share * np.min(plant.joint.u_max))
    return dataclasses.replace(plant, disturbance=DisturbanceParams(kind="constant", amplitude=amp))


@dataclasses.dataclass(frozen=True)
class Case:
    """One plant a candidate is run on, and the relaxation of the bounds there."""

    label: str
    plant: PlantParams
    relax: float = 1.0
    delay: int = 0
    """Samples between command and application, see :func:`fjedr.sim.loop.simulate`."""
