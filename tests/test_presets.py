"""Acceptance of the tuned FAT presets (issue: FAT controller), and the paper preset reported as it is.

Bounds, at Ts = 10 ms from theta(0) = 0 on the paper's reference (or the preset's own):
RMS(e) over 10-20 s <= 0.02 rad, max|e| over 10-20 s <= 0.05 rad, applied voltage
within +-u_max, command saturated in <= 5 % of the samples after 2 s, weights bounded.
Robustness: the same bounds relaxed 2x with every uncertain plant parameter off by up
to +-20 % (seeded sample) and with a constant disturbance of 10 % of u_max.
"""
import numpy as np
import pytest

from fjedr.campaign import BOUNDS, run_campaign, run_local, violations
from fjedr.params import MODELS_DIR, load_plant
from fjedr.presets import make_controller
from fjedr.sim import simulate
from fjedr.study import robustness_study

TUNED = sorted(p.name.removesuffix(".fat.toml") for p in MODELS_DIR.glob("*.fat.toml"))


def run(plant, spec):
    """20 s at Ts = 10 ms from rest at theta = 0; ``spec`` as for make_controller."""
    ctrl, _, _ = make_controller(spec, plant, 0.01)
    return simulate(plant, ctrl, stop_time=20.0, ts=0.01)


def assert_meets(records, relax):
    """Every run completed, and met the bounds of fjedr.campaign.BOUNDS times ``relax``."""
    failed = {r["sample_name"]: r["reason"] for r in records if r["summary"] is None}
    assert not failed, failed
    bad = {r["sample_name"]: violations(r["summary"], relax) for r in records}
    assert not any(bad.values()), {k: v for k, v in bad.items() if v}


def test_every_tracking_model_has_a_tuned_preset():
    assert {"single_link_rig", "quanser_rotflex", "two_link_planar"} <= set(TUNED)


@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_meets_the_tracking_bounds(model):
    plant = load_plant(model)
    res = run(plant, "fat")
    assert np.all(np.abs(res.joint("u_applied", plant.n)) <= np.asarray(plant.joint.u_max) + 1e-12)
    assert violations(res.summary) == []


@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_is_robust_bounded_sample(model):
    """CI-sized sample, in this process: 4 perturbed plants and the disturbed nominal plant."""
    records = run_local(robustness_study(model, "fat", samples=4))
    assert [r["sample_name"] for r in records][2:] == ["mc_1", "mc_2", "mc_3", "mc_4"]
    assert_meets(records[1:], relax=2.0)


@pytest.mark.slow
@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_is_robust_full_sample(model, tmp_path):
    """The acceptance sample, as a dask campaign: 20 seeded perturbed plants and the disturbed nominal plant."""
    outcome = run_campaign(robustness_study(model, "fat", samples=20), tmp_path, progress=False)
    assert outcome.computed == 22
    assert_meets([r for r in outcome.rows if r["sample_name"] != "nominal"], relax=2.0)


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
    assert s["rms_error"][0] > BOUNDS["rms_error"]
