"""The model-based peer fjedr.core.lqg / lqg_controller: design (python-control), loop behaviour, presets, state."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fjedr.core.lqg import closed_loop_matrix, design, disturbance_gain, linearize, load_lqg, nominal_plant, plant_model
from fjedr.core.lqg_controller import LqgController, feedforward
from fjedr.core.params import MODELS_DIR, ParamError, DisturbanceParams, load_plant, load_toml, perturb_plant
from fjedr.core.plant import Plant
from fjedr.core.presets import CONTROLLER_NAMES, make_controller
from fjedr.core.reference import make_reference
from fjedr.sim.loop import simulate

PLANTS = ["single_link_rig", "quanser_rotflex", "two_link_planar", "arm3"]
TS = 0.01


def _preset(name: str):
    path = MODELS_DIR / f"{name}.lqg.toml"
    data = load_toml(path)
    assert data.pop("controller") == "lqg"
    return data, path


def _controller(name: str = "single_link_rig", delay: int = 0, **over):
    plant = load_plant(name)
    data, path = _preset(name)
    p = load_lqg({**data, **over}, plant.n, file=path)
    return plant, LqgController(p, plant.n, TS, plant.joint.r, plant.joint.u_max, nominal_plant(p, plant.n, path),
                                delay=delay)


@pytest.mark.parametrize("name", PLANTS)
def test_every_preset_loads_and_designs_a_stable_loop(name):
    if name == "arm3":
        pytest.importorskip("pinocchio")
    plant = load_plant(name)
    for delay in (0, 1):
        ctrl, label, kind = make_controller("lqg", plant, TS, delay=delay)
        assert (label, kind) == ("lqg", "lqg")
        radius = np.abs(np.linalg.eigvals(closed_loop_matrix(ctrl.design))).max()
        assert radius < 0.999, (name, delay, radius)


def test_lqg_is_a_controller_name():
    assert "lqg" in CONTROLLER_NAMES


@pytest.mark.parametrize("delay", [0, 1])
def test_design_eigenvalues_are_regulator_and_filter_with_margin(delay):
    """Separation principle, checked with python-control's own eigenvalues of the two halves."""
    import control as ct

    _, c = _controller(delay=delay)
    d = c.design
    reg = ct.ss(d.Aa - d.Ba @ d.K_lqr, np.zeros((d.Aa.shape[0], 1)), np.zeros((1, d.Aa.shape[0])), 0, TS).poles()
    n_chi = d.A_chi.shape[0]
    filt = ct.ss((np.eye(n_chi) - d.L @ d.C_chi) @ d.A_chi, np.zeros((n_chi, 1)), np.zeros((1, n_chi)), 0,
                 TS).poles()
    loop = np.linalg.eigvals(closed_loop_matrix(d))
    assert np.abs(reg).max() < 0.999 and np.abs(filt).max() < 0.99
    expected = np.sort_complex(np.concatenate([reg, filt]))
    assert np.allclose(np.sort_complex(loop), expected, atol=1e-6)


def test_linearisation_matches_the_plant_rhs():
    """A of fjedr.core.lqg.linearize is the Jacobian of Plant.rhs at rest at theta0 (central differences)."""
    plant = Plant(load_plant("two_link_planar"))
    th0 = np.array([0.8, 0.6])
    x0, u0 = plant.equilibrium(th0)
    A, B, _ = linearize(plant, th0)
    h = 1e-6
    J = np.column_stack([(plant.rhs(x0 + h * e, u0) - plant.rhs(x0 - h * e, u0)) / (2 * h) for e in np.eye(10)])
    # the equilibrium holds gravity with a current; the linearisation at rest drops nothing else
    assert np.allclose(A, J, rtol=1e-5, atol=1e-5 * np.abs(J).max())
    assert np.allclose(B[8:], np.diag(1 / plant.La))


def test_feedforward_drives_the_nominal_model_along_the_reference():
    """x_d(t), u_ff(t) satisfy eqs. (1)-(3): d/dt x_d = rhs(x_d, u_ff) (central difference in t)."""
    params = load_plant("single_link_rig")
    plant = Plant(params)
    data, _ = _preset("single_link_rig")
    ref = make_reference(load_lqg(data, 1).reference, 1)
    for t in (0.3, 1.7, 4.2):
        x, u = feedforward(plant, ref, t)
        h = 1e-4
        dx = (feedforward(plant, ref, t + h)[0] - feedforward(plant, ref, t - h)[0]) / (2 * h)
        resid = dx - plant.rhs(x, u)
        assert np.abs(resid).max() < 1e-3 * np.abs(dx).max(), resid


def test_nominal_rig_tracking():
    """The stated nominal number: rms <= 0.001 rad over 10-20 s (20 s run, theta(0) = 0), both delays."""
    plant = load_plant("single_link_rig")
    for delay in (0, 1):
        ctrl, _, _ = make_controller("lqg", plant, TS, delay=delay)
        s = simulate(plant, ctrl, stop_time=20.0, ts=TS, delay=delay).summary
        assert s["rms_error"][0] <= 0.001 and s["max_abs_error"][0] <= 0.003, (delay, s)
        assert s["saturation_fraction_after_2s"][0] == 0.0


def test_disturbance_step_is_rejected():
    """A 1 V step of phi at t = 6 s (8 % of u_max): phi_hat converges to it, the error returns below 2 mrad."""
    plant = dataclasses.replace(load_plant("single_link_rig"),
                                disturbance=DisturbanceParams(kind="step", amplitude=1.0, t0=6.0))
    _, c = _controller()
    res = simulate(plant, c, stop_time=10.0, ts=TS)
    t, e = res.time, res.columns["theta[1]"] - res.columns["theta_d[1]"]
    phi_hat = res.columns["phi_hat[1]"]
    late = t >= 8.0
    assert abs(np.mean(phi_hat[late]) - 1.0) < 0.1
    assert np.max(np.abs(e[late])) < 0.002
    assert np.max(np.abs(e[(t > 6.0) & (t < 7.0)])) > np.max(np.abs(e[late]))  # the step was felt


def test_anti_windup_holds_the_integral_while_saturated():
    """Commanded far out of reach (theta_d 3 rad away, u_max 1 V): the integral stays frozen while clipped."""
    plant = load_plant("single_link_rig")
    _, c = _controller()
    c.u_max = np.array([1.0])
    _, free = _controller(anti_windup=False)
    free.u_max = np.array([1.0])
    for ctrl in (c, free):
        for k in range(100):
            ctrl.step(k * TS, np.array([-2.0]), np.array([-2.0]))
    assert abs(c.get_state()["z"][0]) < 1e-9
    assert abs(free.get_state()["z"][0]) > 0.5          # without anti-windup it winds up


def test_get_state_set_state_continues_bit_identically():
    plant = load_plant("single_link_rig")
    for delay in (0, 1):
        _, a = _controller(delay=delay)
        _, b = _controller(delay=delay)
        rng = np.random.default_rng(3)
        y = [(rng.normal(1.0, 0.1, 1), rng.normal(1.0, 0.1, 1)) for _ in range(40)]
        for k in range(20):
            a.step(k * TS, *y[k])
        b.set_state(json.loads(json.dumps(a.get_state())))      # JSON round trip
        for k in range(20, 40):
            ua, ub = a.step(k * TS, *y[k]), b.step(k * TS, *y[k])
            assert np.array_equal(ua, ub)
        assert a.get_state() == b.get_state()


def test_nan_input_is_named_and_leaves_the_state_unchanged():
    _, c = _controller()
    c.step(0.0, np.array([0.0]), np.array([0.0]))
    before = c.get_state()
    with pytest.raises(ValueError, match="theta_m"):
        c.step(0.01, np.array([0.0]), np.array([np.nan]))
    assert c.get_state() == before


@pytest.mark.parametrize("key, value, rule", [
    ("e_max", -1.0, "must be > 0"),
    ("q_phi", float("nan"), "finite"),
    ("delay", 2, "must be 0 or 1"),
    ("sigma_theta", [1e-3, 1e-3], "length"),
    ("model", "no_such_plant", "cannot be loaded"),
    ("bogus", 1.0, "unknown key"),
])
def test_bad_preset_values_name_file_key_and_rule(tmp_path, key, value, rule):
    data, _ = _preset("single_link_rig")
    data[key] = value
    path = tmp_path / "bad.lqg.toml"
    plant = load_plant("single_link_rig")
    with pytest.raises(ParamError) as exc:
        p = load_lqg(data, 1, file=path)
        nominal_plant(p, 1, path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and rule in msg, msg


def test_design_never_reads_the_sampled_plant():
    """The gains of a controller built for a perturbed plant are those of the nominal design."""
    nominal = load_plant("single_link_rig")
    perturbed = dataclasses.replace(perturb_plant(nominal, 0.2, 5), name=nominal.name)   # finds the same preset
    a, _, _ = make_controller("lqg", nominal, TS)
    b, _, _ = make_controller("lqg", perturbed, TS)
    assert np.array_equal(a.design.K_lqr, b.design.K_lqr) and np.array_equal(a.design.L, b.design.L)


def test_robust_stability_on_sampled_plants():
    """The linear loop of the rig's design on 40 plants of +-20 % (fjedr.params.perturb_plant, rigid body too):
    every one stable at delay 0, >= 95 % at delay 1 (measured: seeds 5 and 37 reach a spectral radius of 1.003)."""
    nominal = load_plant("single_link_rig")
    for delay, need in ((0, 40), (1, 38)):
        c, _, _ = make_controller("lqg", nominal, TS, delay=delay)
        radius = [np.abs(np.linalg.eigvals(closed_loop_matrix(
            c.design, plant_model(perturb_plant(nominal, 0.2, seed), c.design.theta0, TS)))).max()
            for seed in range(1, 41)]
        assert sum(r < 1.0 for r in radius) >= need, (delay, radius)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["quanser_rotflex", "two_link_planar"])
def test_nominal_tracking_other_plants(name):
    plant = load_plant(name)
    ctrl, _, _ = make_controller("lqg", plant, TS)
    s = simulate(plant, ctrl, stop_time=20.0, ts=TS).summary
    assert max(s["rms_error"]) <= 0.001 and max(s["saturation_fraction_after_2s"]) == 0.0, s


@pytest.mark.parametrize("name", PLANTS)
def test_compare_studies_name_lqg(name):
    from fjedr.campaign.study_file import load_study

    study = load_study(MODELS_DIR / "studies" / f"{name}_compare.toml")
    assert ("lqg", "lqg") in study.controllers


def test_analyze_refuses_lqg_with_one_line():
    from fjedr.analysis import analyze

    with pytest.raises(ParamError, match="FAT and baseline controllers only"):
        analyze(load_plant("single_link_rig"), "lqg", stop_time=0.1, points=2)


def test_campaign_builds_lqg_for_the_study_delay():
    from fjedr.campaign.runs import build_controller
    from fjedr.campaign.study_file import load_study

    study = dataclasses.replace(load_study(MODELS_DIR / "studies" / "single_link_rig_compare.toml"), delay=1)
    sample = study.samples()[3]
    from fjedr.campaign.study import sample_plant

    ctrl = build_controller(study, "lqg", sample_plant(study, sample), sample)
    assert isinstance(ctrl, LqgController) and ctrl.delay == 1


def test_disturbance_gain_predicts_the_simulated_error():
    """The linear loop's |theta/phi| at 1.5 Hz times a/sqrt(2) is the rms error a 0.5 V sinusoid adds (within 20 %),
    and a constant phi is rejected (gain ~ 0 at 0 Hz: disturbance state and integral)."""
    plant = load_plant("single_link_rig")
    _, c = _controller()
    g = disturbance_gain(c.design, 1.5)[0]
    assert disturbance_gain(c.design, 1e-6)[0] < 1e-3 * g
    quiet = simulate(plant, c, stop_time=10.0, ts=TS)
    c.reset()
    noisy = simulate(dataclasses.replace(plant, disturbance=DisturbanceParams(kind="sinusoid", amplitude=0.5,
                                                                              frequency=1.5)), c, 10.0, TS)
    e = lambda r: (r.columns["theta[1]"] - r.columns["theta_d[1]"])[r.time >= 5.0]   # noqa: E731
    added = np.sqrt(np.mean((e(noisy) - e(quiet)) ** 2))
    assert added == pytest.approx(g * 0.5 / np.sqrt(2), rel=0.2)
