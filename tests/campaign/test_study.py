"""Study files: validation (one line: file, key, value, rule), sampling, applying a sample."""
import dataclasses

import numpy as np
import pytest

from fjedr.core.params import ParamError, load_plant, perturb_plant
from fjedr.campaign.study import (STUDIES_DIR, Sample, load_study, robustness_study, sample_controller_overrides,
                         sample_plant, sample_x0, study_from_table)


def table(**extra):
    base = {"name": "t", "seed": 3, "samples": 8, "controllers": ["fat"], "plant": {"model": "single_link_rig"},
            "run": {"stop_time": 1.0}, "uncertain": [{"quantity": "joint.K", "rel": 0.2}]}
    base.update(extra)
    return base


@pytest.mark.parametrize("name", sorted(p.stem for p in STUDIES_DIR.glob("*.toml")))
def test_shipped_studies_load_and_sample(name):
    study = load_study(name)
    samples = study.samples()
    assert len(samples) == len({s.id for s in samples}) >= 1
    for s in samples[:5]:
        sample_plant(study, s)   # every sample is a valid plant


def test_robustness_flags_equal_perturb_plant_and_the_shipped_file():
    study = robustness_study("single_link_rig", "fat", samples=3, rel=0.2, disturbance=0.1, seed=5, relax=2.0)
    samples = study.samples()
    assert [s.name for s in samples] == ["nominal", "disturbance_1.2V", "mc_5", "mc_6", "mc_7"]
    nominal = load_plant("single_link_rig")
    for s, seed in zip(samples[2:], (5, 6, 7)):
        want = perturb_plant(nominal, 0.2, seed)
        got = sample_plant(study, s)
        assert got.joint == want.joint and got.rigid == want.rigid
    assert sample_plant(study, samples[1]).disturbance.amplitude == pytest.approx(1.2)
    shipped = load_study("robustness")
    flags = robustness_study(samples=20, rel=0.2, disturbance=0.1, seed=1, relax=2.0)
    assert [s.values for s in shipped.samples()][2:] == [s.values for s in flags.samples()][2:]
    amps = [sample_plant(st, st.samples()[1]).disturbance.amplitude for st in (shipped, flags)]
    assert amps == pytest.approx([1.2, 1.2], rel=1e-15)


@pytest.mark.parametrize("flags, key, rule", [
    (dict(rel=2.0), "--rel", "must be < 1"),
    (dict(rel=-0.1), "--rel", "must be >= 0"),
    (dict(disturbance=float("nan")), "--disturbance", "finite"),
    (dict(disturbance=-0.5), "--disturbance", "must be >= 0"),
    (dict(seed=-1), "--seed", "integer >= 0"),
])
def test_robustness_flags_are_validated(flags, key, rule):
    with pytest.raises(ParamError) as err:
        robustness_study(**flags)
    assert err.value.key == key and rule in str(err.value)


@pytest.mark.parametrize("change, key, rule", [
    (dict(uncertain=[{"quantity": "joint.K", "rel": 2}]), "uncertain[0].rel", "must be < 1"),
    (dict(uncertain=[{"quantity": "joint.K", "dist": "uniform", "low": -1.0, "high": 1.0, "relative": True}]),
     "uncertain[0]", "must be > 0"),
    (dict(uncertain=[{"quantity": "joint.Ra", "dist": "normal", "mean": 2.5, "std": 0.2}]),
     "uncertain[0].dist", "finite bounds"),
    (dict(uncertain=[{"quantity": "joint.Q", "rel": 0.1}]), "uncertain[0].quantity", "unknown quantity"),
    (dict(uncertain=[{"quantity": "joint.K", "dist": "beta"}]), "uncertain[0].dist", "must be one of"),
    (dict(uncertain=[{"quantity": "joint.K", "dist": "uniform", "low": 1.0}]), "uncertain[0].high", "missing"),
    (dict(seed=-1), "seed", "integer >= 0"),
    (dict(sampling="sobol"), "sampling", "must be one of"),
    (dict(run={"stop_time": 1.005}), "run.stop_time", "whole number"),
    (dict(run={"engine": "gpu"}), "run.engine", "must be one of"),
    (dict(controllers={"x": "no_such.toml"}), "controllers.x", "existing TOML file"),
    (dict(sampling="grid"), "samples", "must not be set"),
    (dict(bogus=1), "bogus", "unknown key"),
    (dict(case=[{"name": "c", "set": {"joint.K": -1.0}}]), "case[0].set", "must be > 0"),
])
def test_bad_study_is_one_error_naming_key_and_rule(change, key, rule):
    with pytest.raises(ParamError) as err:
        study_from_table(table(**change), file="s.toml")
    assert err.value.key == key and rule in err.value.rule and str(err.value).startswith("s.toml: ")


def test_samplings_are_deterministic_and_cover_their_space():
    mc = study_from_table(table(), file="s.toml")
    assert [s.values for s in mc.samples()] == [s.values for s in study_from_table(table(), file="s.toml").samples()]
    more = study_from_table(table(samples=12), file="s.toml")   # extending a Monte-Carlo study keeps its samples
    assert [s.values for s in more.samples()][:9] == [s.values for s in mc.samples()]
    lhs = study_from_table(table(sampling="lhs", samples=10), file="s.toml")
    k = np.array([s.values["joint.K"] for s in lhs.samples()[1:]])
    assert sorted(np.floor((k - 0.8) / 0.4 * 10).astype(int)) == list(range(10))   # one point per stratum
    t = table(sampling="grid", uncertain=[
        {"quantity": "joint.K", "dist": "loguniform", "low": 0.5, "high": 2.0, "points": 3, "relative": True},
        {"quantity": "measurement.quantum", "dist": "choice", "values": [0.0, 1e-3]}])
    del t["samples"]
    grid = study_from_table(t, file="s.toml").samples()
    assert len(grid) == 1 + 6
    assert [s.values["joint.K"] for s in grid[1::2]] == pytest.approx([0.5, 1.0, 2.0])


def test_distributions_map_the_unit_interval():
    t = table(sampling="lhs", samples=400, uncertain=[
        {"quantity": "measurement.noise_std", "dist": "loguniform", "low": 1e-5, "high": 1e-3},
        {"quantity": "initial.theta", "dist": "normal", "mean": 0.1, "std": 0.05, "low": 0.0, "high": 0.2},
        {"quantity": "disturbance.kind", "dist": "choice", "values": ["none", "constant"]}])
    vals = [s.values for s in study_from_table(t, file="s.toml").samples()[1:]]
    noise = np.array([v["measurement.noise_std"] for v in vals])
    theta0 = np.array([v["initial.theta"] for v in vals])
    assert 1e-5 <= noise.min() and noise.max() <= 1e-3 and abs(np.median(np.log10(noise)) + 4) < 0.05
    assert 0.0 <= theta0.min() and theta0.max() <= 0.2 and abs(np.median(theta0) - 0.1) < 0.01
    assert {v["disturbance.kind"] for v in vals} == {"none", "constant"}


def test_a_sample_sets_plant_controller_and_initial_state():
    t = table(uncertain=[{"quantity": "payload", "dist": "uniform", "low": 0.1, "high": 0.2, "distance": 0.3},
                         {"quantity": "controller.K_D", "dist": "uniform", "low": 0.5, "high": 2.0, "relative": True},
                         {"quantity": "initial.theta", "dist": "uniform", "low": 0.1, "high": 0.2},
                         {"quantity": "disturbance.amplitude", "dist": "uniform", "low": 0.05, "high": 0.1,
                          "relative": True}])
    study = study_from_table(t, file="s.toml")
    s = study.samples()[1]
    plant, nominal = sample_plant(study, s), load_plant("single_link_rig")
    mp = s.values["payload"]
    assert plant.rigid.m == pytest.approx(nominal.rigid.m + mp)
    # the payload's moment of inertia about the joint is added: D = I + m lc^2 grows by mp d^2
    D = lambda r: r.I + r.m * r.lc ** 2  # noqa: E731
    assert D(plant.rigid) == pytest.approx(D(nominal.rigid) + mp * 0.3 ** 2)
    assert plant.disturbance.amplitude == pytest.approx(s.values["disturbance.amplitude"] * 12.0)
    over = sample_controller_overrides(study, s, {"K_D": 0.459})
    assert over == {"K_D": [pytest.approx(0.459 * s.values["controller.K_D"])]}
    x0 = sample_x0(study, s)
    assert x0[0] == s.values["initial.theta"] == x0[2] and not np.any(x0[[1, 3, 4]])
    assert sample_x0(study, Sample(0, "nominal", {})) is None


def test_fingerprint_follows_what_decides_the_rows():
    a = study_from_table(table(), file="s.toml")
    assert a.fingerprint() == study_from_table(table(run={"stop_time": 1.0, "engine": "perrun"}), file="x.toml").fingerprint()
    assert a.fingerprint() == study_from_table(table(samples=20), file="s.toml").fingerprint()   # Monte-Carlo: extendable
    assert a.fingerprint() != study_from_table(table(run={"stop_time": 1.0, "relax": 2.0}), file="s.toml").fingerprint()
    assert a.fingerprint() != study_from_table(table(seed=4), file="s.toml").fingerprint()
    assert a.fingerprint() != dataclasses.replace(a, stop_time=2.0).fingerprint()
