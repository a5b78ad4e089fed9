"""The interval integrator (ETDRK4) against scipy's Radau, and its step-size rule."""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fjedr.core.integrate import SUBSTEP_PER_PERIOD, Integrator, jacobian
from fjedr.core.params import load_plant
from fjedr.core.plant import Plant, sat

DT = 1e-3
"""Communication interval (s)."""


@functools.lru_cache(maxsize=None)
def plant_of(model_name):
    return Plant(load_plant(model_name))


def drive_voltage(t, u_max, n, hold):
    """Open-loop test voltage (V): a 1 Hz sinusoid sampled every ``hold`` s, plus pulses.

    0.4 u_max sinusoid, phase-shifted per joint, and in every second two 50 ms pulses
    of 1.5 u_max (at 0.05 s and, reversed, at 0.20 s), alternating in sign between
    joints: the amplifier saturates, the flexible modes and the fast electrical
    transients are excited, the links swing through large, coupled angles.
    """
    t_held = hold * math.floor(t / hold + 1e-9)
    joint = np.arange(n)
    base = 0.4 * np.sin(2 * math.pi * 1.0 * t_held + joint)
    tc = t % 1.0
    pulse = 1.5 if 0.05 <= tc < 0.10 else (-1.5 if 0.20 <= tc < 0.25 else 0.0)
    return u_max * (base + pulse * (-1.0) ** joint)


def max_theta_error(plant, stop_time, hold):
    """Largest |theta - theta_ref| (rad) over 1 ms intervals; reference: Radau per interval."""
    integ = Integrator(plant)
    n = plant.n
    x = np.zeros(5 * n)
    y = x.copy()
    worst = 0.0
    for k in range(int(round(stop_time / DT))):
        t = k * DT
        u = drive_voltage(t, plant.u_max, n, hold)
        x = integ.step(x, DT, u)
        ua = sat(u, plant.u_max)
        ref = solve_ivp(lambda s, z: plant.rhs(z, ua), (t, t + DT), y, method="Radau", rtol=1e-10, atol=1e-12)
        assert ref.success, ref.message
        y = ref.y[:, -1]
        worst = max(worst, float(np.abs(x[:n] - y[:n]).max()))
    return worst, y


# Radau at rtol 1e-10 costs 10-75 ms per interval on these plants (its fresh start after
# every voltage change dominates), so the always-run check is short and holds the
# sinusoid for 10 ms, the paper's controller sample time; both pulses fall inside it.
CI_STOP_TIME = 0.3
CI_HOLD = 10e-3


def test_accuracy_vs_radau(model_name):
    plant = plant_of(model_name)
    err, y = max_theta_error(plant, CI_STOP_TIME, CI_HOLD)
    assert np.abs(y[:plant.n]).max() > 0.1          # the test signal really moved the links
    assert err < 1e-6, f"{model_name}: max |theta error| = {err:.3g} rad"


@pytest.mark.slow
def test_accuracy_vs_radau_full(model_name):
    # The acceptance run: 20 s, voltage updated every 1 ms interval.
    plant = plant_of(model_name)
    err, _ = max_theta_error(plant, 20.0, DT)
    assert err < 1e-6, f"{model_name}: max |theta error| = {err:.3g} rad"


def test_zero_length_step_returns_state(model_name):
    plant = plant_of(model_name)
    integ = Integrator(plant)
    x = np.arange(5 * plant.n, dtype=float) * 0.1
    y = integ.step(x, 0.0, plant.u_max)
    np.testing.assert_array_equal(y, x)
    assert y is not x
    y[0] = 99.0
    assert x[0] != 99.0                               # a copy, not a view


def test_disturbance_enters_like_a_voltage(model_name):
    # eq. (3): sat(u) - phi drives the winding, so (u, phi) acts like (sat(u) - phi, 0).
    plant = plant_of(model_name)
    integ = Integrator(plant)
    x, _ = plant.equilibrium(np.full(plant.n, 0.3))
    u = 1.3 * plant.u_max
    phi = 0.25 * plant.u_max
    np.testing.assert_allclose(integ.step(x, DT, u, phi), integ.step(x, DT, plant.u_max - phi),
                               rtol=1e-12, atol=1e-12)


def test_linear_part_is_jacobian_at_rest(model_name):
    # The documented A = df/dx at rest (theta = 0, no current).
    plant = plant_of(model_name)
    integ = Integrator(plant)
    A_fd = jacobian(lambda x: plant.rhs(x, np.zeros(plant.n)), np.zeros(5 * plant.n))
    np.testing.assert_allclose(integ.A, A_fd, rtol=1e-6, atol=1e-6 * np.abs(A_fd).max())


def test_linear_part_plus_residual_is_rhs(model_name):
    # A x + N(x) = f(x), N zero but in the link-acceleration rows, away from rest too.
    plant = plant_of(model_name)
    integ = Integrator(plant)
    n = plant.n
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.uniform(-1.0, 1.0, 5 * n) * np.repeat([2.0, 5.0, 20.0, 50.0, 1.0], n)
        f = plant.rhs(x, np.zeros(n))
        Ax_N = integ.A @ x
        Ax_N[n:2 * n] += integ.residual(x)
        np.testing.assert_allclose(Ax_N, f, rtol=1e-12, atol=1e-12 * np.abs(f).max())


def test_substeps_formula(model_name):
    """h = dt / m <= SUBSTEP_PER_PERIOD * 2 pi / omega_max with m as small as that allows.

    omega_max: the largest modulus among the eigenvalues of A without the n electrical
    (largest-modulus) poles, computed here independently of the integrator.
    """
    plant = plant_of(model_name)
    n = plant.n
    A = jacobian(lambda x: plant.rhs(x, np.zeros(n)), np.zeros(5 * n))
    mod = np.sort(np.abs(np.linalg.eigvals(A)))
    omega_max = mod[mod < mod[-n] * (1 - 1e-9)].max()
    h_max = SUBSTEP_PER_PERIOD * 2 * math.pi / omega_max

    integ = Integrator(plant)
    assert integ.omega_max == pytest.approx(omega_max, rel=1e-6)
    assert integ.h_max == pytest.approx(h_max, rel=1e-6)
    for dt in (1e-5, 1e-4, 1e-3, 2.5e-3, 1e-2, 0.1, 1.0, h_max, 3 * h_max, 3 * h_max * 1.001):
        m = integ.substeps(dt)
        assert m == max(1, math.ceil(dt / h_max - 1e-9)), dt
        assert dt / m <= h_max * (1 + 1e-9)                 # small enough
        assert m == 1 or dt / (m - 1) > h_max * (1 - 1e-9)  # and no more substeps than needed
    # the fraction of the period is a parameter
    finer = Integrator(plant, substep_per_period=SUBSTEP_PER_PERIOD / 2)
    assert finer.h_max == pytest.approx(h_max / 2, rel=1e-6)
    assert finer.substeps(0.1) == max(1, math.ceil(0.1 / (h_max / 2) - 1e-9))


def test_fourth_order_convergence():
    # One long interval of the strongly coupled 2-link arm: halving the substep divides the
    # error by about 2^4 = 16 (reference: the same scheme with 64x smaller substeps).
    plant = plant_of("two_link_planar")
    x0, _ = plant.equilibrium(np.array([0.8, -0.6]))
    x0[plant.n:2 * plant.n] = [2.0, -3.0]
    u = np.array([10.0, -8.0])
    dt = 0.05

    def run(frac):
        return Integrator(plant, substep_per_period=frac).step(x0, dt, u)[:plant.n]

    ref = run(1 / 256)
    errs = [np.abs(run(f) - ref).max() for f in (1 / 4, 1 / 8, 1 / 16)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(10 < q < 25 for q in ratios), (errs, ratios)


def test_arm3_substep_is_sane():
    # Set by the fastest electro-mechanical pole (about 260 rad/s), not by La/Ra = 0.1 ms.
    integ = Integrator(plant_of("arm3"))
    assert 100 < integ.omega_max < 1000
    assert 1 <= integ.substeps(DT) <= 4


# ------------------------------------------------------------------ limits and the error estimate
def test_substep_limit_refuses_endless_intervals():
    """Regression (issue 11): ``simulate --ts 1e9`` looped over 2e11 substeps; now one clear error."""
    from fjedr.core.limits import MAX_SUBSTEPS, LimitError

    integ = Integrator(Plant(load_plant("single_link_rig")))
    with pytest.raises(LimitError, match=f"substeps per interval .* exceeds the limit of {MAX_SUBSTEPS}"):
        integ.step(np.zeros(5), 1e9, np.zeros(1))
    with pytest.raises(LimitError, match="finite"):
        integ.step(np.zeros(5), float("inf"), np.zeros(1))
    assert integ.substeps(MAX_SUBSTEPS * integ.h_max * 0.999) <= MAX_SUBSTEPS


def test_error_estimate_is_quiet_on_the_shipped_models(model_name):
    """Two seconds of each shipped loop with its tuned preset: no interval over the tolerance."""
    import warnings

    from fjedr.core.integrate import ERROR_TOLERANCE, IntegrationAccuracyWarning
    from fjedr.core.presets import make_controller
    from fjedr.sim.loop import simulate

    plant = load_plant(model_name)
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IntegrationAccuracyWarning)
        simulate(plant, ctrl, stop_time=2.0, ts=0.01)
    assert ERROR_TOLERANCE == 1e-5


def test_error_estimate_warns_and_bounds_the_true_error_with_extreme_u_max():
    """Regression (issue 11): with u_max = 1000 V an interval was off against Radau with no warning.

    The estimate must exceed the tolerance, warn (once), and be at least the true error.
    """
    import dataclasses

    from fjedr.core.integrate import ERROR_TOLERANCE, IntegrationAccuracyWarning

    p = load_plant("single_link_rig")
    plant = Plant(dataclasses.replace(p, joint=dataclasses.replace(p.joint, u_max=(1e3,))))
    integ = Integrator(plant)
    x0 = np.array([1.0, 200.0, 1.0, 200.0, 0.0])
    u = np.array([1e3])
    with pytest.warns(IntegrationAccuracyWarning, match="error estimate"):
        x = integ.step(x0, 0.01, u)
    ref = solve_ivp(lambda s, z: plant.rhs(z, u), (0, 0.01), x0, method="Radau", rtol=1e-11, atol=1e-13).y[:, -1]
    assert integ.intervals_over_tolerance == 1 and integ.error_estimate_max > ERROR_TOLERANCE
    assert abs(ref[0] - x[0]) <= integ.error_estimate_max
