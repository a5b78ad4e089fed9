"""The Python API (``import fjedr``): top-level names only, each taking a name, a path or the object."""
from __future__ import annotations

import importlib
import subprocess
import sys

import control as ct
import numpy as np
import pytest
from fmu_fixtures import fmu_dir  # noqa: F401

import fjedr


def test_from_a_model_name_to_the_margins_of_the_linearised_loop():
    a = fjedr.analyze("single_link_rig", stop_time=2.0, points=3)
    t = a.times[-1]
    gm, pm, *_ = ct.stability_margins(a.loop_transfer(t))  # L = -K P at t, python-control's convention
    point = a["points"][-1]
    assert gm == pytest.approx(point["gm"], rel=1e-6) and pm == pytest.approx(point["pm"], rel=1e-6)
    assert 1.5 < gm < 100 and 30 < pm < 90                        # the tuned preset has real margins (observer preset: gm 21.5)


@pytest.fixture(scope="module")
def analysis():
    return fjedr.analyze("single_link_rig", "fat", stop_time=2.0, points=3)


def test_analysis_systems_agree_with_its_json(analysis):
    for t, p in zip(analysis.times, analysis["points"]):
        sd = analysis.sampled_loop(t)
        assert sd.isdtime() and sd.dt == analysis.ts
        assert np.abs(np.linalg.eigvals(sd.A)).max() == pytest.approx(p["spectral_radius"], rel=1e-12)
        loop = analysis.loop(t)
        assert loop.isctime() and np.linalg.eigvals(loop.A).real.max() == pytest.approx(p["max_real_eig"], rel=1e-6)
        gmd, pmd, *_ = ct.stability_margins(analysis.sampled_loop_transfer(t), method="frd")
        assert gmd == pytest.approx(p["gm_sampled"], rel=1e-5) and pmd == pytest.approx(p["pm_sampled"], rel=1e-5)


def test_analysis_signal_names_and_times(analysis):
    t = analysis.times[1]
    assert analysis.loop(t).input_labels == ["phi[1]", "d_u[1]", "r[1]"]
    assert {"theta[1]", "u[1]", "u_ctrl[1]"} <= set(analysis.loop(t).output_labels)
    assert analysis.plant(t).input_labels == ["u[1]", "phi[1]"]
    assert analysis.controller(t).output_labels == ["u[1]"]
    assert analysis["verdict"] == analysis.data["verdict"] and "points" in analysis
    with pytest.raises(ValueError, match="not an analysed time"):
        analysis.plant(t + 0.3)


def test_name_path_and_object_give_the_same_run(tmp_path):
    from fjedr.core.params import MODELS_DIR

    plant = fjedr.load_plant("single_link_rig")
    assert fjedr.load_plant(MODELS_DIR / "single_link_rig.toml") == plant and fjedr.load_plant(plant) is plant
    by_name = fjedr.simulate("single_link_rig", "fat", stop_time=1.0)
    by_path = fjedr.simulate(MODELS_DIR / "single_link_rig.toml", MODELS_DIR / "single_link_rig.fat.toml",
                             stop_time=1.0)
    ctrl = fjedr.load_controller("fat", plant)
    by_object = fjedr.simulate(plant, ctrl, stop_time=1.0)
    by_object_again = fjedr.simulate(plant, ctrl, stop_time=1.0)           # reset first: the same run
    for other in (by_path, by_object, by_object_again):
        np.testing.assert_array_equal(other.columns["theta[1]"], by_name.columns["theta[1]"])


def test_cosim_by_name_equals_the_in_process_loop(fmu_dir):  # noqa: F811
    fmu = fjedr.cosim("single_link_rig", "fat", stop_time=1.0, fmu_dir=fmu_dir, build=False)
    ref = fjedr.simulate("single_link_rig", "fat", stop_time=1.0)
    assert np.max(np.abs(fmu.joint("theta", 1) - ref.joint("theta", 1))) <= 1e-9


def test_build_fmus_tune_and_run_campaign_are_the_modules_functions():
    assert fjedr.build_fmus.__module__ == "fjedr.api" and fjedr.run_campaign.__module__ == "fjedr.api"
    importlib.import_module("fjedr.fmi.cosim")      # the modules live in their layers, under other names:
    importlib.import_module("fjedr.tuning")         # importing them leaves the API functions in place

    assert fjedr.cosim.__module__ == "fjedr.api" and fjedr.tune.__module__ == "fjedr.api"
    assert fjedr.fmi.cosim.DEFAULT_FMU_DIR.parts == ("build", "fmu") and callable(fjedr.tuning.evaluate)


def test_tune_and_run_campaign_bounded():
    out = fjedr.tune("single_link_rig", robust=1, max_evals=2, stop_time=2.0, analyze_points=2, log=lambda m: None)
    assert {"table", "result", "start_result"} <= set(out)
    records = fjedr.run_campaign("single_link_rig", samples=1, stop_time=1.0, workers=1)
    assert [r["sample_name"] for r in records] == ["nominal", "disturbance_1.2V", "mc_1"]
    assert all(r["status"] in ("ok", "violation") and r["summary"]["finite"] for r in records)   # every run finished


def test_import_fjedr_is_light():
    code = "import sys, fjedr; print(sorted(m for m in ('numpy', 'control', 'fmpy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    assert set(fjedr.__all__) >= {"load_plant", "load_controller", "simulate", "cosim", "build_fmus", "analyze",
                                  "tune", "run_campaign"}
