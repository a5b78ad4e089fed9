"""Integration tests of the plant FMUs (built by pythonfmu, run by fmpy) against the in-process oracle."""
from __future__ import annotations

import copy

import numpy as np
import pytest
from fmu_fixtures import (fmu_dir, initialize, initialization_errors, loaded, plant_model_names,  # noqa: F401
                          refused)

from fjedr.build.fmu_build import plant_defaults
from fjedr.core.params import MODELS_DIR, plant_from_dict
from fjedr.core.plant import STATE_NAMES, measure, unpack
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate

TS = 0.01
MODELS = plant_model_names()
TRUE = {"theta": "theta_true", "dtheta": "dtheta", "theta_m": "theta_m_true", "dtheta_m": "dtheta_m", "i_a": "i_a"}


def _params(stem: str, changes: dict | None = None):
    table = copy.deepcopy(plant_defaults(stem))
    for key, value in (changes or {}).items():
        sect, name = key.split(".")
        table[sect][name] = value
    return plant_from_dict(table, file=MODELS_DIR / f"{stem}.toml")


def _sim(params, steps: int):
    ctrl, _, _ = make_controller("baseline", params, TS)
    return simulate(params, ctrl, stop_time=steps * TS, ts=TS)


def _drive(lf, fmu, res, n: int, steps: int, k0: int = 0):
    """Apply the commands of ``res`` to ``fmu``; rows: [true state (5n), measured theta, theta_m, sample]."""
    u_ref = lf.refs("u")
    outs = [r for name in STATE_NAMES for r in lf.refs(TRUE[name])] + lf.refs("theta") + lf.refs("theta_m")
    rows = []
    for k in range(k0, k0 + steps):
        fmu.setReal(u_ref, [res.columns[f"u[{i + 1}]"][k] for i in range(n)])
        fmu.doStep(k * TS, TS)
        rows.append(fmu.getReal(outs) + fmu.getInteger([lf.vr["sample"]]))
    return np.array(rows)


def _expected(res, params, n: int, steps: int, k0: int = 0):
    X = np.column_stack([res.joint(name, n) for name in STATE_NAMES])
    rows = []
    for k in range(k0 + 1, k0 + steps + 1):
        th, _, thm, _, _ = unpack(X[k], n)
        mth, mthm = measure(th, thm, params.measurement, k)
        rows.append(list(X[k]) + list(mth) + list(mthm) + [k])
    return np.array(rows)


@pytest.mark.parametrize("stem", MODELS)
def test_plant_reproduces_in_process_states(fmu_dir, stem):
    """Driven by the voltages of fjedr.sim.loop.simulate, the FMU reproduces its states (<= 1e-12)."""
    lf = loaded(fmu_dir, f"fjedr_plant_{stem}")
    params = _params(stem)
    n, steps = params.n, 150
    res = _sim(params, steps)
    fmu = lf.instance(stem)
    y0 = fmu.getReal(lf.refs("theta_true") + lf.refs("theta"))
    assert y0 == [0.0] * (2 * n)
    got = _drive(lf, fmu, res, n, steps)
    want = _expected(res, params, n, steps)
    np.testing.assert_allclose(got[:, :5 * n], want[:, :5 * n], rtol=0, atol=1e-12)
    assert np.max(np.abs(got[:, :5 * n] - want[:, :5 * n])) <= 1e-12
    np.testing.assert_array_equal(got[:, 5 * n:], want[:, 5 * n:])  # measured angles and sample index
    assert np.ptp(got[:, 0]) > 1e-3  # the run actually moved the plant
    fmu.terminate()
    fmu.freeInstance()


def test_parameters_rebuild_the_plant(fmu_dir):
    stem = "single_link_rig"
    lf = loaded(fmu_dir, f"fjedr_plant_{stem}")
    changes = {"joint.K": [3.5], "rigid.m": 0.5, "measurement.noise_std": 2e-3, "measurement.seed": 7,
               "disturbance.kind": "sinusoid", "disturbance.amplitude": 0.8, "disturbance.frequency": 1.5}
    fmu_values = {"joint.K[1]": 3.5, "rigid.m": 0.5, "measurement.noise_std": 2e-3, "measurement.seed": 7,
                  "disturbance.kind": 3, "disturbance.amplitude": 0.8, "disturbance.frequency": 1.5}
    params = _params(stem, changes)
    res = _sim(params, 120)
    fmu = lf.instance("changed", params=fmu_values)
    got = _drive(lf, fmu, res, 1, 120)
    want = _expected(res, params, 1, 120)
    assert np.max(np.abs(got[:, :5] - want[:, :5])) <= 1e-12
    np.testing.assert_array_equal(got[:, 5:], want[:, 5:])  # noise of sample k, quantised
    assert np.std(got[:, 5] - got[:, 0]) > 1e-3
    fmu.terminate()
    fmu.freeInstance()


def test_initial_state_start_time_and_outputs(fmu_dir):
    lf = loaded(fmu_dir, "fjedr_plant_two_link_planar")
    fmu = lf.instance("x0", params={"x0.theta[1]": 0.3, "x0.i_a[2]": 0.1, "joint.u_max[1]": 5.0}, start=0.5)
    assert fmu.getReal(lf.refs("theta_true")) == [0.3, 0.0]
    assert fmu.getInteger([lf.vr["sample"]]) == [50]
    assert fmu.getReal(lf.refs("i_a")) == [0.0, 0.1]
    assert fmu.getReal([lf.vr["energy"]])[0] > 0
    fmu.setReal(lf.refs("u"), [100.0, -100.0])
    assert fmu.getReal(lf.refs("u_applied")) == [5.0, -24.0]
    fmu.doStep(0.5, TS)
    assert fmu.getInteger([lf.vr["sample"]]) == [51]
    fmu.terminate()
    fmu.freeInstance()


def _run_u(lf, fmu, k0: int, steps: int):
    rows = []
    for k in range(k0, k0 + steps):
        fmu.setReal(lf.refs("u"), [6.0 * np.sin(0.07 * k)])
        fmu.doStep(k * TS, TS)
        rows.append(fmu.getReal(lf.refs("theta_true") + lf.refs("i_a") + lf.refs("theta") + [lf.vr["energy"]]))
    return np.array(rows)


def test_state_get_set_serialize_reset_and_two_instances(fmu_dir):
    lf = loaded(fmu_dir, "fjedr_plant_single_link_rig")
    fmu = lf.instance("s")
    _run_u(lf, fmu, 0, 20)
    state = fmu.getFMUstate()
    first = _run_u(lf, fmu, 20, 100)
    fmu.setFMUstate(state)
    assert _run_u(lf, fmu, 20, 100).tolist() == first.tolist()
    blob = fmu.serializeFMUstate(state)
    fmu.freeFMUstate(state)
    other = lf.instance("s2", params={"joint.K[1]": 9.0})  # other parameters: the state brings its own
    other.setFMUstate(other.deSerializeFMUstate(blob))
    assert other.getReal([lf.vr["joint.K[1]"]]) == [2.0]
    assert _run_u(lf, other, 20, 100).tolist() == first.tolist()

    # two instances stepping interleaved do not interact
    a, b = lf.instance("a"), lf.instance("b", params={"rigid.m": 0.9})
    s_fmu = lf.instance("solo")
    solo = _run_u(lf, s_fmu, 0, 60)
    rows = []
    for k in range(60):
        b.setReal(lf.refs("u"), [-3.0])
        b.doStep(k * TS, TS)
        a.setReal(lf.refs("u"), [6.0 * np.sin(0.07 * k)])
        a.doStep(k * TS, TS)
        rows.append(a.getReal(lf.refs("theta_true") + lf.refs("i_a") + lf.refs("theta") + [lf.vr["energy"]]))
    assert np.array(rows).tolist() == solo.tolist()

    # reset, then a new initialisation reproduces the first run
    a.terminate()
    a.reset()
    initialize(lf, a, {})
    assert _run_u(lf, a, 0, 60).tolist() == solo.tolist()
    for f in (fmu, other, a, b, s_fmu):
        f.terminate()
        f.freeInstance()


@pytest.mark.parametrize("name, value", [("u[1]", float("nan")), ("phi[1]", float("inf"))])
def test_non_finite_input_is_rejected(fmu_dir, name, value):
    lf = loaded(fmu_dir, "fjedr_plant_quanser_rotflex")
    fmu = lf.instance("nan")
    fmu.setReal(lf.refs("u"), [2.0])
    fmu.doStep(0.0, TS)
    before = fmu.getReal(lf.refs("theta_true") + lf.refs("i_a"))
    lf.clear_messages()
    fmu.setReal([lf.vr[name]], [value])
    refused(fmu.doStep, TS, TS, name="fmi2DoStep")
    assert any(name in m and "not finite" in m for s, m in lf.messages if s == 3), lf.messages
    assert fmu.getReal(lf.refs("theta_true") + lf.refs("i_a")) == before
    fmu.setReal([lf.vr[name]], [0.0])
    fmu.doStep(TS, TS)  # usable again
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("stem, params, names", [
    ("single_link_rig", {"joint.K[1]": -1.0}, ["joint.K[1] = -1.0"]),
    ("two_link_planar", {"rigid.l1": 0.0}, ["rigid.l1 = 0.0"]),
    ("single_link_rig", {"measurement.quantum": float("nan")}, ["measurement.quantum = nan"]),
    ("single_link_rig", {"disturbance.kind": 0}, ["disturbance.kind = 0"]),
    ("two_link_planar", {"x0.dtheta[2]": float("inf")}, ["x0.dtheta[2] = inf"]),
    ("arm3", {"rigid.urdf": "missing.urdf"}, ["rigid.urdf", "missing.urdf"]),
])
def test_invalid_parameter_is_reported_by_name(fmu_dir, stem, params, names):
    lf = loaded(fmu_dir, f"fjedr_plant_{stem}")
    errors = initialization_errors(lf, params, TS)
    assert errors and all(x in errors[0] for x in names), lf.messages


def test_foreign_or_damaged_state_is_refused_without_harm(fmu_dir):
    lf = loaded(fmu_dir, "fjedr_plant_single_link_rig")
    ctrl = loaded(fmu_dir, "fjedr_controller_n1")
    fmu = lf.instance("foreign")
    c = ctrl.instance("foreign_c")
    before = fmu.getReal(lf.refs("theta_true"))
    lf.clear_messages()
    for blob in (c.serializeFMUstate(c.getFMUstate()), b"not json"):
        refused(fmu.deSerializeFMUstate, blob, name="fmi2DeSerializeFMUstate")
    errors = [m for s, m in lf.messages if s == 3]
    assert any("belongs to FMU fjedr_controller_n1" in m for m in errors), errors
    assert any("no 'FJEDR-FMU-STATE' header" in m for m in errors), errors
    assert fmu.getReal(lf.refs("theta_true")) == before
    fmu.doStep(0.0, TS)
    for f in (fmu, c):
        f.terminate()
        f.freeInstance()
