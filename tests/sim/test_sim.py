"""The in-process closed loop: time grid, sample-and-hold, delay, metrics."""
import numpy as np
import pytest

from fjedr.core.params import load_plant
from fjedr.core.plant import sat
from fjedr.core.presets import make_controller
from fjedr.sim.loop import column_names, simulate


@pytest.fixture(scope="module")
def rig():
    return load_plant("single_link_rig")


def run(rig, delay=0, stop=1.0):
    ctrl, _, _ = make_controller("baseline", rig, 0.01)
    return simulate(rig, ctrl, stop_time=stop, ts=0.01, delay=delay)


def test_time_grid_is_from_the_step_count(rig):
    res = run(rig, stop=3.0)
    assert res.time.size == 301
    assert np.array_equal(res.time, np.arange(301) * 0.01)


def test_applied_voltage_is_the_saturated_command_or_the_previous_one(rig):
    res0, res1 = run(rig, 0), run(rig, 1)
    u0, ua0 = res0.joint("u", 1), res0.joint("u_applied", 1)
    assert np.array_equal(ua0, sat(u0, rig.joint.u_max))
    u1, ua1 = res1.joint("u", 1), res1.joint("u_applied", 1)
    assert ua1[0, 0] == 0.0 and np.array_equal(ua1[1:], sat(u1[:-1], rig.joint.u_max))
    # the delay changes the trajectory, but not the first state
    assert res0.columns["theta[1]"][0] == res1.columns["theta[1]"][0]
    assert not np.allclose(res0.columns["theta[1]"][5:], res1.columns["theta[1]"][5:])


def test_stop_time_must_be_whole_samples(rig):
    ctrl, _, _ = make_controller("baseline", rig, 0.01)
    with pytest.raises(ValueError, match="whole number"):
        simulate(rig, ctrl, stop_time=1.005, ts=0.01)


def test_summary_uses_second_half_and_counts_saturation(rig):
    res = run(rig, stop=2.0)
    e = res.columns["theta[1]"] - res.columns["theta_d[1]"]
    half = res.time >= 1.0
    assert res.summary["rms_error"][0] == pytest.approx(np.sqrt(np.mean(e[half] ** 2)))
    assert res.summary["max_abs_error"][0] == pytest.approx(np.max(np.abs(e[half])))
    over = np.abs(res.columns["u_unsat[1]"]) > 12.0
    assert res.summary["saturation_fraction"][0] == pytest.approx(over.mean())


def test_column_names_follow_fmi_structured_naming():
    assert column_names("e", np.zeros(2)) == ["e[1]", "e[2]"]
    assert column_names("D_hat", np.zeros((2, 2))) == ["D_hat[1,1]", "D_hat[1,2]", "D_hat[2,1]", "D_hat[2,2]"]
    assert column_names("norm_W_D", 1.0) == ["norm_W_D"]


def test_fat_run_records_the_tracking_part_of_V():
    from fjedr.core.fat_laws import lyapunov
    from fjedr.core.plant import Plant
    from fjedr.core.presets import make_controller

    pp = load_plant("two_link_planar")
    ctrl, _, _ = make_controller("paper", pp, 0.01)
    res = simulate(pp, ctrl, stop_time=0.5, ts=0.01)
    V = res.columns["V_tracking"]
    assert V.shape == res.time.shape and np.all(V >= 0) and V.max() > 0
    # row 20 by hand: 1/2 S^T D S + 1/2 sum rK Kb_hat e_theta^2
    k, plant = 20, Plant(pp)
    S = res.joint("S", 2)[k]
    et = res.joint("e_theta", 2)[k]
    D = plant.rigid.D(res.joint("theta", 2)[k])
    rK = np.asarray(pp.joint.r) * np.asarray(pp.joint.K)
    hand = 0.5 * S @ D @ S + 0.5 * np.sum(rK * np.asarray(ctrl.params.Kb_hat) * et ** 2)
    assert V[k] == pytest.approx(hand, rel=1e-12)
    z = np.zeros((2, 1))
    assert V[k] == lyapunov(S, et, D / rK[:, None], ctrl.params.Kb_hat, z, z, z, z, ctrl.params, rK=rK)
