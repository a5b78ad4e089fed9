"""Honest FMI status codes: the call where a failure happens returns fmi2Error with a message naming it.

Every failure class is checked twice: from fmpy (a Python host, through
``fmu_fixtures.refused``) and from the C host of tests/chost/ (a non-Python host
that stops at the first non-OK status and exits 3).  None of them returns fmi2OK.
"""
from __future__ import annotations

import gc
import json
import math
import sys

import numpy as np
import pytest
from chost import EXIT_STATUS, compile_host, run_host
from fmu_fixtures import enter_initialization, fmu_dir, loaded, refused  # noqa: F401

from fjedr.fmi import fmu_state

TS = 0.01
C1, C2, P1 = "fjedr_controller_n1", "fjedr_controller_n2", "fjedr_plant_single_link_rig"


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return compile_host(tmp_path_factory.mktemp("chost_status"))


def _errors(lf) -> list[str]:
    return [m for s, m in lf.messages if s == 3]


def _free(*fmus):
    for f in fmus:
        f.terminate()
        f.freeInstance()


# ------------------------------------------------------------------------------------------ from fmpy
@pytest.mark.parametrize("name, params, names", [
    (C1, {"K_D[1]": -1.0}, ["K_D[1] = -1.0"]),
    (C1, {"Ts": 1e-300}, ["Ts = 1e-300"]),
    (P1, {"joint.K[1]": -1.0}, ["joint.K[1] = -1.0"]),
])
def test_parameter_out_of_range_fails_exit_initialization_mode(fmu_dir, name, params, names):
    lf = loaded(fmu_dir, name)
    fmu = lf.instance("status", init=False)
    enter_initialization(lf, fmu, params)
    lf.clear_messages()
    if params.get("Ts") == 1e-300:
        # a sample time this small is valid as a number; the step that would run 1e298 samples is refused
        fmu.exitInitializationMode()
        refused(fmu.doStep, 0.0, 0.01, name="fmi2DoStep")
        assert any("MAX_SAMPLES_PER_STEP" in m and "1e-300" in m for m in _errors(lf)), lf.messages
    else:
        refused(fmu.exitInitializationMode, name="fmi2ExitInitializationMode")
        assert any(all(x in m for x in names) for m in _errors(lf)), lf.messages
        refused(fmu.doStep, 0.0, TS, name="fmi2DoStep")  # and it stays refused
    _free(fmu)


@pytest.mark.parametrize("name, var", [(C1, "theta_m[1]"), (P1, "u[1]")])
def test_non_finite_input_fails_the_step_that_uses_it(fmu_dir, name, var):
    lf = loaded(fmu_dir, name)
    fmu = lf.instance("nan")
    fmu.setReal([lf.vr[var]], [math.nan])  # setting it is fine: the step would use it
    lf.clear_messages()
    refused(fmu.doStep, 0.0, TS, name="fmi2DoStep")
    assert any(var in m and "not finite" in m for m in _errors(lf)), lf.messages
    _free(fmu)


def _blob(lf, fmu) -> bytes:
    return fmu.serializeFMUstate(fmu.getFMUstate())


@pytest.mark.parametrize("case, reason", [
    ("random", "no 'FJEDR-FMU-STATE' header"),
    ("truncated", "truncated"),
    ("other FMU", f"belongs to FMU {P1}"),
    ("other n", f"belongs to FMU {C2}"),
])
def test_foreign_state_fails_deserialize(fmu_dir, case, reason):
    lf = loaded(fmu_dir, C1)
    fmu = lf.instance("state")
    own = _blob(lf, fmu)
    other = {"other FMU": P1, "other n": C2}.get(case)
    if other:
        olf = loaded(fmu_dir, other)
        ofmu = olf.instance("other")
        data = _blob(olf, ofmu)
        _free(ofmu)
    elif case == "random":
        data = bytes(np.random.default_rng(0).integers(0, 256, 200, dtype=np.uint8))
    else:
        data = own[:len(own) // 2]
    lf.clear_messages()
    refused(fmu.deSerializeFMUstate, data, name="fmi2DeSerializeFMUstate")
    assert any(reason in m for m in _errors(lf)), lf.messages
    fmu.doStep(0.0, TS)  # the instance is unharmed
    _free(fmu)


def test_refused_state_is_applied_all_or_nothing(fmu_dir):
    """A well-formed state with one wrong-shaped field changes nothing (K_D, sample counter, weights)."""
    lf = loaded(fmu_dir, C1)
    ref, fmu = lf.instance("ref"), lf.instance("victim")
    ins, outs = lf.refs("theta") + lf.refs("theta_m"), lf.refs("u") + lf.refs("norm_W_D")

    def run(f, k0, steps):
        rows = []
        for k in range(k0, k0 + steps):
            f.setReal(ins, [0.1 * math.sin(0.05 * k), 2.0 * math.sin(0.05 * k)])
            f.doStep(k * TS, TS)
            rows.append(f.getReal(outs))
        return rows

    run(ref, 0, 20)
    run(fmu, 0, 20)
    head, payload = _blob(lf, fmu).split(b"\n", 1)
    state = json.loads(payload)
    state["params"]["K_D"] = [999.0]
    state["controller"]["k"] = 12345
    state["controller"]["W"] = [[1.0]]  # wrong shape
    lf.clear_messages()
    bad = fmu.deSerializeFMUstate(fmu_state.to_bytes(state))  # well formed: accepted here
    refused(fmu.setFMUstate, bad, name="fmi2SetFMUstate")
    assert any("cannot restore the FMU state (nothing changed)" in m for m in _errors(lf)), lf.messages
    assert fmu.getReal([lf.vr["K_D[1]"]]) == ref.getReal([lf.vr["K_D[1]"]])
    assert run(fmu, 20, 30) == run(ref, 20, 30)  # same weights, same sample counter
    fmu.freeFMUstate(bad)
    _free(ref, fmu)


@pytest.mark.parametrize("call", ["unknown vr", "set output", "set constant", "set fixed parameter"])
def test_refused_get_and_set_fail(fmu_dir, call):
    lf = loaded(fmu_dir, C1)
    fmu = lf.instance("gs")
    lf.clear_messages()
    if call == "unknown vr":
        refused(fmu.getReal, [987654], name="fmi2GetReal")
        word = "987654"
    elif call == "set output":
        refused(fmu.setReal, [lf.vr["u[1]"]], [1.0], name="fmi2SetReal")
        word = "u[1]"
    elif call == "set constant":
        refused(fmu.setInteger, [lf.vr["n"]], [2], name="fmi2SetInteger")
        word = "variable n"
    else:
        refused(fmu.setReal, [lf.vr["alpha[1]"]], [1.0], name="fmi2SetReal")
        word = "alpha[1]"
    assert any(word in m for m in _errors(lf)), lf.messages
    _free(fmu)


@pytest.mark.parametrize("name", [C1, P1])
@pytest.mark.parametrize("t, dt, reason", [(0.01, -0.01, "must not be negative"), (0.0, 1e9, "MAX_SAMPLES_PER_STEP"),
                                           (0.0, math.nan, "must be finite")])
def test_absurd_communication_steps_fail_at_once(fmu_dir, name, t, dt, reason):
    lf = loaded(fmu_dir, name)
    fmu = lf.instance("step")
    before = fmu.getReal(lf.refs("u" if name == C1 else "theta_true"))
    lf.clear_messages()
    refused(fmu.doStep, t, dt, name="fmi2DoStep")
    assert any(reason in m for m in _errors(lf)), lf.messages
    assert fmu.getReal(lf.refs("u" if name == C1 else "theta_true")) == before
    _free(fmu)


def _slave(instance_name: str):
    """The Python object of the FMU instance ``instance_name`` (fmpy runs it in this interpreter)."""
    found = [o for o in gc.get_objects()
             if type(o).__name__ == "FjedrControllerN1" and getattr(o, "instance_name", None) == instance_name]
    assert len(found) == 1, found
    return found[0]


def test_log_queue_stays_bounded_with_logging_off(fmu_dir):
    """10^4 refused steps with loggingOn = false keep no messages; an undrained queue is capped."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    lf = loaded(fmu_dir, C1)
    fmu = FMU2Slave(guid=lf.md.guid, unzipDirectory=lf.dir, modelIdentifier=C1, instanceName="quiet")
    fmu.instantiate(loggingOn=False)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([lf.vr["theta[1]"]], [math.nan])
    statuses = set()
    for k in range(10_000):
        try:
            fmu.doStep(k * TS, TS)
            statuses.add(0)
        except FMICallException as exc:
            statuses.add(exc.status)
    assert statuses == {3}  # fmi2Error, every time
    slave = _slave("quiet")
    assert len(slave.log_queue) == 0
    LOG_QUEUE_MAX = sys.modules[type(slave).__mro__[2].__module__].LOG_QUEUE_MAX  # fjedr_fmu_base of the FMU

    for _ in range(3 * LOG_QUEUE_MAX):  # a host that never drains the queue
        slave._error("x")
    assert len(slave.log_queue) == LOG_QUEUE_MAX
    assert "more messages dropped" in slave.log_queue[-1].msg
    slave.log_queue.clear()
    fmu.terminate()
    fmu.freeInstance()


# ------------------------------------------------------------------------------------------ from the C host
@pytest.mark.parametrize("scenario, params, plant, message", [
    (None, {"K_D[1]": -1.0}, True, "fmi2ExitInitializationMode returned fmi2Error"),
    (None, {"Ts": 1e-300}, True, "fmi2DoStep returned fmi2Error"),
    ("nan-input:5", {}, True, "fmi2DoStep returned fmi2Error"),
    ("random-state", {}, False, "fmi2DeSerializeFMUstate returned fmi2Error"),
    ("truncated-state", {}, False, "fmi2DeSerializeFMUstate returned fmi2Error"),
    ("foreign-state", {}, True, "fmi2DeSerializeFMUstate returned fmi2Error"),
    ("negative-step", {}, False, "fmi2DoStep(negative step) returned fmi2Error"),
    ("huge-step", {}, False, "fmi2DoStep(0, 1e9) returned fmi2Error"),
    ("unknown-vr", {}, False, "fmi2GetReal(unknown value reference) returned fmi2Error"),
    ("set-output", {}, False, "fmi2SetReal(output u[1]) returned fmi2Error"),
    ("set-fixed-after-init", {}, False, "fmi2SetReal(fixed parameter K_D[1]) returned fmi2Error"),
])
def test_c_host_stops_at_the_failing_call(fmu_dir, host, scenario, params, plant, message):
    c = loaded(fmu_dir, C1).dir
    p = loaded(fmu_dir, P1).dir if plant else None
    run = run_host(host, c, p, steps=10, controller_params=params, scenario=scenario, timeout=120)
    assert run.returncode == EXIT_STATUS, f"exit {run.returncode}\n{run.stderr[-2000:]}"
    assert message in run.stderr, run.stderr[-2000:]
    assert "all calls returned fmi2OK" not in run.stdout


def test_c_host_roundtrip_state_is_accepted(fmu_dir, host):
    """The control case of the state scenarios: the FMU's own state deserialises and applies with fmi2OK."""
    run = run_host(host, loaded(fmu_dir, C1).dir, steps=10, scenario="roundtrip-state")
    assert run.returncode == 0, run.stderr[-2000:]
