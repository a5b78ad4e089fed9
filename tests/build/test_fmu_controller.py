"""Integration tests of the controller FMUs (built by pythonfmu, run by fmpy)."""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmu_fixtures import fmu_dir, loaded, initialization_errors, refused  # noqa: F401

from fjedr.core.controller import FatController
from fjedr.build.fmu_build import controller_defaults

TS = 0.01


def _inputs(k: int, n: int):
    t = k * TS
    j = np.arange(1, n + 1)
    theta = 0.4 * np.sin(1.3 * t + 0.2 * j) + 0.1 * j
    theta_m = theta + 0.05 * np.cos(2.1 * t * j)
    return theta, theta_m


def _run(lf, fmu, k0: int, steps: int, *, n: int = 1, outputs=("u", "e_theta", "eta_hat", "D_hat")):
    """Drive ``fmu`` over samples k0 .. k0+steps-1; rows of the outputs read after each step."""
    ins = lf.refs("theta") + lf.refs("theta_m")
    outs = [r for b in outputs for r in lf.refs(b)]
    rows = []
    for k in range(k0, k0 + steps):
        theta, theta_m = _inputs(k, n)
        fmu.setReal(ins, list(theta) + list(theta_m))
        fmu.doStep(k * TS, TS)
        rows.append(fmu.getReal(outs))
    return np.array(rows)


@pytest.fixture(scope="module")
def c1(fmu_dir):
    return loaded(fmu_dir, "fjedr_controller_n1")


def test_matches_in_process_controller(fmu_dir):
    """Reading u after doStep(t_k) gives the command of FatController.step(t_k, inputs at t_k)."""
    for n in (1, 2, 3):
        lf = loaded(fmu_dir, f"fjedr_controller_n{n}")
        fmu = lf.instance(f"ref{n}")
        rows = _run(lf, fmu, 0, 50, n=n, outputs=("u", "e", "S", "theta_md", "D_hat", "norm_W_eta"))
        fmu.terminate()
        fmu.freeInstance()
        params, _ = controller_defaults(n)
        ctrl = FatController(params, n, TS)
        for k in range(50):
            theta, theta_m = _inputs(k, n)
            u = ctrl.step(k * TS, theta, theta_m)
            d = ctrl.diagnostics()
            expect = np.concatenate([u, d["e"], d["S"], d["theta_md"], np.ravel(d["D_hat"]), [d["norm_W_eta"]]])
            assert rows[k].tolist() == expect.tolist(), k


def test_external_reference_and_measured_velocity(c1):
    params = {"reference.kind": 3, "velocity": 1, "K_D[1]": 150.0, "tau_md": 0.02, "Ts": TS}
    fmu = c1.instance("ext", params=params)
    base, _ = controller_defaults(1)
    fp = dataclasses.replace(base, K_D=(150.0,), tau_md=0.02, velocity="measured",
                             reference=dataclasses.replace(base.reference, kind="external"))
    ctrl = FatController(fp, 1, TS)
    names = ["theta[1]", "theta_m[1]", "dtheta[1]", "theta_d[1]", "dtheta_d[1]", "ddtheta_d[1]"]
    for k in range(40):
        t = k * TS
        vals = [0.2 * math.sin(t), 0.21 * math.sin(t), 0.2 * math.cos(t), 0.5 * t, 0.5, 0.0]
        fmu.setReal([c1.vr[x] for x in names], vals)
        fmu.doStep(t, TS)
        u = ctrl.step(t, [vals[0]], [vals[1]], dtheta=[vals[2]], theta_d=[vals[3]], dtheta_d=[vals[4]],
                      ddtheta_d=[vals[5]])
        assert fmu.getReal([c1.vr["u[1]"], c1.vr["theta_d_used[1]"]]) == [u[0], vals[3]]
    fmu.terminate()
    fmu.freeInstance()


def test_steps_shorter_than_ts_hold_the_command(c1):
    a, b = c1.instance("ts"), c1.instance("half")
    ra = _run(c1, a, 0, 20)
    rows = []
    for k in range(20):
        theta, theta_m = _inputs(k, 1)
        b.setReal(c1.refs("theta") + c1.refs("theta_m"), list(theta) + list(theta_m))
        b.doStep(k * TS, TS / 2)
        first = b.getReal(c1.refs("u"))
        b.doStep(k * TS + TS / 2, TS / 2)  # no sample instant in [t + Ts/2, t + Ts): output held
        assert b.getReal(c1.refs("u")) == first
        rows.append(first[0])
    assert ra[:, 0].tolist() == rows
    for f in (a, b):
        f.terminate()
        f.freeInstance()


def test_fmpy_simulate_with_input_csv(c1, tmp_path):
    from fmpy import simulate_fmu
    from fmpy.util import read_csv

    csv = tmp_path / "in.csv"
    with open(csv, "w") as fh:
        fh.write("time,theta[1],theta_m[1]\n")
        for k in range(101):
            theta, theta_m = _inputs(k, 1)
            fh.write(f"{k * TS!r},{float(theta[0])!r},{float(theta_m[0])!r}\n")
    res = simulate_fmu(str(c1.path), stop_time=1.0, output_interval=TS, input=read_csv(str(csv)),
                       output=["u[1]", "e[1]", "norm_W_eta"])
    assert len(res) == 101 and np.all(np.isfinite(res["u[1]"]))
    # the row at t_k+1 holds the command computed from the CSV row at t_k
    params, _ = controller_defaults(1)
    ctrl = FatController(params, 1, TS)
    expect = [ctrl.step(k * TS, *_inputs(k, 1))[0] for k in range(100)]
    assert res["u[1]"][0] == 0.0
    np.testing.assert_allclose(res["u[1]"][1:], expect, rtol=0, atol=1e-12)

    out = tmp_path / "out.csv"
    proc = subprocess.run([str(Path(sys.executable).with_name("fmpy")), "simulate", str(c1.path), "--input-file",
                           str(csv), "--output-interval", "0.01", "--stop-time", "1", "--output-file", str(out),
                           "--output-variables", "u[1]", "e[1]"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    cli = read_csv(str(out))
    np.testing.assert_allclose(cli["u[1]"][1:], expect, rtol=0, atol=1e-12)


def test_state_get_set_and_serialize_are_bit_identical(c1):
    fmu = c1.instance("state")
    _run(c1, fmu, 0, 30)
    state = fmu.getFMUstate()
    first = _run(c1, fmu, 30, 100)
    fmu.setFMUstate(state)
    again = _run(c1, fmu, 30, 100)
    assert first.tolist() == again.tolist()

    blob = fmu.serializeFMUstate(state)
    head, payload = blob.split(b"\n", 1)
    assert head.startswith(b"FJEDR-FMU-STATE 2 fjedr_controller_n1 ")
    json.loads(payload.decode(), parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    fmu.freeFMUstate(state)
    restored = fmu.deSerializeFMUstate(blob)
    fmu.setFMUstate(restored)
    assert _run(c1, fmu, 30, 100).tolist() == first.tolist()

    other = c1.instance("state2")  # a state restores into another instance of the same FMU
    other.setFMUstate(restored)
    assert _run(c1, other, 30, 100).tolist() == first.tolist()
    fmu.freeFMUstate(restored)
    for f in (fmu, other):
        f.terminate()
        f.freeInstance()


def test_state_carries_parameters(c1):
    fmu = c1.instance("pstate", params={"K_D[1]": 120.0, "alpha[1]": 12.0})
    _run(c1, fmu, 0, 10)
    blob = fmu.serializeFMUstate(fmu.getFMUstate())
    ref = _run(c1, fmu, 10, 50)
    other = c1.instance("pstate_default")  # default gains
    other.setFMUstate(other.deSerializeFMUstate(blob))
    assert other.getReal([c1.vr["K_D[1]"], c1.vr["alpha[1]"]]) == [120.0, 12.0]
    assert _run(c1, other, 10, 50).tolist() == ref.tolist()
    for f in (fmu, other):
        f.terminate()
        f.freeInstance()


def test_two_instances_do_not_interact(c1):
    solo = c1.instance("solo")
    ref = _run(c1, solo, 0, 60)
    a, b = c1.instance("a"), c1.instance("b", params={"K_D[1]": 50.0})
    ins = c1.refs("theta") + c1.refs("theta_m")
    rows = []
    for k in range(60):
        theta, theta_m = _inputs(k, 1)
        a.setReal(ins, list(theta) + list(theta_m))
        b.setReal(ins, [0.9, -0.4])
        b.doStep(k * TS, TS)
        a.doStep(k * TS, TS)
        b.getReal(c1.refs("u"))
        rows.append(a.getReal([r for x in ("u", "e_theta", "eta_hat", "D_hat") for r in c1.refs(x)]))
    assert np.array(rows).tolist() == ref.tolist()
    for f in (solo, a, b):
        f.terminate()
        f.freeInstance()


def test_reset_then_new_initialisation_reproduces_the_first_run(c1):
    fmu = c1.instance("reset", params={"K_D[1]": 80.0})
    first = _run(c1, fmu, 0, 80)
    fmu.terminate()
    fmu.reset()
    assert fmu.getReal([c1.vr["K_D[1]"]]) == [float(c1.var["K_D[1]"].start)]  # back to the start value
    from fmu_fixtures import initialize

    initialize(c1, fmu, {"K_D[1]": 80.0})
    assert _run(c1, fmu, 0, 80).tolist() == first.tolist()
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("name, value", [("theta[1]", float("nan")), ("theta_m[1]", float("inf")),
                                         ("dtheta[1]", float("-inf")), ("ddtheta_d[1]", float("nan"))])
def test_non_finite_input_is_rejected_and_the_fmu_survives(c1, name, value):
    ref_fmu = c1.instance("nanref")
    ref = _run(c1, ref_fmu, 0, 20)
    fmu = c1.instance("nan")
    _run(c1, fmu, 0, 10)
    c1.clear_messages()
    fmu.setReal([c1.vr[name]], [value])
    refused(fmu.doStep, 10 * TS, TS, name="fmi2DoStep")
    msgs = [m for s, m in c1.messages if s == 3]
    assert any(name in m and "not finite" in m for m in msgs), c1.messages
    if name != "theta[1]" and name != "theta_m[1]":
        fmu.setReal([c1.vr[name]], [0.0])
    assert _run(c1, fmu, 10, 10).tolist() == ref[10:].tolist()  # state unchanged by the rejected step
    for f in (ref_fmu, fmu):
        f.terminate()
        f.freeInstance()


@pytest.mark.parametrize("params, names", [
    ({"K_D[1]": -1.0}, ["K_D[1] = -1.0"]),
    ({"Kb_hat[1]": 1e-6}, ["K_D[1]", "Kb_hat[1] = 1e-06", "alpha[1]"]),  # condition (28)
    ({"reference.kind": 9}, ["reference.kind = 9"]),
    ({"Ts": 0.0}, ["Ts = 0.0"]),
    ({"omega": float("nan")}, ["omega = nan"]),
    ({"tau_eta": -0.01}, ["tau_eta = -0.01", "must be >= 0"]),
    ({"tau_lead": -1.0}, ["tau_lead = -1.0", "must be >= 0"]),
    ({"tau_eta": 0.03, "Tm_hat[1]": -0.5}, ["Tm_hat[1] = -0.5", "must be >= 0"]),
    ({"tau_eta": 0.0, "Tm_hat[1]": 0.08}, ["Tm_hat[1] = 0.08", "needs the eta observer (tau_eta > 0)"]),  # default: observer on
])
def test_invalid_parameter_is_reported_by_name(c1, params, names):
    errors = initialization_errors(c1, params, TS)
    assert len(errors) >= 2, c1.messages  # at initialisation and at the step
    assert all(x in errors[0] for x in names), errors[0]


def test_parameter_set_after_initialisation_is_ignored(c1):
    fmu = c1.instance("late")
    c1.clear_messages()
    refused(fmu.setReal, [c1.vr["K_D[1]"]], [1.0], name="fmi2SetReal")
    assert fmu.getReal([c1.vr["K_D[1]"]]) == [float(c1.var["K_D[1]"].start)]
    assert any("K_D[1]" in m and "fixed" in m for s, m in c1.messages if s == 3)
    refused(fmu.setReal, [c1.vr["u[1]"]], [1.0], name="fmi2SetReal")  # an output cannot be set either
    assert any("u[1]" in m for s, m in c1.messages if s == 3)
    refused(fmu.setInteger, [c1.vr["beta"]], [3], name="fmi2SetInteger")  # nor a constant
    assert any("beta" in m for s, m in c1.messages if s == 3)
    fmu.doStep(0.0, TS)
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("n, stem", [(1, "single_link_rig"), (2, "two_link_planar")])
def test_closed_loop_in_the_documented_order_reproduces_sim(fmu_dir, n, stem):
    """plant outputs y_k -> controller.doStep(t_k) -> u_k -> plant.doStep(t_k): exactly fjedr.sim.loop.simulate."""
    from fjedr.core.params import load_plant
    from fjedr.sim.loop import simulate

    cl, pl = loaded(fmu_dir, f"fjedr_controller_n{n}"), loaded(fmu_dir, f"fjedr_plant_{stem}")
    c, p = cl.instance("loop_c"), pl.instance("loop_p")
    steps = 150
    y_refs = pl.refs("theta") + pl.refs("theta_m")
    u_rows, th_rows = [], []
    for k in range(steps):
        y = p.getReal(y_refs)
        c.setReal(cl.refs("theta") + cl.refs("theta_m"), y)
        c.doStep(k * TS, TS)
        u = c.getReal(cl.refs("u"))
        p.setReal(pl.refs("u"), u)
        th_rows.append(p.getReal(pl.refs("theta_true")))
        u_rows.append(u)
        p.doStep(k * TS, TS)
    params, _ = controller_defaults(n)
    res = simulate(load_plant(stem), FatController(params, n, TS), stop_time=steps * TS, ts=TS)
    assert np.array(u_rows).tolist() == res.joint("u", n)[:steps].tolist()
    assert np.array(th_rows).tolist() == res.joint("theta", n)[:steps].tolist()
    assert np.max(np.abs(res.joint("u", n))) > 0.1
    for f in (c, p):
        f.terminate()
        f.freeInstance()


def test_bad_value_references_and_types_do_not_kill_the_instance(c1):
    fmu = c1.instance("vr")
    c1.clear_messages()
    refused(fmu.getReal, [99999], name="fmi2GetReal")
    refused(fmu.setReal, [c1.vr["velocity"]], [1.0], name="fmi2SetReal")  # an Integer variable through fmi2SetReal
    errors = [m for s, m in c1.messages if s == 3]
    assert any("99999" in m for m in errors) and any("SetReal" in m for m in errors), errors
    assert fmu.getInteger([c1.vr["velocity"]]) == [int(c1.var["velocity"].start)]
    _run(c1, fmu, 0, 3)
    fmu.terminate()
    fmu.freeInstance()


def test_eta_observer_closed_loop_and_state_reproduce_sim(fmu_dir):
    """Observer and lead on (tau_eta > 0): the documented loop is simulate() bit for bit, eta_obs included;
    a state taken mid-run (controller state version 2) continues identically."""
    from fjedr.core.params import load_plant
    from fjedr.sim.loop import simulate
    from fjedr.fmi.ssp import fmu_parameter_values
    from observer_preset import observer_params

    plant = load_plant("single_link_rig")
    params = observer_params(plant, TS)
    cl, pl = loaded(fmu_dir, "fjedr_controller_n1"), loaded(fmu_dir, "fjedr_plant_single_link_rig")
    c, p = cl.instance("obs_c", params={"Ts": TS, **fmu_parameter_values(params)}), pl.instance("obs_p")
    y_refs, outs = pl.refs("theta") + pl.refs("theta_m"), cl.refs("u") + cl.refs("eta_obs")

    def loop(k0, k1):
        rows = []
        for k in range(k0, k1):
            c.setReal(cl.refs("theta") + cl.refs("theta_m"), p.getReal(y_refs))
            c.doStep(k * TS, TS)
            rows.append(c.getReal(outs))
            p.setReal(pl.refs("u"), rows[-1][:1])
            p.doStep(k * TS, TS)
        return rows

    rows = loop(0, 100)
    cs, ps = c.getFMUstate(), p.getFMUstate()
    blob = c.serializeFMUstate(cs)
    assert json.loads(blob.split(b"\n", 1)[1])["controller"]["version"] == 2
    rows += loop(100, 200)
    res = simulate(plant, FatController(params, 1, TS), stop_time=200 * TS, ts=TS)
    assert np.array(rows)[:, 0].tolist() == res.columns["u[1]"][:200].tolist()
    assert np.array(rows)[:, 1].tolist() == res.columns["eta_obs[1]"][:200].tolist()
    assert np.max(np.abs(res.columns["eta_obs[1]"])) > 0.1
    c.setFMUstate(c.deSerializeFMUstate(blob))
    p.setFMUstate(ps)
    assert loop(100, 200) == rows[100:]
    for f in (c, p):
        f.terminate()
        f.freeInstance()
