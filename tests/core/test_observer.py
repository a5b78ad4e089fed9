"""The eta observer and the motor lead of the FAT controller (docs/derivation.md section 9)."""
import dataclasses
import math

import numpy as np
import pytest

from fjedr.sim.batch import simulate_batch
from fjedr.core.controller import FatController
from fjedr.core.fat_laws import eta_observer, motor_lead
from fjedr.core.fat_params import load_controller
from fjedr.core.params import MODELS_DIR, ParamError, load_plant, load_toml, perturb_plant
from fjedr.sim.loop import simulate
from fjedr.analysis.rest import loop_decay

RIG = load_plant("single_link_rig")
OBSERVER = {"tau_eta": 0.027, "Tm_hat": 0.064, "tau_lead": 0.0065, "alpha": 21.0, "K_D": 0.21, "Lambda": 8.0,
            "Q_g": 5.8, "tau_v": 0.029, "tau_md": 0.044}
"""A rig design with the observer and the lead (close to the shipped preset, fixed here)."""


def _table(**over):
    return {**load_toml(MODELS_DIR / "single_link_rig.fat.toml"), **OBSERVER, **over}


def _ctrl(table, plant=RIG):
    return FatController(load_controller(table, plant.n, r=plant.joint.r, u_max=plant.joint.u_max), plant.n, 0.01)


def _with_phi(plant, amplitude, frequency, kind="sinusoid"):
    d = dataclasses.replace(plant.disturbance, kind=kind, amplitude=amplitude, frequency=frequency)
    return dataclasses.replace(plant, disturbance=d)


def test_eta_observer_recovers_a_constant_residual_of_an_exact_motor_model():
    # motor exactly u = Kb (dthm + Tm ddthm) + c: the observer's lowpass of the residual converges to c
    Kb, Tm, c, tau, ts = 0.26, 0.08, 0.7, 0.03, 0.01
    t = np.arange(400) * ts
    dthm = np.sin(2.0 * t)
    ddthm = 2.0 * np.cos(2.0 * t)
    low = obs = 0.0
    ddf = 0.0
    for k in range(1, len(t)):
        u_prev = Kb * (dthm[k] + Tm * ddthm[k]) + c          # what the motor took over the last interval
        ddf = (tau * ddf + dthm[k] - dthm[k - 1]) / (tau + ts)  # Q s dthm, as the controller filters it
        obs, low = eta_observer(u_prev, dthm[k], ddf, 0.0, low, Kb, Tm, tau, ts)
    # the inertia part is removed up to the filter's lag: what is left is c plus a small residual
    assert abs(obs - c) < 0.05 * Kb * Tm * 2.0 * 2.0 + 1e-3
    assert abs(obs - c) < 0.02


def test_motor_lead_is_zero_without_Tm_hat_and_first_sample():
    u = np.array([1.0])
    out, v_m, dv_m = motor_lead(u, np.array([2.0]), np.array([0.1]), np.zeros(1), np.zeros(1), 0.26, 10.0,
                                np.array([0.08]), 0.0, 0.01, True)
    assert out == u and v_m == pytest.approx(2.0 - 1.0) and dv_m == 0.0
    out, _, dv_m = motor_lead(u, np.array([2.0]), np.array([0.1]), np.array([0.5]), np.zeros(1), 0.26, 10.0,
                              np.array([0.0]), 0.0, 0.01, False)
    assert out == u and dv_m == pytest.approx(50.0)


def test_defaults_are_the_paper_controller():
    c = _ctrl(load_toml(MODELS_DIR / "single_link_rig.fat_priors.toml"))
    assert c.get_state()["version"] == 1 and "observer" not in c.get_state()
    c.step(0.0, [0.0], [0.0])
    np.testing.assert_array_equal(c.diagnostics()["eta_obs"], [0.0])


def test_Tm_hat_needs_the_observer():
    with pytest.raises(ParamError) as e:
        load_controller({**_table(), "tau_eta": 0.0}, 1, r=1.0, u_max=12.0)
    assert e.value.key == "Tm_hat" and "tau_eta > 0" in e.value.rule


def test_state_round_trip_with_observer_is_bit_identical():
    a = _ctrl(_table())
    for k in range(30):
        a.step(0.01 * k, [0.01 * k], [0.012 * k])
    state = a.get_state()
    assert state["version"] == 2 and set(state["observer"]) >= {"eta_obs", "u_prev"}
    b = _ctrl(_table())
    b.set_state(state)
    for k in range(30, 40):
        np.testing.assert_array_equal(a.step(0.01 * k, [0.3], [0.35]), b.step(0.01 * k, [0.3], [0.35]))
    with pytest.raises(ValueError, match="version 2"):
        b.set_state({**state, "version": 1})


def test_batch_equals_per_run_with_observer():
    plants = [_with_phi(perturb_plant(RIG, 0.2, s), 0.8, 1.4) for s in (3, 4)]
    for delay in (0, 1):
        batch = simulate_batch(plants, [_ctrl(_table(), p) for p in plants], 5.0, 0.01, delay=delay)
        for p, b in zip(plants, batch):
            r = simulate(p, _ctrl(_table(), p), 5.0, 0.01, delay=delay)
            assert np.max(np.abs(r.columns["theta[1]"] - b.columns["theta[1]"])) <= 1e-12
            assert np.max(np.abs(r.columns["u[1]"] - b.columns["u[1]"])) <= 1e-12


@pytest.mark.parametrize("freq", [0.5, 1.0, 2.0])
def test_observer_rejects_a_time_varying_disturbance(freq):
    """1.2 V (10 % of u_max) at 0.5-2 Hz: the same gains without the observer track 3x worse or diverge."""
    plant = _with_phi(RIG, 1.2, freq)
    with_obs = simulate(plant, _ctrl(_table()), 20.0, 0.01).summary
    assert with_obs["rms_error"][0] <= 0.02 and with_obs["max_abs_error"][0] <= 0.05
    try:
        without = simulate(plant, _ctrl(_table(tau_eta=0.0, Tm_hat=0.0)), 20.0, 0.01).summary["rms_error"][0]
    except (ValueError, ArithmeticError):
        without = math.inf
    assert without > 3.0 * with_obs["rms_error"][0]


def test_the_lead_is_what_lets_the_motor_loop_be_fast():
    """Section 9: without the motor model, alpha(Tm - tau_eta) < 1 bounds the motor loop; with it, not."""
    fast = {"alpha": 30.0}
    assert loop_decay(RIG, _table(**fast), thetas=[np.array([1.0])]) > 0.5
    assert loop_decay(RIG, _table(**fast, Tm_hat=0.0), thetas=[np.array([1.0])]) < 0.0


def test_sampled_loop_with_delay_adds_the_held_command_state():
    from fjedr.analysis import sampled_loop

    c = _ctrl(_table())
    for _ in range(3):
        c.step(0.0, [1.0], [1.2])
    rec = {"t": 0.0, "state": c.get_state(), "theta": np.array([1.0]), "theta_m": np.array([1.2]), "dtheta": None}
    Ap = -np.eye(5)
    Bp = np.zeros((5, 1))
    Bp[4, 0] = 1.0
    Cy = np.zeros((2, 5))
    Cy[0, 0] = Cy[1, 2] = 1.0
    d0 = sampled_loop(c, rec, Ap, Bp, Cy, 0.01)
    d1 = sampled_loop(c, rec, Ap, Bp, Cy, 0.01, delay=1)
    assert d1["M"].shape[0] == d0["M"].shape[0] + 1
    # the plant rows see the held command only: no direct path from the controller to x
    np.testing.assert_array_equal(d1["M"][:5, 6:], 0.0)
    np.testing.assert_allclose(d1["M"][:5, 5:6], d0["Gamma"])
