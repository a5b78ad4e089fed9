"""Studies: sampling, applying a sample to the plant, the controller and the initial state."""
import dataclasses

import numpy as np
import pytest

from fjedr.core.params import load_plant
from fjedr.campaign.study import Sample, sample_controller_overrides, sample_plant, sample_x0
from fjedr.campaign.study_file import study_from_table


def table(**extra):
    base = {"name": "t", "seed": 3, "samples": 8, "controllers": ["fat"], "plant": {"model": "single_link_rig"},
            "run": {"stop_time": 1.0}, "uncertain": [{"quantity": "joint.K", "rel": 0.2}]}
    base.update(extra)
    return base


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
