"""FJEDR plant, eqs. (1)-(4): energy, saturation, equilibria, disturbances, sensors."""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from fjedr.core.integrate import Integrator
from fjedr.core.params import DisturbanceParams, MeasurementParams, load_plant
from fjedr.core.plant import Plant, dzn, make_disturbance, measure, sat, unpack


@functools.lru_cache(maxsize=None)
def plant_of(model_name):
    return Plant(load_plant(model_name))


def nontrivial_state(plant):
    """Links displaced and moving, springs twisted, currents flowing (5n state)."""
    n, r = plant.n, plant.r
    theta = np.linspace(0.6, -0.4, n)
    dtheta = np.linspace(-1.0, 1.5, n)
    theta_m = (theta + 0.05) / r                 # 0.05 rad spring twist on the link side
    dtheta_m = (dtheta + 0.5) / r
    i_a = np.linspace(0.5, -0.3, n)
    return np.concatenate((theta, dtheta, theta_m, dtheta_m, i_a))


def random_state(plant, rng):
    n, r = plant.n, plant.r
    theta = rng.uniform(-np.pi, np.pi, n)
    return np.concatenate((theta, rng.uniform(-3, 3, n), (theta + rng.uniform(-0.2, 0.2, n)) / r,
                           rng.uniform(-3, 3, n) / r, rng.uniform(-2, 2, n)))


# ------------------------------------------------------------ energy
def lossless(params):
    """Ra = B = 0, Km = Kb, no disturbance: eqs. (1)-(3) then conserve Plant.energy."""
    zero = (0.0,) * params.n
    joint = dataclasses.replace(params.joint, Ra=zero, B=zero, Kb=params.joint.Km)
    return dataclasses.replace(params, joint=joint, disturbance=DisturbanceParams())


FAST_ENERGY_INTERVALS = {"arm3": 2_000}
"""1 ms intervals of the fast energy check where not 10 000 (arm3's Pinocchio plant: 2 s; 10 s in the slow test)."""


def test_energy_conserved_without_losses(model_name):
    assert_energy_conserved(model_name, FAST_ENERGY_INTERVALS.get(model_name, 10_000))


@pytest.mark.slow
def test_energy_conserved_without_losses_10s(model_name):
    assert_energy_conserved(model_name, 10_000)


def assert_energy_conserved(model_name, intervals: int):
    plant = Plant(lossless(load_plant(model_name)))
    integ = Integrator(plant)
    x = nontrivial_state(plant)
    u = np.zeros(plant.n)
    E0 = plant.energy(x)
    assert E0 > 0
    worst = 0.0
    for k in range(intervals):                   # of 1 ms
        x = integ.step(x, 1e-3, u)
        if k % 50 == 49:
            worst = max(worst, abs(plant.energy(x) - E0) / E0)
    assert np.all(np.isfinite(x))
    assert worst < 1e-6, f"relative energy drift {worst:.3g}"


def test_energy_rate_is_power_balance(model_name):
    # dE/dt = i_a' (u - phi) - Ra i_a^2 - B dtheta_m^2 + (Km - Kb) i_a dtheta_m, with the real
    # (lossy) parameters: ties Plant.energy to Plant.rhs term by term.
    plant = plant_of(model_name)
    rng = np.random.default_rng(11)
    for _ in range(10):
        x = random_state(plant, rng)
        u, phi = rng.uniform(-10, 10, plant.n), rng.uniform(-1, 1, plant.n)
        f = plant.rhs(x, u, phi)
        # E is nearly quadratic: a long central difference is exact to ~1e-8, a short one
        # loses digits to rounding in the large motor-side terms.
        eps = 1e-3 / max(1.0, np.abs(f).max())
        dE = (plant.energy(x + eps * f) - plant.energy(x - eps * f)) / (2 * eps)
        _, _, _, dthm, ia = unpack(x, plant.n)
        terms = (ia * (u - phi), -plant.Ra * ia**2, -plant.B * dthm**2, (plant.Km - plant.Kb) * ia * dthm)
        power = float(np.sum(terms))
        assert dE == pytest.approx(power, abs=1e-6 * np.abs(terms).sum())


# ------------------------------------------------------------ sat / dzn, eq. (4)
def test_sat_dzn_properties():
    u_max = np.array([2.0, 5.0, 0.5])
    rng = np.random.default_rng(0)
    for _ in range(200):
        u = rng.uniform(-10, 10, 3)
        s, d = sat(u, u_max), dzn(u, u_max)
        np.testing.assert_array_equal(s + d, u)                       # eq. (4)
        assert np.all(np.abs(s) <= u_max)
        inside = np.abs(u) <= u_max
        np.testing.assert_array_equal(s[inside], u[inside])
        np.testing.assert_array_equal(d[inside], 0.0)
        np.testing.assert_allclose(d[~inside], u[~inside] - np.sign(u[~inside]) * u_max[~inside])
        np.testing.assert_array_equal(np.sign(d[d != 0]), np.sign(u[d != 0]))   # same sign as u
        np.testing.assert_array_equal(sat(-u, u_max), -s)             # odd
        np.testing.assert_array_equal(sat(s, u_max), s)               # idempotent
    # exactly at the limit: passes unchanged, no dead-zone part
    np.testing.assert_array_equal(sat(u_max, u_max), u_max)
    np.testing.assert_array_equal(dzn(-u_max, u_max), 0.0)
    # monotone non-decreasing
    grid = np.linspace(-4, 4, 801)
    assert np.all(np.diff(sat(grid, 2.0)) >= 0)


def test_integrator_applies_saturation(model_name):
    plant = plant_of(model_name)
    integ = Integrator(plant)
    x = nontrivial_state(plant)
    np.testing.assert_array_equal(integ.step(x, 1e-3, 3.0 * plant.u_max), integ.step(x, 1e-3, plant.u_max))
    np.testing.assert_array_equal(integ.step(x, 1e-3, -7.0 * plant.u_max), integ.step(x, 1e-3, -plant.u_max))


# ------------------------------------------------------------ equilibrium
def test_equilibrium_is_rest_point(model_name):
    plant = plant_of(model_name)
    rng = np.random.default_rng(5)
    for theta in [np.zeros(plant.n)] + [rng.uniform(-1.5, 1.5, plant.n) for _ in range(5)]:
        x, u_hold = plant.equilibrium(theta)
        th, dth, thm, dthm, ia = unpack(x, plant.n)
        np.testing.assert_allclose(th, theta)
        np.testing.assert_array_equal(dth, 0.0)
        np.testing.assert_array_equal(dthm, 0.0)
        np.testing.assert_allclose(plant.spring_torque(x), plant.rigid.g(theta), atol=1e-12)
        f = plant.rhs(x, u_hold)
        scale = 1.0 + np.abs(x).max() / 1e-3          # rhs entries are O(state / 1 ms) at most
        np.testing.assert_allclose(f, 0.0, atol=1e-12 * scale)
        # and it stays put under the integrator (holding voltage inside the limits)
        if np.all(np.abs(u_hold) <= plant.u_max):
            y = x
            integ = Integrator(plant)
            for _ in range(100):
                y = integ.step(y, 1e-3, u_hold)
            np.testing.assert_allclose(y[:plant.n], theta, atol=1e-9)


# ------------------------------------------------------------ disturbance phi(t), eq. (3)
def test_disturbance_none_and_zero_amplitude():
    for p in (DisturbanceParams(), DisturbanceParams(kind="sinusoid", amplitude=0.0)):
        phi = make_disturbance(p, 3)
        for t in (0.0, 0.37, 12.0):
            np.testing.assert_array_equal(phi(t), np.zeros(3))


def test_disturbance_constant():
    phi = make_disturbance(DisturbanceParams(kind="constant", amplitude=0.7), 2)
    for t in (0.0, 1.3, 100.0):
        np.testing.assert_array_equal(phi(t), [0.7, 0.7])


def test_disturbance_sinusoid():
    phi = make_disturbance(DisturbanceParams(kind="sinusoid", amplitude=1.5, frequency=2.0), 3)
    for t in np.linspace(0, 3, 37):
        np.testing.assert_allclose(phi(t), np.full(3, 1.5 * math.sin(4 * math.pi * t)), atol=1e-15)
    assert phi(0.125)[0] == pytest.approx(1.5)          # quarter period of 2 Hz


def test_disturbance_step():
    phi = make_disturbance(DisturbanceParams(kind="step", amplitude=-2.0, t0=0.5), 2)
    np.testing.assert_array_equal(phi(0.0), [0.0, 0.0])
    np.testing.assert_array_equal(phi(0.4999), [0.0, 0.0])
    np.testing.assert_array_equal(phi(0.5), [-2.0, -2.0])
    np.testing.assert_array_equal(phi(7.0), [-2.0, -2.0])


def test_disturbance_noise_repeatable_with_std_amplitude():
    p = DisturbanceParams(kind="noise", amplitude=0.3, frequency=20.0, seed=7)
    t = np.arange(0.0, 100.0, 1e-3)
    a = np.array([make_disturbance(p, 2)(tk) for tk in t[:2000]])
    b = np.array([make_disturbance(p, 2)(tk) for tk in t[:2000]])
    np.testing.assert_array_equal(a, b)                  # same seed: same signal
    c = np.array([make_disturbance(dataclasses.replace(p, seed=8), 2)(tk) for tk in t[:2000]])
    assert np.abs(a - c).max() > 0.05                    # another seed: another signal
    phi = make_disturbance(p, 2)
    long = np.array([phi(tk) for tk in t])               # 100 s at 1 kHz
    std = long.std(axis=0)
    assert np.all(np.abs(std - 0.3) < 0.1 * 0.3), std
    assert np.all(np.abs(long.mean(axis=0)) < 0.1 * 0.3)
    # band-limited to `frequency`: the derivative's RMS cannot exceed 2 pi f times the RMS
    rate = np.diff(long, axis=0) / 1e-3
    assert np.all(np.sqrt((rate**2).mean(axis=0)) <= 2 * math.pi * 20.0 * std * 1.05)


# ------------------------------------------------------------ measurement
def test_measurement_ideal_is_identity():
    th, thm = np.array([0.1, -2.0]), np.array([5.0, -100.0])
    mth, mthm = measure(th, thm, MeasurementParams(), k=3)
    np.testing.assert_array_equal(mth, th)
    np.testing.assert_array_equal(mthm, thm)


def test_measurement_quantisation_per_sensor():
    """The link sensor rounds to its quantum, the motor sensor to its own."""
    q, q_m = 1.45e-3, 1.534e-3 / 4
    p = MeasurementParams(quantum=q, quantum_m=q_m)
    rng = np.random.default_rng(2)
    th, thm = rng.uniform(-3, 3, 500), rng.uniform(-50, 50, 500)
    mth, mthm = measure(th, thm, p, k=0)
    for true, meas, step in ((th, mth, q), (thm, mthm, q_m)):
        assert np.all(np.abs(meas - true) <= step / 2 + 1e-12)
        np.testing.assert_allclose(meas / step, np.round(meas / step), atol=1e-9)   # on the grid
    assert np.max(np.abs(mthm - thm)) > q_m / 4        # really quantised, not passed through
    mth0, mthm0 = measure(th, thm, MeasurementParams(quantum=q), k=0)
    np.testing.assert_array_equal(mthm0, thm)          # quantum_m = 0: the motor angle is exact
    np.testing.assert_array_equal(mth0, mth)


def test_shipped_models_give_each_sensor_its_resolution(model_name):
    from fjedr.core.params import load_plant

    m = load_plant(model_name).measurement
    assert (m.quantum > 0) == (m.quantum_m > 0), m   # a model with angle sensors states both steps


def test_measurement_noise_repeatable_per_sample():
    p = MeasurementParams(noise_std=0.01, seed=3)
    th, thm = np.zeros(2), np.ones(2)
    a = measure(th, thm, p, k=17)
    b = measure(th, thm, p, k=17)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    c = measure(th, thm, p, k=18)
    assert not np.array_equal(a[0], c[0])
    d = measure(th, thm, dataclasses.replace(p, seed=4), k=17)
    assert not np.array_equal(a[0], d[0])
    # a later call order does not matter: the sample index alone fixes the noise
    measure(th, thm, p, k=5)
    np.testing.assert_array_equal(measure(th, thm, p, k=17)[0], a[0])
    w = np.array([measure(th, thm, p, k=k)[0] for k in range(4000)])
    assert w.std() == pytest.approx(0.01, rel=0.05)
    assert abs(w.mean()) < 0.01 * 0.1


def test_measurement_noise_then_quantisation():
    p = MeasurementParams(noise_std=0.01, quantum=1e-3, seed=1)
    for k in range(50):
        mth, _ = measure(np.array([0.5]), np.array([0.0]), p, k)
        assert mth[0] / 1e-3 == pytest.approx(round(mth[0] / 1e-3), abs=1e-9)
