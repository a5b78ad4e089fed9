"""analyze (fjedr.analysis.run): the run, the points, the verdict and the paper's conditions."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import fjedr.analysis as an
from fjedr.core.params import load_plant


@pytest.fixture(scope="module")
def baseline_rig_analysis():
    return an.analyze("single_link_rig", "baseline", stop_time=20.0, ts=0.01, points=12, return_result=True)


def test_analyze_baseline_single_link_rig(baseline_rig_analysis):
    a, res = baseline_rig_analysis
    assert len(a["points"]) == 12
    for p in a["points"]:
        for key in ("gm", "pm", "dm", "Ms", "gm_sampled", "pm_sampled", "dm_sampled", "Ms_sampled",
                    "spectral_radius", "max_real_eig"):
            assert np.isfinite(p[key]), key
        assert p["gm"] > 1 and p["pm"] > 0 and p["dm"] > a["ts"] / 2 and p["Ms"] >= 1
        assert p["max_real_eig"] == pytest.approx(p["max_real_eig_interconnect"], abs=1e-6)
        assert p["loop_stable"] == (p["max_real_eig"] < 0)
        assert p["loop_stable_sampled"] == (p["spectral_radius"] < 1)
        assert not p["saturated"]
    # the run is stable, so must be the verdict
    assert a["run"]["stable"] and res.summary["finite"]
    assert a["verdict_class"] == "stable"
    assert a["verdict"].startswith("sampled loop at Ts = 10 ms stable along the trajectory")
    assert a["run"]["agrees_with_verdict"]
    assert a["saturation"]["fraction"] == 0.0 and a["paper_conditions"] is None
    json.dumps(an.to_jsonable(a), allow_nan=False)


def test_analyze_reports_saturation_and_paper_conditions():
    """FAT with the paper's gains (defaults of FatParams): paper block and saturation marking."""
    from fjedr.core.controller import FatController
    from fjedr.core.fat_params import load_controller

    p = load_plant("single_link_rig")
    ctrl = FatController(load_controller({}, 1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01)
    a = an.analyze(p, ctrl, stop_time=4.0, points=6)
    pc = a["paper_conditions"]
    P = np.array([[200.0, -0.5], [-0.5, 0.26 * 10.0]])
    np.testing.assert_allclose(pc["P_eigenvalues"], np.linalg.eigvalsh(P))
    assert pc["P_positive_definite"] and pc["condition_28"]["K_D*Kb_hat*alpha"] == pytest.approx([520.0])
    assert pc["delta"] == 0.0 and math.isinf(pc["bound_38"])        # sigma = 0 in the paper
    whats = [v["what"] for v in pc["violations"]]
    assert "Assumption 2 (bounded dI_a)" in whats and "eta of (16) is not a function of time alone" in whats
    D_i = (p.rigid.I + p.rigid.m * p.rigid.lc ** 2) / p.joint.K[0]
    assert pc["lambda_min_A"] == pytest.approx(min(D_i, 0.26))
    sat_flags = [q["saturated"] for q in a["points"]]
    assert a["saturation"]["points_saturated"] == sum(sat_flags)
    if any(sat_flags):
        assert a["saturation"]["segments"]
    assert a["run"]["agrees_with_verdict"] == (a["run"]["stable"] == (a["verdict_class"] != "unstable"))


# --------------------------------------------------------------------------- verdicts on the presets
def test_verdict_on_the_tuned_single_link_preset():
    """The tuned preset (whatever models/single_link_rig.fat.toml holds now): the sampled loop is stable
    along the trajectory AND the run meets the tracking bounds over 10-20 s."""
    a, res = an.analyze("single_link_rig", "fat", stop_time=20.0, ts=0.01, points=50, return_result=True)
    s = res.summary
    assert s["finite"]
    assert max(s["rms_error"]) <= 0.02, s["rms_error"]
    assert max(s["max_abs_error"]) <= 0.05, s["max_abs_error"]
    assert a["run"]["tracks"] and a["run"]["stable"]
    assert a["verdict"].startswith("sampled loop at Ts = 10 ms stable along the trajectory"), a["verdict"]
    assert a["verdict_class"] in ("stable", "marginal")     # "marginal": slow frozen-time mode, growth < x2
    assert a["run"]["agrees_with_verdict"]


def test_verdict_on_the_paper_preset_agrees_with_the_run_and_says_why():
    """The paper's gains on the rig: the command saturates ~100 % and the arm does not track; the verdict
    says unstable, agrees with the run, and the reasons give the numbers."""
    a, res = an.analyze("single_link_rig", "paper", stop_time=20.0, ts=0.01, points=50, return_result=True)
    s = res.summary
    assert max(s["saturation_fraction"]) >= 0.95
    assert max(s["rms_error"]) > 0.1 and not a["run"]["tracks"] and not a["run"]["stable"]
    assert a["verdict_class"] == "unstable" and a["run"]["agrees_with_verdict"]
    assert a["verdict"].startswith("sampled loop unstable at Ts = 10 ms")
    assert "saturated" in a["verdict"]                      # the linear model does not hold there, and it says so
    reasons = " | ".join(a["verdict_reasons"])
    assert f"exceeds u_max in {a['saturation']['fraction']:.1%} of the samples" in reasons
    assert "S-loop pole K_D/D_i" in reasons and "Nyquist frequency" in reasons
    D_i = (0.00265 + 0.353 * 0.15 ** 2) / 2.0               # D / (r K) of models/single_link_rig.toml
    assert f"K_D/D_i = {200.0 / D_i:.3g} rad/s" in reasons
    assert f"spectral radius reaches {a['worst']['spectral_radius']:.3g}" in reasons
    assert a["worst"]["spectral_radius"] > 1.0
    assert "does not track" in reasons


def test_the_analysed_run_is_the_in_process_run():
    """analyze's own run is fjedr.sim.loop.simulate's, column for column (fjedr reproduce uses it as the oracle)."""
    from fjedr.core.presets import make_controller
    from fjedr.sim.loop import simulate

    plant = load_plant("single_link_rig")
    _, run = an.analyze(plant, "fat", stop_time=1.0, ts=0.01, points=3, return_result=True)
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    ref = simulate(plant, ctrl, stop_time=1.0, ts=0.01)
    assert set(run.columns) == set(ref.columns) and "V_tracking" in run.columns
    for name, col in ref.columns.items():
        np.testing.assert_array_equal(run.columns[name], col, err_msg=name)
