"""Acceptance of the tuned FAT presets (issue: FAT controller), and the paper preset reported as it is.

Bounds, at Ts = 10 ms from theta(0) = 0 on the paper's reference (or the preset's own):
RMS(e) over 10-20 s <= 0.02 rad, max|e| over 10-20 s <= 0.05 rad, applied voltage
within +-u_max, command saturated in <= 5 % of the samples after 2 s, weights bounded.
Robustness: the same bounds relaxed 2x with every uncertain plant parameter off by up
to +-20 % (seeded sample) and with a constant disturbance of 10 % of u_max.
"""
import dataclasses

import numpy as np
import pytest

from fjedr.params import MODELS_DIR, DisturbanceParams, load_plant, perturb_plant
from fjedr.presets import make_controller
from fjedr.sim import simulate

TUNED = sorted(p.name.removesuffix(".fat.toml") for p in MODELS_DIR.glob("*.fat.toml"))
RMS, MAX, SAT = 0.02, 0.05, 0.05
WEIGHT_BOUND = 1e3   # "bounded": no weight norm anywhere near divergence


def preset(model):
    return str(MODELS_DIR / f"{model}.fat.toml")


def run(plant, spec):
    """20 s at Ts = 10 ms from rest at theta = 0; ``spec`` as for make_controller (a path for perturbed plants)."""
    ctrl, _, _ = make_controller(spec, plant, 0.01)
    return simulate(plant, ctrl, stop_time=20.0, ts=0.01)


def check(res, plant, relax=1.0):
    s = res.summary
    assert s["finite"]
    u_max = np.asarray(plant.joint.u_max)
    assert np.all(np.abs(res.joint("u_applied", plant.n)) <= u_max + 1e-12)
    assert max(s["rms_error"]) <= RMS * relax, s["rms_error"]
    assert max(s["max_abs_error"]) <= MAX * relax, s["max_abs_error"]
    assert max(s["saturation_fraction_after_2s"]) <= SAT * relax, s["saturation_fraction_after_2s"]
    assert max(s["max_weight_norm"].values()) < WEIGHT_BOUND


def test_every_tracking_model_has_a_tuned_preset():
    assert {"single_link_rig", "quanser_rotflex", "two_link_planar"} <= set(TUNED)


@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_meets_the_tracking_bounds(model):
    plant = load_plant(model)
    check(run(plant, "fat"), plant)


def _robust_cases(model, count):
    plant = load_plant(model)
    cases = [perturb_plant(plant, 0.2, seed) for seed in range(1, count + 1)]
    u_max = np.asarray(plant.joint.u_max)
    cases.append(dataclasses.replace(plant, disturbance=DisturbanceParams(kind="constant",
                                                                          amplitude=float(0.1 * u_max.min()))))
    return cases


@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_is_robust_bounded_sample(model):
    """CI-sized sample: 4 perturbed plants and the disturbed nominal plant."""
    for plant in _robust_cases(model, 4):
        check(run(plant, preset(model)), plant, relax=2.0)


@pytest.mark.slow
@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_is_robust_full_sample(model):
    """The acceptance sample: 20 seeded perturbed plants and the disturbed nominal plant."""
    for plant in _robust_cases(model, 20):
        check(run(plant, preset(model)), plant, relax=2.0)


def test_paper_preset_on_the_rig_is_reported_as_it_is():
    """The paper's gains (39)-(40) on plausible rig values: we record, not flatter.

    The run is expected to sit at the voltage limit (the S loop pole K_D/D_i is far
    beyond what 10 ms sampling supports); the test pins that the summary says so.
    """
    plant = load_plant("single_link_rig")
    res = run(plant, "paper")
    s = res.summary
    assert np.all(np.abs(res.joint("u_applied", 1)) <= 12.0 + 1e-12)
    assert s["saturation_fraction_after_2s"][0] > 0.5
    assert s["rms_error"][0] > RMS
