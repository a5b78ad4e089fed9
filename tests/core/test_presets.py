"""Acceptance of the tuned model-free FAT presets, and the paper preset reported as it is.

Bounds, at Ts = 10 ms from theta(0) = 0 on the paper's reference (or the preset's own):
RMS(e) over 10-20 s <= 0.02 rad, max|e| over 10-20 s <= 0.05 rad, applied voltage
within +-u_max, command saturated in <= 5 % of the samples after 2 s, weights bounded.
Robustness: the same bounds relaxed 2x with every uncertain plant parameter off by up
to +-20 % (seeded sample) and with a constant disturbance of 10 % of u_max.
Every check runs with delay 0 and with one sample of loop delay (``simulate(delay=1)``).
The ``fat`` presets are model-free: every initial weight is zero.
"""
import numpy as np
import pytest

from fjedr.campaign import run_campaign, run_local
from fjedr.core.acceptance import BOUNDS, violations
from fjedr.core.controller import FatController
from fjedr.core.params import MODELS_DIR, load_plant
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate
from fjedr.campaign.study_file import robustness_study

TUNED = sorted(p.name.removesuffix(".fat.toml") for p in MODELS_DIR.glob("*.fat.toml"))


DELAYS = (0, 1)
CI_SAMPLE = {"arm3": 2}
"""Perturbed plants of the CI-sized robustness check (4 unless listed: a 20 s arm3 run costs ~5 s)."""


def run(plant, spec, delay=0):
    """20 s at Ts = 10 ms from rest at theta = 0; ``spec`` as for make_controller."""
    ctrl, _, _ = make_controller(spec, plant, 0.01)
    return simulate(plant, ctrl, stop_time=20.0, ts=0.01, delay=delay)


def assert_meets(records, relax):
    """Every run completed, and met the bounds of fjedr.core.acceptance.BOUNDS times ``relax``."""
    failed = {r["sample_name"]: r["reason"] for r in records if r["summary"] is None}
    assert not failed, failed
    bad = {r["sample_name"]: violations(r["summary"], relax) for r in records}
    assert not any(bad.values()), {k: v for k, v in bad.items() if v}


def test_every_tracking_model_has_a_tuned_preset():
    assert {"single_link_rig", "quanser_rotflex", "two_link_planar"} <= set(TUNED)


def test_the_four_shipped_plants_have_model_free_presets():
    assert {"single_link_rig", "quanser_rotflex", "two_link_planar", "arm3"} <= set(TUNED)


@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_is_model_free(model):
    """Zero initial weights: the controller starts from W = 0, as in the paper's section 5."""
    plant = load_plant(model)
    ctrl, _, kind = make_controller("fat", plant, 0.01)
    assert kind == "fat" and isinstance(ctrl, FatController)
    np.testing.assert_array_equal(ctrl.W, np.zeros_like(ctrl.W))
    p = ctrl.params
    assert all(np.all(np.asarray(getattr(p, k)) == 0.0) for k in ("D_hat0", "C_hat0", "g_hat0", "eta_hat0"))


LONG = {"arm3"}
"""Models whose 20 s loop is long (~5-10 s each here): in the fast suite only the nominal run at delay 0."""


def fast_or_slow(models, delays, fast_delays=(0,)):
    """(model, delay) pairs; the long models' pairs beyond ``fast_delays`` are marked slow (run with -m slow)."""
    return [pytest.param(m, d, marks=pytest.mark.slow) if m in LONG and d not in fast_delays else (m, d)
            for m in models for d in delays]


@pytest.mark.parametrize("model, delay", fast_or_slow(TUNED, DELAYS))
def test_tuned_preset_meets_the_tracking_bounds(model, delay):
    plant = load_plant(model)
    res = run(plant, "fat", delay)
    assert np.all(np.abs(res.joint("u_applied", plant.n)) <= np.asarray(plant.joint.u_max) + 1e-12)
    assert violations(res.summary) == []


@pytest.mark.parametrize("model, delay", fast_or_slow(TUNED, DELAYS, fast_delays=()))
def test_tuned_preset_is_robust_bounded_sample(model, delay):
    """CI-sized sample, in this process: 4 (arm3: 2) perturbed plants and the disturbed nominal plant (the native
    engine, which tests/build/test_native_engine.py holds equal to the in-process loop)."""
    records = run_local(robustness_study(model, "fat", samples=CI_SAMPLE.get(model, 4), delay=delay), engine="native")
    assert_meets(records[1:], relax=2.0)


@pytest.mark.slow
@pytest.mark.parametrize("delay", DELAYS)
@pytest.mark.parametrize("model", TUNED)
def test_tuned_preset_is_robust_full_sample(model, delay, tmp_path):
    """The acceptance sample, as a dask campaign: 20 seeded perturbed plants and the disturbed nominal plant."""
    outcome = run_campaign(robustness_study(model, "fat", samples=20, delay=delay), tmp_path, progress=False)
    assert outcome.computed == 22
    assert_meets([r for r in outcome.rows if r["sample_name"] != "nominal"], relax=2.0)


def test_priors_presets_are_named_as_such():
    """The comparison presets with model priors are not the default and say so."""
    from fjedr.core.params import load_toml

    priors = sorted(MODELS_DIR.glob("*.fat_priors.toml"))
    assert priors
    for path in priors:
        t = load_toml(path)
        assert t["name"].endswith("_fat_priors") and "PRIORS" in t["description"]
        assert any(np.any(np.asarray(t.get(k, 0.0)) != 0) for k in ("g_hat0", "eta_hat0"))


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


# --------------------------------------------------------------------------- time-varying disturbances
OBSERVER_PRESETS = ("single_link_rig", "quanser_rotflex")
"""Shipped presets with the eta observer (docs/derivation.md section 9): the ones the compare-study claims are made for."""
OBSERVER_BELOW_TARGET = ("arm3",)
"""Shipped presets with the eta observer that miss the compare target (docs/robustness.md): no claim, their shares
are recorded in :data:`COMPARE_MEASURED`."""
COMPARE_MEASURED = {
    "two_link_planar": {(0, 1): 0.603, (1, 1): 0.587, (0, 2): 0.603, (1, 2): 0.595},
    "tuning/two_link_planar.observer": {(0, 1): 0.785, (1, 1): 0.760, (0, 2): 0.744, (1, 2): 0.719},
    "tuning/two_link_planar.observer_joint": {(0, 1): 0.843, (1, 1): 0.835, (0, 2): 0.769, (1, 2): 0.769},
    "arm3": {(0, 1): 54 / 61, (1, 1): 53 / 61, (0, 2): 54 / 61, (1, 2): 53 / 61},
}
"""(delay, seed) -> share within the bounds of presets below :data:`COMPARE_PASS` (docs/robustness.md): the shipped
two_link_planar preset, the observer variants that are not shipped (models/tuning/two_link_planar.observer.fat.toml,
models/tuning/two_link_planar.observer_joint.fat.toml) and the shipped arm3 preset (eta observer, 61 rigs)."""
COMPARE_PASS = 0.95
"""Share of a compare study's samples the model-free preset must keep within the bounds, at delay 0 and 1."""


def test_observer_presets_are_the_ones_with_tau_eta():
    from fjedr.core.params import load_toml

    have = {m for m in TUNED if float(load_toml(MODELS_DIR / f"{m}.fat.toml").get("tau_eta", 0.0)) > 0}
    assert have == set(OBSERVER_PRESETS) | set(OBSERVER_BELOW_TARGET)
    assert set(OBSERVER_BELOW_TARGET) <= set(COMPARE_MEASURED)


@pytest.mark.parametrize("delay", DELAYS)
@pytest.mark.parametrize("freq", [0.3, 1.0, 2.2, 3.0])
@pytest.mark.parametrize("model", OBSERVER_PRESETS)
def test_observer_preset_rejects_a_sinusoidal_disturbance(model, freq, delay):
    """phi(t) = 5 % of u_max at 0.3-3 Hz (the compare studies' band, the flexible mode near 2.2 Hz included),
    with the bounds as stated (not relaxed)."""
    import dataclasses

    plant = load_plant(model)
    d = dataclasses.replace(plant.disturbance, kind="sinusoid", frequency=freq,
                            amplitude=0.05 * float(min(plant.joint.u_max)))
    res = run(dataclasses.replace(plant, disturbance=d), "fat", delay)
    assert violations(res.summary) == []


def compare_share(preset, delay, seed) -> float:
    """Share of its plant's compare study (samples drawn with ``seed``) within the bounds at ``delay``.

    ``preset``: a model name (its shipped ``fat`` preset) or ``tuning/<model>.<variant>`` (a file in models/tuning).
    """
    import dataclasses

    from fjedr.campaign.study_file import load_study
    from fjedr.campaign.tuning import run_ratios, training_set

    model = preset.split("/")[-1].split(".")[0]
    study = load_study(f"{model}_compare")
    ts = training_set(dataclasses.replace(study, controllers=(("fat", "fat"),)), seed, study.samples_count)
    ratios, _ = run_ratios(load_toml_preset(preset), ts, delay, "native")
    return float(np.mean(ratios <= 1.0))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("delay", DELAYS)
@pytest.mark.parametrize("model", OBSERVER_PRESETS)
def test_observer_preset_passes_the_compare_study(model, delay, seed):
    """>= 95 % of the compare study within the bounds (seed 1: the study as shipped; seed 2: a second sample)."""
    share = compare_share(model, delay, seed)
    assert share >= COMPARE_PASS, f"{share:.1%}"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("delay", DELAYS)
@pytest.mark.parametrize("preset", sorted(COMPARE_MEASURED))
def test_compare_study_share_below_the_target_is_as_documented(preset, delay, seed):
    """The presets that miss the target: the share the docs state, to the sample (not a pass)."""
    share = compare_share(preset, delay, seed)
    assert share == pytest.approx(COMPARE_MEASURED[preset][(delay, seed)], abs=0.5 / 121)
    assert share < COMPARE_PASS


def load_toml_preset(model):
    from fjedr.core.params import load_toml

    return load_toml(MODELS_DIR / f"{model}.fat.toml")


def test_the_two_link_observer_variant_loses_the_acceptance_sample_where_its_sampled_loop_is_unstable():
    """docs/robustness.md: at delay 1 the observer variant fails perturbed seeds 6 and 9 of the acceptance sample;
    its loop linearised at rest is clearly unstable there (decay < -1.5 1/s; at delay 0, where those runs pass, it
    is -0.4 to -0.8 1/s), the shipped preset's is stable."""
    from fjedr.core.params import perturb_plant
    from fjedr.analysis.rest import loop_decay

    nominal = load_plant("two_link_planar")
    variant, shipped = (load_toml_preset(m) for m in ("tuning/two_link_planar.observer", "two_link_planar"))
    for seed in (6, 9):
        plant = perturb_plant(nominal, 0.2, seed)
        assert loop_decay(plant, variant, delay=1) < -1.5 < loop_decay(plant, variant, delay=0) < 0.0
        assert loop_decay(plant, shipped, delay=1) > 0.0


@pytest.mark.slow
@pytest.mark.parametrize("delay", DELAYS)
def test_the_two_link_per_joint_observer_variant_passes_the_acceptance_sample(delay):
    """models/tuning/two_link_planar.observer_joint.fat.toml: every run of the acceptance sample (perturb_plant seeds
    1-20, the constant 10 % u_max disturbance; bounds x2) within, where the first observer variant loses seeds 6, 9."""
    from fjedr.campaign.study import load_study
    from fjedr.campaign.tuning import acceptance_set, run_ratios

    sample = acceptance_set(load_study("two_link_planar_compare"), 20, seed=1)
    ratios, _ = run_ratios(load_toml_preset("tuning/two_link_planar.observer_joint"), sample, delay, "native")
    assert len(ratios) == 22 and np.all(ratios <= 1.0), dict(zip(sample.names, ratios.round(2)))
