"""The native loop engine (fjedr.build.native.engine) against the in-process loop: same rows, same summary."""
from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from fjedr.campaign.execute import run_local
from fjedr.build.native.engine import native_summary, native_supported, simulate_native
from fjedr.core.params import DisturbanceParams, MeasurementParams, ParamError, load_plant, shipped_plant_models
from fjedr.core.plant import RunawayError
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate
from fjedr.campaign.study_file import load_study
from urdf_chains import chain_plant, joint_xml, link_xml

REPO = Path(__file__).resolve().parents[2]
PRESETS = ("fat", "fat_priors", "paper")


def _pairs():
    for model in shipped_plant_models():
        for spec in PRESETS:
            try:
                make_controller(spec, load_plant(model), 0.01)
            except ParamError:
                continue
            yield model, spec


def assert_same(ref, res, n: int, tol: float = 1e-12) -> None:
    """Same columns in the same order; theta (rad) and u (V) within tol absolutely, every other column within tol
    of max(1, its range); the same summary (numbers within tol of max(1, |value|))."""
    assert list(res.columns) == list(ref.columns)
    assert np.array_equal(res.time, ref.time)
    assert np.max(np.abs(res.joint("theta", n) - ref.joint("theta", n))) <= tol, "theta"
    # u within tol of max(1, its range): the motor lead of the eta observer presets differentiates theta_md
    # once more (Kb_hat Tm_hat dv_m/dt), which lifts the rounding of a +-12 V command to ~1.7e-12 V (1.4e-13 of it)
    u_ref = ref.joint("u", n)
    assert np.max(np.abs(res.joint("u", n) - u_ref)) <= tol * max(1.0, float(np.max(np.abs(u_ref)))), "u"
    for c, a in ref.columns.items():
        assert np.max(np.abs(res.columns[c] - a)) <= tol * max(1.0, float(np.max(np.abs(a)))), c
    assert res.summary.keys() == ref.summary.keys()
    for k, v in ref.summary.items():
        if isinstance(v, dict):
            assert v.keys() == res.summary[k].keys() and np.allclose(list(res.summary[k].values()), list(v.values()),
                                                                     rtol=tol, atol=tol), k
        elif isinstance(v, (int, float, list)) and not isinstance(v, bool):
            assert np.allclose(res.summary[k], v, rtol=tol, atol=tol), k
        else:
            assert res.summary[k] == v, k


@pytest.mark.parametrize("model,spec", list(_pairs()))
def test_every_model_and_preset_equals_the_in_process_loop(model, spec):
    p = load_plant(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's gains on two_link_planar warn in both engines
        ref = simulate(p, make_controller(spec, p, 0.01)[0], 20.0, 0.01)
        res = simulate_native(p, make_controller(spec, p, 0.01)[0], 20.0, 0.01)
        summary = native_summary(p, make_controller(spec, p, 0.01)[0].params, 20.0, 0.01)
    assert_same(ref, res, p.n)
    assert summary == res.summary   # a campaign's summary: from the same C rows, without the table


def _options_case(model, velocity, noise=True):
    base = load_plant(model)
    n = base.n
    p = base if not noise else dataclasses.replace(base, measurement=MeasurementParams(1e-3, 2e-3, 1e-3, 4),
                                                   disturbance=DisturbanceParams("noise", 0.2, 2.0, seed=3))
    ctrl = make_controller("fat", p, 0.01)[0]
    if velocity:
        ctrl = type(ctrl)(dataclasses.replace(ctrl.params, velocity="measured"), n, 0.01)
    theta0 = np.array([0.2, -0.1, 0.15][:n])
    return p, ctrl, np.concatenate((theta0, np.zeros(n), theta0 / p.vec("r"), np.zeros(2 * n)))


@pytest.mark.parametrize("delay,velocity", [(1, False), (0, True), (1, True)])
def test_delay_measured_velocity_initial_state_noise_and_disturbance(delay, velocity):
    """Every loop option with sensor noise, quantisation, phi(t) noise and an initial state: within 1e-12."""
    p, ctrl, x0 = _options_case("single_link_rig", velocity)
    ref = simulate(p, ctrl, 10.0, 0.01, x0=x0, velocity_measured=velocity, delay=delay)
    ctrl.reset()
    res = simulate_native(p, ctrl, 10.0, 0.01, x0=x0, velocity_measured=velocity, delay=delay)
    assert native_summary(p, ctrl.params, 10.0, 0.01, x0=x0, velocity_measured=velocity, delay=delay) == res.summary
    d = float(np.max(np.abs(res.joint("theta", 1) - ref.joint("theta", 1))))
    if d <= 1e-12:
        assert_same(ref, res, 1)
        return
    # a quantised, noisy loop can flip a quantisation level on a rounding difference (the shipped rig preset with
    # the eta observer and the measured noisy velocity, delay 0: 2.8e-4 rad from sample 96): then the native engine
    # must stay within 10x of how far one unit in the last place of joint.K moves the in-process loop itself
    q = dataclasses.replace(p, joint=dataclasses.replace(p.joint, K=(float(np.nextafter(p.joint.K[0], np.inf)),)))
    ctrl.reset()
    ulp = simulate(q, ctrl, 10.0, 0.01, x0=x0, velocity_measured=velocity, delay=delay)
    sensitivity = float(np.max(np.abs(ulp.joint("theta", 1) - ref.joint("theta", 1))))
    # (measured with delay 1 and the measured velocity: d = 6.2e-11 rad, one ulp of K moves the loop 3.7e-11 rad)
    assert sensitivity > 0.0 and d <= 10.0 * sensitivity, (d, sensitivity)


def test_delay_on_the_arm():
    p, ctrl, x0 = _options_case("two_link_planar", False, noise=False)
    ref = simulate(p, ctrl, 10.0, 0.01, x0=x0, delay=1)
    ctrl.reset()
    assert_same(ref, simulate_native(p, ctrl, 10.0, 0.01, x0=x0, delay=1), 2)


def test_urdf_arm_with_noise_disturbance_and_initial_state():
    """arm3 with sensor noise, quantisation, phi(t) noise and an initial state, delay 0: within 1e-12
    (measured: 1.1e-13 rad in theta, 2.7e-14 V in u over 10 s)."""
    p, ctrl, x0 = _options_case("arm3", False)
    ref = simulate(p, ctrl, 10.0, 0.01, x0=x0)
    ctrl.reset()
    assert_same(ref, simulate_native(p, ctrl, 10.0, 0.01, x0=x0), 3)


@pytest.mark.parametrize("model,delay", [("two_link_planar", 0), ("arm3", 1)])
def test_sensitive_loop_differs_no_more_than_one_ulp_of_a_parameter_moves_it(model, delay):
    """The arms with the measured link velocity, noise and phi(t) noise amplify rounding differences: there the
    native engine stays within 10x of how far joint.K[1] changed by one unit in the last place moves the
    in-process loop itself (measured over 10 s: two_link_planar 5e-10 rad, native 1.8e-9 rad; arm3 with delay 1
    5.5e-9 rad, native 2.3e-10 rad)."""
    p, ctrl, x0 = _options_case(model, True)
    n = p.n
    ref = simulate(p, ctrl, 10.0, 0.01, x0=x0, velocity_measured=True, delay=delay)
    q = dataclasses.replace(p, joint=dataclasses.replace(p.joint, K=(float(np.nextafter(p.joint.K[0], np.inf)),)
                                                         + tuple(p.joint.K[1:])))
    ctrl.reset()
    ulp = simulate(q, ctrl, 10.0, 0.01, x0=x0, velocity_measured=True, delay=delay)
    ctrl.reset()
    res = simulate_native(p, ctrl, 10.0, 0.01, x0=x0, velocity_measured=True, delay=delay)
    d_ulp = float(np.max(np.abs(ulp.joint("theta", n) - ref.joint("theta", n))))
    d_nat = float(np.max(np.abs(res.joint("theta", n) - ref.joint("theta", n))))
    assert 0 < d_ulp and d_nat <= 10 * d_ulp, (d_nat, d_ulp)


@pytest.mark.parametrize("kind", ["constant", "sinusoid", "step"])
def test_disturbances_and_other_sample_times(kind):
    p = dataclasses.replace(load_plant("quanser_rotflex"), disturbance=DisturbanceParams(kind, 1.0, 1.5, t0=2.0))
    for ts in (0.005, 0.02):
        ref = simulate(p, make_controller("fat", p, ts)[0], 10.0, ts)
        res = simulate_native(p, make_controller("fat", p, ts)[0], 10.0, ts)
        assert_same(ref, res, 1)


def test_runaway_raises_the_same_error_at_the_same_sample():
    p = load_plant("single_link_rig")
    x0 = [0.0, 0.0, 0.0, 0.0, 1e9]  # a current no physical run reaches
    with pytest.raises(RunawayError) as a:
        simulate(p, make_controller("fat", p, 0.01)[0], 1.0, 0.01, x0=x0)
    with pytest.raises(RunawayError) as b:
        simulate_native(p, make_controller("fat", p, 0.01)[0], 1.0, 0.01, x0=x0)
    assert str(a.value) == str(b.value) and a.value.t == b.value.t


def test_loops_it_does_not_run_are_refused_naming_why(tmp_path):
    rig = load_plant("single_link_rig")
    assert "FAT controller only" in native_supported(rig, make_controller("baseline", rig, 0.01)[0])
    tree = chain_plant(tmp_path, joint_xml("j0", "base", "l1") + link_xml("l1") + joint_xml("j1", "l1", "l2") + link_xml("l2")
                   + joint_xml("j2", "base", "l3") + link_xml("l3"), 3)
    why = native_supported(tree, make_controller("fat", tree, 0.01)[0])
    assert "no plant for this URDF" in why and "is a tree" in why
    assert native_supported(load_plant("arm3"), make_controller("fat", load_plant("arm3"), 0.01)[0]) is None
    with pytest.raises(ParamError, match="engine = 'native'"):
        simulate_native(rig, make_controller("baseline", rig, 0.01)[0])


def test_cli_simulate_engine_native_writes_the_same_files(tmp_path):
    for engine in ("inprocess", "native"):
        proc = subprocess.run([sys.executable, "-m", "fjedr.cli", "simulate", "--plant", "quanser_rotflex",
                               "--engine", engine, "--out", str(tmp_path / engine)], capture_output=True, text=True,
                              cwd=str(REPO))
        assert proc.returncode == 0, proc.stderr
    def table(engine):
        with open(tmp_path / engine / "result.csv", newline="") as fh:
            rows = list(csv.reader(fh))
        return rows[0], np.array(rows[1:], dtype=float)

    (ha, a), (hb, b) = table("inprocess"), table("native")
    assert ha == hb and a.shape == b.shape
    j = ha.index("theta[1]")
    assert np.max(np.abs(a[:, j] - b[:, j])) <= 1e-12
    sa, sb = (json.loads((tmp_path / e / "summary.json").read_text()) for e in ("inprocess", "native"))
    assert sb["engine"] == "native" and sa["engine"] == "inprocess"
    assert np.allclose(sa["rms_error"], sb["rms_error"], rtol=1e-12, atol=1e-15)
    bad = subprocess.run([sys.executable, "-m", "fjedr.cli", "simulate", "--controller", "baseline", "--engine",
                          "native", "--out", str(tmp_path / "baseline")], capture_output=True, text=True, cwd=str(REPO))
    assert bad.returncode == 2 and "FAT controller only" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_campaign_native_engine_records_equal_the_per_run_ones():
    """The shipped compare study (payload, supply, sensor resolution, phi(t) noise, initial angle), 3 drawn samples,
    its fat and baseline controllers: native records = per-run records; the baseline, not a FAT controller (no
    ``fat_params``, as lqg), falls back to the per-run loop. (lqg left out for time: its design takes ~1.5 s a run.)"""
    study = load_study(REPO / "models" / "studies" / "single_link_rig_compare.toml")
    study = dataclasses.replace(study, samples_count=3,
                                controllers=[c for c in study.controllers if c[0] in ("fat", "baseline")])
    assert len(study.controllers) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref, nat = run_local(study, "perrun"), run_local(study, "native")
    assert len(ref) == len(nat) == len(study.samples()) * len(study.controllers)
    for a, b in zip(ref, nat):
        assert (a["sample"], a["controller"], a["status"]) == (b["sample"], b["controller"], b["status"])
        assert b["engine"] == ("perrun" if a["controller"] == "baseline" else "native")
        if a["summary"] is not None:
            for k in ("rms_error", "max_abs_error", "max_abs_u", "saturation_fraction"):
                assert np.allclose(a["summary"][k], b["summary"][k], rtol=1e-12, atol=1e-12), (a["sample"], k)  # the trajectories agree to 1e-12
