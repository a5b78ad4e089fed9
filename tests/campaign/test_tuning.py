"""Robust tuning against a study (fjedr.campaign.tuning): training sets, the cost, the engines, the search."""
import dataclasses
import math

import numpy as np
import pytest

from fjedr.campaign.study_file import load_study
from fjedr.campaign.tuning import (ENGINES, run_ratios, study_cost, training_set, transient_times,
                                   tune_study)
from fjedr.core.params import MODELS_DIR, ParamError, load_toml


def short(name: str, stop_time: float = 3.0):
    """The shipped compare study of ``name`` with short runs (the sampled distribution unchanged)."""
    return dataclasses.replace(load_study(f"{name}_compare"), stop_time=stop_time)


def preset(name: str) -> dict:
    return dict(load_toml(MODELS_DIR / f"{name}.fat.toml"))


def test_the_training_set_is_the_nominal_plant_and_the_drawn_samples_of_another_seed():
    study = short("single_link_rig")
    a, b = training_set(study, 1001, 4), training_set(study, 1001, 4)
    assert a.names[0] == "nominal" and len(a.plants) == len(a.x0s) == 5
    assert a.plants == b.plants                                   # common random numbers
    assert training_set(study, 1002, 4).plants[1:] != a.plants[1:]
    with pytest.raises(ParamError, match="train samples"):
        training_set(study, 1001, 0)


@pytest.mark.parametrize("name", ["single_link_rig", "two_link_planar"])
@pytest.mark.parametrize("delay", [0, 1])
def test_the_native_engine_gives_the_ratios_of_the_numpy_loops(name, delay):
    """single_link_rig: batched numpy vs C; two_link_planar: the per-run numpy loop vs C."""
    ts = training_set(short(name), 1001, 3)
    m_np, r_np = run_ratios(preset(name), ts, delay, "batch")
    m_c, r_c = run_ratios(preset(name), ts, delay, "native")
    assert m_c == pytest.approx(m_np, rel=1e-9, abs=1e-12)
    for a, b in zip(r_np, r_c):
        assert np.max(np.abs(a.columns["theta[1]"] - b.columns["theta[1]"])) <= 1e-9


def test_an_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine = 'gpu'"):
        run_ratios(preset("single_link_rig"), training_set(short("single_link_rig"), 1001, 1), 0, "gpu")
    assert ENGINES == ("batch", "native")


def test_the_cost_counts_runs_within_the_bounds_and_refused_gains_cost_1e3():
    ts = training_set(short("single_link_rig", 12.0), 1001, 3)
    good = study_cost(preset("single_link_rig"), ts, (0,))
    paper = study_cost(dict(load_toml(MODELS_DIR / "fat_paper.toml")), ts, (0,))
    assert good["ratios"].shape == (1, 4) and 0.0 <= good["pass_rate"] <= 1.0
    assert good["pass_rate"] == float(np.mean(good["ratios"] <= 1.0))
    assert paper["pass_rate"] == 0.0 and paper["total"] > good["total"]     # the paper's gains saturate
    refused = study_cost(dict(preset("single_link_rig"), K_D=-1.0), ts, (0,))
    assert refused["total"] == 1e3 and refused["ratios"] is None


def test_transient_times_are_the_last_times_above_the_thresholds():
    ts = training_set(short("single_link_rig", 12.0), 1001, 1)
    _, res = run_ratios(preset("single_link_rig"), ts, 0)
    t05, t02 = transient_times(res[0])
    c, t = res[0].columns, res[0].time
    e = np.abs(c["theta[1]"] - c["theta_d[1]"])
    assert 0.0 < t05 <= t02 <= 12.0
    assert np.all(e[t > t05] <= 0.05) and e[t == t05][0] > 0.05
    assert np.all(e[t > t02] <= 0.02) and e[t == t02][0] > 0.02


def test_tuning_on_the_studys_own_seed_is_refused():
    study = short("single_link_rig")
    with pytest.raises(ParamError, match="must differ from the study's own seed"):
        tune_study(study, preset("single_link_rig"), keys=["K_D"], max_evals=2, train_seed=study.seed)


def test_a_bounded_search_with_the_native_engine_writes_gains_no_worse_than_its_start():
    study = dataclasses.replace(short("single_link_rig", 4.0), samples_count=3)
    start = dict(preset("single_link_rig"), K_D=0.3)
    out = tune_study(study, start, keys=["K_D", "alpha"], max_evals=6, train_samples=3, delays=(0,),
                     log=lambda msg: None, engine="native")
    assert out["result"]["total"] <= out["start_result"]["total"]
    assert out["train_seed"] == study.seed + 1000 and out["validation_samples"] == 4
    assert set(out["validation"]) == {"start", "written"} and all(
        0.0 <= r <= 1.0 and math.isfinite(r) for v in out["validation"].values() for r in v.values())
    assert out["table"]["K_D"] != start["K_D"] or out["table"]["alpha"] != start["alpha"]


def test_the_acceptance_set_is_the_acceptance_samples_distribution_with_another_seed():
    """Plants of robustness_study (rigid body perturbed too, the disturbed nominal plant), bounds x2, not seeds 1-20."""
    from fjedr.campaign.tuning import acceptance_set
    from fjedr.core.params import perturb_plant

    study = short("two_link_planar")
    acc = acceptance_set(study, 3, seed=1001)
    assert acc.study.relax == 2.0 and acc.study.stop_time == study.stop_time
    assert acc.names == ("nominal", "disturbance_2.4V", "mc_1001", "mc_1002", "mc_1003")
    assert [p.disturbance.kind for p in acc.plants] == ["none", "constant", "none", "none", "none"]
    nominal = acc.plants[0]
    assert acc.plants[2].rigid == perturb_plant(nominal, 0.2, 1001).rigid != nominal.rigid


def test_the_acceptance_term_adds_its_cost_without_a_second_transient():
    from fjedr.campaign.tuning import acceptance_set

    study = short("single_link_rig", 4.0)
    ts, acc = training_set(study, 1001, 2), acceptance_set(study, 2)
    t = preset("single_link_rig")
    a, b, both = study_cost(t, ts, (0,)), study_cost(t, acc, (0,)), study_cost(t, ts, (0,), extra=acc)
    assert both["total"] == pytest.approx(a["total"] + b["total"] - b["transient_cost"])
    assert both["extra_pass_rate"] == b["pass_rate"] and both["pass_rate"] == a["pass_rate"]
    with pytest.raises(ParamError, match="acceptance"):
        tune_study(study, t, keys=["K_D"], max_evals=1, acceptance=-1)


def test_a_per_joint_key_scales_one_entry():
    from fjedr.tuning import check_search, set_key_values, key_values, joint_key, round_table

    t = {"K_D": [2.0, 4.0]}
    assert joint_key("K_D[2]") == ("K_D", 1) and joint_key("K_D") == ("K_D", None)
    assert key_values(t, "K_D[2]").tolist() == [4.0]
    set_key_values(t, "K_D[2]", np.array([5.0]))
    assert t == {"K_D": [2.0, 5.0]}
    assert round_table({"K_D": [1.23456, 2.34567]}, ["K_D[2]"]) == {"K_D": [1.23456, 2.35]}
    with pytest.raises(ParamError, match="at least 2 entries"):
        key_values({"alpha": 3.0}, "alpha[2]")
    with pytest.raises(ParamError, match="K_D\\[2\\]"):
        check_search(3, ["nope[2]"])
