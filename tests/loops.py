"""The in-process loops the FMU and native tests compare with: computed once per test process, and their length.

Each equivalence test runs 20 s (the length the claims in docs/native.md are made for). arm3's Python plant
(Pinocchio, 17 substeps an interval) takes about 5 s for a 20 s loop, and the tests run it a dozen times, so
the fast suite runs arm3 for 5 s and the slow suite for the full 20 s.
"""
from __future__ import annotations

import functools

import pytest

from fjedr.core.params import load_plant
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate

TS = 0.01
FULL = 20.0
FAST_SHARE = {"arm3": 0.25}
"""Share of the full length the fast suite runs, where it is not all of it."""


def loop_cases(models, full: float = FULL) -> list:
    """``(model, stop_time)`` parameters: ``full`` for every model; for a model in FAST_SHARE its share of it, and
    ``full`` as a slow case."""
    cases = []
    for m in models:
        if m in FAST_SHARE:
            fast = full * FAST_SHARE[m]
            cases += [pytest.param(m, fast, id=f"{m}-{fast:g}s"),
                      pytest.param(m, full, id=f"{m}-{full:g}s", marks=pytest.mark.slow)]
        else:
            cases.append(pytest.param(m, full, id=m))
    return cases


def steps(stop_time: float) -> int:
    """Controller samples in ``stop_time`` at TS."""
    return int(round(stop_time / TS))


@functools.lru_cache(maxsize=None)
def fat_loop(model: str, stop_time: float):
    """``fjedr simulate`` of ``model`` with its ``fat`` preset at TS (shared: do not modify the result)."""
    plant = load_plant(model)
    return simulate(plant, make_controller("fat", plant, TS)[0], stop_time, TS)
