"""The P-PI cascade on voltage: one step by hand, saturation, anti-windup, state."""
import numpy as np
import pytest

from fjedr.core.baseline import BaselineController, load_baseline

TS = 0.01


def make(**gains):
    p = load_baseline({"kp": 4.0, "kv": 1.0, "Ti": 0.1, "tau_v": 0.0, **gains}, 1)
    return BaselineController(p, 1, TS, r=1.0, u_max=12.0)


def test_two_steps_by_hand():
    c = make()
    # t = 0: theta_d = 1, dtheta_d = -0.2 pi; theta = 0 -> w_ref = -0.2 pi + 4; no motor speed yet
    u0 = c.step(0.0, [0.0], [0.0])
    w_ref = -0.2 * np.pi + 4.0
    assert u0[0] == pytest.approx(w_ref)
    assert c.x_I[0] == pytest.approx(TS * 1.0 / 0.1 * w_ref)
    # t = Ts: motor moved 0.01 rad -> w = 1 rad/s
    theta_d, dtheta_d = 1 - 0.5 * np.sin(0.4 * np.pi * TS), -0.5 * 0.4 * np.pi * np.cos(0.4 * np.pi * TS)
    u1 = c.step(TS, [0.0], [0.01])
    ew = dtheta_d + 4.0 * theta_d - 1.0
    assert u1[0] == pytest.approx(ew + TS / 0.1 * w_ref)


def test_command_saturates_and_the_integrator_stops_winding_up():
    c = make(kp=100.0)
    for k in range(50):
        u = c.step(k * TS, [-1.0], [-1.0])
        assert abs(u[0]) <= 12.0
    assert u[0] == 12.0
    x_held = c.x_I.copy()
    c.step(50 * TS, [-1.0], [-1.0])
    np.testing.assert_array_equal(c.x_I, x_held)      # saturated and pushing further: frozen


def test_state_round_trip_continues_bit_identically():
    a, b = make(tau_v=0.02), make(tau_v=0.02)
    for k in range(20):
        a.step(k * TS, [0.01 * k], [0.012 * k])
    b.set_state(a.get_state())
    for k in range(20, 40):
        np.testing.assert_array_equal(a.step(k * TS, [0.01 * k], [0.012 * k]), b.step(k * TS, [0.01 * k], [0.012 * k]))


def test_non_finite_angle_is_refused():
    with pytest.raises(ValueError, match="theta_m"):
        make().step(0.0, [0.0], [float("nan")])
