"""The C plant (fjedr.build.native.plant_lib) against the Python plant: same A, substeps, steps, loops, noise."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fjedr.core.integrate import Integrator
from fjedr.build.native.plant_lib import NativePlant, rng_raw
from fjedr.core.params import DisturbanceParams, MeasurementParams, ParamError, load_plant, shipped_plant_models
from fjedr.core.plant import Plant, make_disturbance, measure, unpack
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate

CLOSED_FORM = [m for m in shipped_plant_models() if load_plant(m).kind != "urdf"]
TOL_THETA = 1e-12  # rad over 20 s


def presets(model: str):
    out = []
    for spec in ("fat", "fat_priors", "paper"):
        try:
            make_controller(spec, load_plant(model), 0.01)
        except ParamError:
            continue
        out.append(spec)
    return out


def native_loop(params, controller, stop_time=20.0, ts=0.01, python_plan=True):
    """fjedr.sim.simulate's loop (delay 0) with the C plant in place of the Python one: theta per row."""
    plant = NativePlant(params, python_plan=python_plan)
    n = params.n
    x = np.zeros(5 * n)
    steps = int(round(stop_time / ts))
    rows = []
    for k in range(steps + 1):
        t = k * ts
        th_m, thm_m = plant.measure(x, k)
        u = controller.step(t, th_m, thm_m)
        rows.append(np.concatenate((x, u)))
        if k < steps:
            x = plant.step(x, ts, u, plant.disturbance(t))
    return np.array(rows)


@pytest.mark.parametrize("model", CLOSED_FORM)
def test_linear_part_and_substeps_match(model):
    p = load_plant(model)
    integ = Integrator(Plant(p))
    info = NativePlant(p).info()
    assert np.array_equal(info["A"], integ.A)  # same central differences, same arithmetic
    assert info["omega_max"] == pytest.approx(integ.omega_max, rel=1e-12)
    for dt in (1e-4, 1e-3, 0.01, 0.02, 0.1):
        assert NativePlant(p).substeps(dt) == integ.substeps(dt)


@pytest.mark.parametrize("model", CLOSED_FORM)
def test_one_interval_matches_from_random_states(model):
    p = load_plant(model)
    integ, nat = Integrator(Plant(p)), NativePlant(p)
    rng = np.random.default_rng(7)
    n = p.n
    for _ in range(20):
        x = rng.normal(0.0, 1.0, 5 * n)
        u, phi = rng.normal(0.0, 8.0, n), rng.normal(0.0, 1.0, n)
        for dt in (0.001, 0.01):
            a, b = integ.step(x, dt, u, phi), nat.step(x, dt, u, phi)
            assert np.max(np.abs(a - b)) <= 1e-13 * max(1.0, np.max(np.abs(a)))


@pytest.mark.parametrize("model", CLOSED_FORM)
def test_closed_loop_20s_matches_python_plant(model):
    """Every shipped FAT preset of the model, 20 s at Ts = 10 ms: theta within 1e-12 rad, u within 1e-10 V."""
    p = load_plant(model)
    for spec in presets(model):
        ref = simulate(p, make_controller(spec, p, 0.01)[0], stop_time=20.0, ts=0.01)
        rows = native_loop(p, make_controller(spec, p, 0.01)[0])
        th = ref.joint("theta", p.n)
        assert np.max(np.abs(rows[:, :p.n] - th)) <= TOL_THETA, spec
        assert np.max(np.abs(rows[:, 5 * p.n:] - ref.joint("u", p.n))) <= 1e-10, spec


@pytest.mark.parametrize("model", CLOSED_FORM)
def test_closed_loop_with_the_plan_computed_in_c(model):
    """The C code's own stage matrices (extended-precision exponential): within 1e-10 rad of the Python plant.

    The difference is the rounding of scipy's exponential (relative ~3e-15 after its squarings),
    integrated over 2000 intervals; the measured values are in docs/native.md.
    """
    p = load_plant(model)
    ref = simulate(p, make_controller("fat", p, 0.01)[0], stop_time=20.0, ts=0.01)
    rows = native_loop(p, make_controller("fat", p, 0.01)[0], python_plan=False)
    assert np.max(np.abs(rows[:, :p.n] - ref.joint("theta", p.n))) <= 1e-10


def test_closed_loop_with_noise_and_disturbances():
    """Sensor noise and each disturbance kind: the C streams are numpy's, the loop matches to 1e-12 rad."""
    base = load_plant("single_link_rig")
    meas = dataclasses.replace(base.measurement, noise_std=2e-3, seed=11)
    for dist in (DisturbanceParams("constant", 0.5), DisturbanceParams("sinusoid", 0.8, 1.5),
                 DisturbanceParams("step", 1.0, t0=3.0), DisturbanceParams("noise", 0.6, 3.0, seed=5)):
        p = dataclasses.replace(base, measurement=meas, disturbance=dist)
        ref = simulate(p, make_controller("fat", p, 0.01)[0], stop_time=20.0, ts=0.01)
        rows = native_loop(p, make_controller("fat", p, 0.01)[0])
        assert np.max(np.abs(rows[:, 0] - ref.columns["theta[1]"])) <= TOL_THETA, dist.kind


@pytest.mark.parametrize("entropy", [1, 12345, 2**40 + 3, (1, 0), (7, 1999), (2**33, 5)])
def test_generator_is_numpys_bit_for_bit(entropy):
    assert np.array_equal(rng_raw(np.atleast_1d(entropy), 50),
                          np.random.default_rng(entropy).bit_generator.random_raw(50))


def test_normal_variates_match_numpy_to_rounding():
    nat = NativePlant(load_plant("single_link_rig"))
    worst = 0.0
    for k in range(200):
        ref = np.random.default_rng((3, k)).standard_normal(100)
        worst = max(worst, float(np.max(np.abs(nat.normal((3, k), 100) - ref))))
    assert worst <= 1e-13  # tables computed in double: a few ulp, never a different variate


@pytest.mark.parametrize("kind,amp,freq,t0", [("none", 1.0, 1.0, 0.0), ("constant", -0.7, 1.0, 0.0),
                                             ("sinusoid", 1.3, 2.5, 0.0), ("step", 2.0, 1.0, 0.37),
                                             ("noise", 0.9, 3.0, 0.0)])
def test_disturbance_matches(kind, amp, freq, t0):
    p = dataclasses.replace(load_plant("two_link_planar"), disturbance=DisturbanceParams(kind, amp, freq, t0, seed=4))
    phi, nat = make_disturbance(p.disturbance, 2), NativePlant(p)
    for t in np.arange(0.0, 5.0, 0.013):
        assert np.max(np.abs(nat.disturbance(t) - phi(t))) <= 1e-14


def test_measure_energy_spring_torque_match():
    p = dataclasses.replace(load_plant("two_link_planar"), measurement=MeasurementParams(1e-3, 1.5e-3, 2e-3, 9))
    plant, nat = Plant(p), NativePlant(p)
    rng = np.random.default_rng(3)
    for k in range(300):
        x = rng.normal(0.0, 2.0, 10)
        th, _, thm, _, _ = unpack(x, 2)
        a, b = measure(th, thm, p.measurement, k), nat.measure(x, k)
        assert np.max(np.abs(np.concatenate(a) - np.concatenate(b))) <= 1e-15
        assert nat.energy(x) == pytest.approx(plant.energy(x), rel=1e-14, abs=1e-14)
        assert np.max(np.abs(nat.spring_torque(x) - plant.spring_torque(x))) <= 1e-14


def test_errors_name_the_key():
    p = load_plant("single_link_rig")
    bad = dataclasses.replace(p, joint=dataclasses.replace(p.joint, La=(-1.0,)))
    with pytest.raises(ParamError, match=r"joint\.La\[1\] = -1.0: must be > 0"):
        NativePlant(bad)
    nat = NativePlant(p)
    with pytest.raises(ValueError, match="not finite"):
        nat.step(np.zeros(5), 0.01, [np.nan])
    with pytest.raises(ValueError, match="substeps"):
        nat.step(np.zeros(5), 1e9, [0.0])
