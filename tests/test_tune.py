"""The gain assistant ``fjedr tune``: pure pieces, and a real bounded run on the rig."""
import argparse
import math
import tomllib

import numpy as np
import pytest

from fjedr import tuning as T
from fjedr.cli import tune as tune_cli
from fjedr.core.params import ParamError, load_plant, load_toml
from fjedr.core.presets import make_controller


def _summary(rms=0.01, mx=0.02, sat=0.0, finite=True, w=1.0):
    return {"finite": finite, "rms_error": [rms], "max_abs_error": [mx], "saturation_fraction_after_2s": [sat],
            "max_weight_norm": {"norm_W_g": w}}


def test_case_cost_is_normalised_by_the_bounds():
    assert T.case_cost(_summary(0.02, 0.05, 0.05)) == pytest.approx(2.0)
    assert T.case_cost(_summary(0.04, 0.10, 0.10), relax=2.0) == pytest.approx(2.0)
    # saturation beyond the bound is penalised ten times its excess
    assert T.case_cost(_summary(0.0, 0.0, 0.10)) == pytest.approx(10.0)
    assert T.case_cost(_summary(finite=False)) == T.FAIL_COST
    assert T.case_cost(None) == T.FAIL_COST
    assert T.case_cost(_summary(w=2e3)) >= 100.0


def test_meets_bounds():
    assert T.meets_bounds(_summary(0.019, 0.049, 0.04))
    assert not T.meets_bounds(_summary(0.021))
    assert T.meets_bounds(_summary(0.03, 0.09, 0.09), relax=2.0)
    assert not T.meets_bounds(_summary(w=1e3))


def test_make_cases_seeds_and_disturbance():
    p = load_plant("single_link_rig")
    cases = T.make_cases(p, robust=2, seed=1000)
    assert [c.relax for c in cases] == [1.0, 2.0, 2.0, 2.0]
    assert cases[1].plant.name.endswith("_1001") and cases[2].plant.name.endswith("_1002")
    assert cases[-1].plant.disturbance.kind == "constant"
    assert cases[-1].plant.disturbance.amplitude == pytest.approx(1.2)
    assert len(T.make_cases(p, robust=0, disturbance=0.0)) == 1
    with pytest.raises(ParamError, match=r"^make_cases\(\): robust = -1: "):
        T.make_cases(p, robust=-1)
    with pytest.raises(ParamError, match=r"^make_cases\(\): rel = 1.5: "):
        T.make_cases(p, rel=1.5)


def test_round_sig_and_table():
    assert T.round_sig(0.123456) == 0.123
    assert T.round_sig(98765.0, 2) == 99000.0
    assert T.round_sig(0.0) == 0.0
    t = T.round_table({"K_D": [0.12345, 6.789], "alpha": 3.14159, "name": "x"}, ["K_D", "alpha"])
    assert t == {"K_D": [0.123, 6.79], "alpha": 3.14, "name": "x"}


def test_prior_weights_rig_and_no_gravity():
    p = load_plant("single_link_rig")
    w = T.prior_weights(p, {})
    # m g lc sin(theta_d) averaged over the paper reference, over r K; and Ra r g / Km
    g_mean = 0.353 * 9.81 * 0.15 * np.mean([math.sin(1 - 0.5 * math.sin(0.4 * math.pi * t))
                                             for t in np.arange(0, 20.001, 0.01)])
    assert w["g_hat0"] == pytest.approx(g_mean / 2.0, rel=2e-3)
    assert w["eta_hat0"] == pytest.approx(2.5 * g_mean / 0.234, rel=2e-3)
    q = T.prior_weights(load_plant("quanser_rotflex"), {})
    assert q == {"g_hat0": 0.0, "eta_hat0": 0.0}


def test_format_preset_round_trips_through_toml():
    table = {"name": "x", "K_D": [0.1, 0.2], "alpha": 3.0, "velocity": "estimated", "beta": 5,
             "reference": {"kind": "sinusoid", "offset": [1.0, 0.5]}}
    text = T.format_preset(table, ["a header", "", "second line"])
    assert text.startswith("# a header\n#\n# second line\n")
    assert tomllib.loads(text) == table


def run_tune(*argv) -> int:
    """``fjedr tune`` with these options, in this process."""
    ap = argparse.ArgumentParser()
    tune_cli.add_tune_arguments(ap)
    return tune_cli.cmd_tune(ap.parse_args(list(argv)))


def test_bad_inputs_raise_param_error(tmp_path):
    with pytest.raises(ParamError):
        run_tune("--plant", "no_such_plant")
    with pytest.raises(ParamError, match="--max-evals"):
        run_tune("--max-evals", "0", "--analyze-points", "0", "--out", str(tmp_path / "a.toml"))
    with pytest.raises(ParamError, match="--robust"):
        run_tune("--robust", "-2", "--out", str(tmp_path / "a.toml"))
    with pytest.raises(ParamError, match="--keys"):
        run_tune("--keys", "bogus", "--out", str(tmp_path / "a.toml"))
    with pytest.raises(ParamError, match="existing TOML file"):
        run_tune("--start", str(tmp_path / "missing.toml"))


def test_search_keeps_the_start_when_nothing_is_better():
    """With one evaluation the search can only return its start."""
    p = load_plant("single_link_rig")
    start = load_toml(T.__file__.replace("fjedr/tuning.py", "models/single_link_rig.fat.toml"))
    cases = T.make_cases(p, robust=0, disturbance=0.0)
    s = T.search(start, cases, max_evals=1, stop_time=4.0, log=lambda m: None)
    assert s["evaluations"] == 1
    assert s["table"] == start
    assert s["result"]["total"] == s["start_result"]["total"]


def test_tune_run_writes_a_loadable_preset_no_worse_than_its_start(tmp_path, capsys):
    """A real bounded run (nominal + 1 perturbed + disturbed plant, 6 evaluations, 5-point linear check)."""
    out = tmp_path / "rig.fat.toml"
    assert run_tune("--plant", "single_link_rig", "--start", "paper", "--robust", "1", "--max-evals", "6",
                    "--analyze-points", "3", "--out", str(out)) == 0
    text = out.read_text()
    printed = capsys.readouterr().out
    # the terminal shows the start and the written preset side by side, margins included
    table = printed.splitlines()[1:]
    assert table[0].split() == ["start", "written"]
    assert any(ln.startswith("verdict ") for ln in table) and any("gain margin (dB)" in ln for ln in table)
    assert "# Start vs written (also printed by fjedr tune):" in text
    plant = load_plant("single_link_rig")
    ctrl, _, kind = make_controller(str(out), plant, 0.01)
    assert kind == "fat"
    # the header carries the measured numbers and the command that reproduces the file
    assert "Reproduce: fjedr tune --plant single_link_rig --start paper --robust 1 --max-evals 6" in text
    assert "# Nominal: rms " in text and "worst spectral radius" in text
    assert "perturbed seed 1001: rms" in text and "disturbance 1.2 V: rms" in text
    # the written preset costs no more than the start, measured again here on the same cases
    cases = T.make_cases(plant, robust=1, seed=1000)
    written = T.evaluate({k: v for k, v in load_toml(out).items()}, cases)
    start = T.evaluate(load_toml(T.__file__.replace("fjedr/tuning.py", "models/fat_paper.toml")), cases)
    assert written["total"] <= start["total"] + 1e-12
    header_nominal = [ln for ln in text.splitlines() if ln.startswith("# Nominal:")][0]
    assert f"rms {written['summaries'][0]['rms_error'][0]:.4f} rad" in header_nominal


@pytest.mark.slow
def test_tuned_output_meets_the_acceptance_bounds_on_its_model(tmp_path):
    """`fjedr tune` from the shipped rig preset: the preset it writes meets the controller issue's bounds
    nominally and, relaxed 2x, on acceptance plants the search never saw (seeds 1-4) and the disturbance."""
    from fjedr.campaign import run_local
    from fjedr.core.acceptance import violations
    from fjedr.campaign.study_file import robustness_study

    out = tmp_path / "rig.fat.toml"
    assert run_tune("--plant", "single_link_rig", "--start", "fat", "--robust", "2", "--max-evals", "12",
                    "--analyze-points", "0", "--out", str(out)) == 0
    records = run_local(robustness_study("single_link_rig", str(out), samples=4, relax=2.0))
    assert all(r["status"] == "ok" for r in records), [r["reason"] for r in records]
    assert records[0]["sample_name"] == "nominal" and violations(records[0]["summary"]) == []
    assert {r["sample_name"]: violations(r["summary"], 2.0) for r in records[1:]} == \
        {r["sample_name"]: [] for r in records[1:]}

def test_parse_delays_and_delayed_cases():
    assert T.parse_delays("0,1") == (0, 1) and T.parse_delays("1") == (1,)
    for bad in ("2", "0,0", "", "x"):
        with pytest.raises(ParamError, match=r"^parse_delays\(\): delays = ") as info:
            T.parse_delays(bad)
        assert "--" not in str(info.value)  # a library message names the parameter, not a CLI flag
    p = load_plant("single_link_rig")
    cases = T.make_cases(p, robust=1, delays=(0, 1))
    assert [c.delay for c in cases] == [0, 0, 0, 1, 1, 1]
    assert cases[3].label == "nominal, delay 1" and cases[3].plant is cases[0].plant


def _fake_out(gm_start, gm_written, decay_start=2.0, decay_written=2.0):
    p = load_plant("single_link_rig")
    cases = T.make_cases(p, robust=0, disturbance=0.0)
    lin = lambda gm: {"frozen": {"spectral_radius": 0.98, "gm_db_sampled": gm, "pm_sampled": 40.0,  # noqa: E731
                                 "dm_sampled": 0.05}}
    res = lambda total, decay: {"total": total, "summaries": [_summary()], "complete": True, "decay": decay,  # noqa: E731
                                "costs": [total]}
    return {"cases": cases, "start_result": res(1.0, decay_start), "result": res(0.8, decay_written),
            "start_linear": lin(gm_start), "linear": lin(gm_written)}


def test_compare_lines_shows_start_and_written_and_warns_on_a_worse_margin():
    lines = T.compare_lines(_fake_out(6.07, 3.08))
    text = "\n".join(lines)
    assert lines[0].split() == ["start", "written"]
    assert "worst sampled gain margin (dB)" in text and "6.07" in text and "3.08" in text
    assert "WARNING: the written preset's worst sampled gain margin is worse than the start's: 6.07 -> 3.08 dB" in text
    assert "WARNING" not in "\n".join(T.compare_lines(_fake_out(3.0, 6.0)))
    assert "worst linear decay rate is worse" in "\n".join(T.compare_lines(_fake_out(6.0, 6.0, 2.0, 1.0)))


def test_disturbance_gain_is_the_sampled_loops_response_and_predicts_a_run():
    """|theta/phi| of the loop at rest against a simulated sinusoidal phi on the nominal rig (the linear regime)."""
    import dataclasses

    import numpy as np

    from fjedr.core.controller import FatController
    from fjedr.core.fat_params import load_controller
    from fjedr.core.params import MODELS_DIR
    from fjedr.sim.loop import simulate
    from fjedr.analysis.rest import disturbance_gain

    plant = load_plant("single_link_rig")
    table = dict(load_toml(MODELS_DIR / "single_link_rig.fat.toml"))
    g = disturbance_gain(plant, table, [1.0], thetas=[np.array([1.0])])
    assert g.shape == (1, 1) and 0 < g[0, 0] < 0.05
    d = dataclasses.replace(plant.disturbance, kind="sinusoid", frequency=1.0, amplitude=1.0)
    phi = dataclasses.replace(plant, disturbance=d)
    table["reference"] = {"kind": "sinusoid", "offset": 1.0, "amplitude": 0.0}
    runs = [simulate(p, FatController(load_controller(table, 1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01),
                     stop_time=20.0, ts=0.01) for p in (plant, phi)]
    t = runs[0].time
    diff = (runs[1].columns["theta[1]"] - runs[0].columns["theta[1]"])[t >= 10.0]
    assert np.max(np.abs(diff)) == pytest.approx(g[0, 0], rel=0.15)
