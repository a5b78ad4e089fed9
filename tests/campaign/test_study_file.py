"""The study file format: validation (one line: file, key, value, rule), the command-line study, shipped files."""
import pytest

from fjedr.core.params import ParamError, load_plant, perturb_plant
from fjedr.campaign.study import STUDIES_DIR, sample_plant
from fjedr.campaign.study_file import load_study, robustness_study, study_from_table
from test_study import table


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
