"""The native plant FMUs (fjedr build-fmu --native): description, binaries, equivalence, FMI behaviour, C host."""
from __future__ import annotations

import dataclasses
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from chost import EXIT_OK, compile_host, run_host
from fmpy.fmi1 import FMICallException
from fmu_fixtures import LoadedFmu, assert_validators_report_nothing, check_state_round_trip, fmu_dir, loaded, \
    native_dir, model_description  # noqa: F401

from fjedr.fmi.cosim import cosim
from fjedr.build.native.engine import simulate_native
from fjedr.build.native_plant_fmu import native_plant_models
from loops import fat_loop, loop_cases, steps
from native_binaries import assert_fmi2_binaries
from fjedr.core.integrate import Integrator
from fjedr.core.params import load_plant
from fjedr.core.plant import Plant
from fjedr.core.presets import make_controller
from fjedr.fmi.ssp import bindings_for, fmu_parameter_values

REPO = Path(__file__).resolve().parents[2]
MODELS = native_plant_models()
TOL_THETA = 1e-12


def test_every_shipped_model_gets_a_native_plant():
    assert set(MODELS) == {"single_link_rig", "quanser_rotflex", "two_link_planar", "arm3"}


@pytest.mark.parametrize("model", MODELS)
def test_validators_report_nothing(native_dir, model):
    assert_validators_report_nothing(native_dir / f"fjedr_plant_native_{model}.fmu")


@pytest.mark.parametrize("model", MODELS)
def test_variables_are_the_python_fmus(native_dir, fmu_dir, model):
    """Every ScalarVariable (name, vr, causality, unit, min, max, start), the units and the structure are the same."""
    nat, py = model_description(native_dir / f"fjedr_plant_native_{model}.fmu"), model_description(fmu_dir / f"fjedr_plant_{model}.fmu")

    def variables(el):
        return [ET.tostring(sv).strip() for sv in el]

    assert variables(nat.find("ModelVariables")) == variables(py.find("ModelVariables"))
    assert ET.tostring(nat.find("UnitDefinitions")) == ET.tostring(py.find("UnitDefinitions"))
    assert ET.tostring(nat.find("ModelStructure")) == ET.tostring(py.find("ModelStructure"))
    assert ET.tostring(nat.find("DefaultExperiment")) == ET.tostring(py.find("DefaultExperiment"))
    co = nat.find("CoSimulation")
    assert co.get("modelIdentifier") == f"fjedr_plant_native_{model}" and co.get("needsExecutionTool") == "false"
    assert [f.get("name") for f in co.find("SourceFiles")] == ["fmi2_plant.c"]
    assert co.get("canGetAndSetFMUstate") == co.get("canSerializeFMUstate") == "true"


@pytest.mark.parametrize("model", MODELS)
def test_every_binary_exports_the_fmi2_functions(native_dir, model, tmp_path):
    fmu = native_dir / f"fjedr_plant_native_{model}.fmu"
    with zipfile.ZipFile(fmu) as z:
        assert {name for name in z.namelist() if name.startswith("sources/")} >= {
            "sources/fmi2_plant.c", "sources/plant.c", "sources/plant.h", "sources/fjp_vars.h",
            "sources/fmi2Functions.h"}
    assert_fmi2_binaries(fmu, tmp_path, {"linux64"})


# --------------------------------------------------------------------------- equivalence
@pytest.mark.parametrize("model,stop_time", loop_cases(MODELS))
def test_cosim_equals_the_python_plant_fmu_over_20s(native_dir, fmu_dir, model, stop_time):
    """Native controller with the native plant vs with the pythonfmu plant, and vs fjedr simulate: 20 s (arm3:
    5 s in the fast suite)."""
    plant = load_plant(model)
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    par = {"controller": {"Ts": 0.01, **fmu_parameter_values(ctrl.params)}}
    c = native_dir / f"fjedr_controller_native_n{plant.n}.fmu"
    nat = cosim(c, native_dir / f"fjedr_plant_native_{model}.fmu", stop_time, 0.01, parameters=par)
    py = cosim(c, fmu_dir / f"fjedr_plant_{model}.fmu", stop_time, 0.01, parameters=par)
    ref = fat_loop(model, stop_time)
    for other in (py, ref):
        assert np.max(np.abs(nat.joint("theta", plant.n) - other.joint("theta", plant.n))) <= TOL_THETA
        assert np.max(np.abs(nat.joint("u", plant.n) - other.joint("u", plant.n))) <= 1e-10
    assert not nat.summary.get("fmu_warnings")


def _drive(lf: LoadedFmu, fmu, steps: int, n: int, t0: int = 0) -> list[list[float]]:
    """Open loop: u[i] = 9 sin(0.7 k / (i + 1)) (beyond u_max in places), phi[1] = 0.3; every Real output per step."""
    outs = [v.valueReference for v in lf.md.modelVariables if v.causality == "output" and v.type == "Real"]
    rows = []
    for k in range(t0, t0 + steps):
        fmu.setReal(lf.refs("u") + [lf.vr["phi[1]"]], [9.0 * np.sin(0.7 * k / (i + 1)) for i in range(n)] + [0.3])
        fmu.doStep(k * 0.01, 0.01)
        rows.append(fmu.getReal(outs) + [float(fmu.getInteger([lf.vr["sample"]])[0])])
    return rows


def _exponential_sensitivity(params, steps: int) -> np.ndarray:
    """How far (per state entry, largest over the run) the Python plant driven as :func:`_drive` moves when the
    update matrix of its interval (e^{hA} and the phi-function terms) is scaled by 1 + 1e-15."""
    n = params.n
    runs = []
    for scale in (1.0, 1.0 + 1e-15):
        integ = Integrator(Plant(params))
        m, stages, Y_new, Y_err = integ.plan(0.01)
        integ._plans[0.01] = (m, stages, Y_new * scale, Y_err)
        x, rows = np.zeros(5 * n), []
        for k in range(steps):
            x = integ.step(x, 0.01, [9.0 * np.sin(0.7 * k / (i + 1)) for i in range(n)], [0.3] + [0.0] * (n - 1))
            rows.append(x)
        runs.append(np.array(rows))
    return np.max(np.abs(runs[1] - runs[0]), axis=0)


@pytest.mark.parametrize("model,stop_time", loop_cases(MODELS, full=10.0))
@pytest.mark.parametrize("params,tol", [({}, 1e-12),
                                        ({"x0.theta[1]": 0.4, "measurement.noise_std": 1e-3,
                                          "disturbance.kind": 5, "disturbance.amplitude": 0.5,
                                          "disturbance.frequency": 2.0}, 1e-12),
                                        ({"joint.K[1]": 3.1}, 1e-10)])
def test_every_output_equals_the_python_plant_fmu(native_dir, fmu_dir, model, stop_time, params, tol):
    """fmpy drives both FMUs open loop for 10 s (arm3: 2.5 s in the fast suite); every output at every step
    (relative to max(1, |value|)).

    With a changed rigid/joint parameter the C code computes the stage matrices itself: the
    tolerance is then the documented 1e-10 (scipy's rounding of the exponential).
    """
    plant = load_plant(model)
    n = plant.n
    runs = [(LoadedFmu(native_dir / f"fjedr_plant_native_{model}.fmu"), params),
            (loaded(fmu_dir, f"fjedr_plant_{model}"), params)]
    if plant.kind == "urdf":  # and the Python FMU with joint.K[1] one unit in the last place up
        K1 = params.get("joint.K[1]", plant.joint.K[0])
        runs.append((runs[1][0], {**params, "joint.K[1]": float(np.nextafter(K1, np.inf))}))
    res = []
    for lf, par in runs:
        fmu = lf.instance(params=par)
        res.append(np.array(_drive(lf, fmu, steps(stop_time), n)))
        fmu.terminate()
        fmu.freeInstance()
    nat, py = res[:2]
    bound = tol * np.maximum(1.0, np.abs(py))
    if plant.kind == "urdf":
        # D, C, g differ from Pinocchio's by rounding, which the motor side amplifies (1 / r, the 264 rad/s
        # mode): the angles within tol; every output within tol or 10x how far one ulp of joint.K[1] moves
        # the Python FMU itself (measured with the defaults, relative to max(1, |value|): dtheta_m[3] 3.0e-12, one
        # ulp 2.7e-11), and with the C plan (a changed parameter) the state within how far the Python plant moves
        # when its update matrix changes by 1e-15 relative (measured: dtheta_m[3] 1.4e-10, that change 8.8e-10)
        outs = [v.name for v in runs[0][0].md.modelVariables if v.causality == "output" and v.type == "Real"]
        angles = [j for j, name in enumerate(outs) if name.startswith(("theta[", "theta_true["))]
        assert np.all(np.abs(nat - py)[:, angles] <= bound[:, angles])
        bound = np.maximum(bound, 10.0 * np.max(np.abs(res[2] - py), axis=0))
        if "joint.K[1]" in params:
            q = dataclasses.replace(plant, joint=dataclasses.replace(
                plant.joint, K=(params["joint.K[1]"],) + tuple(plant.joint.K[1:])))
            state = slice(2 * n, 7 * n)  # theta_true, dtheta, theta_m_true, dtheta_m, i_a: the state x
            bound[:, state] = np.maximum(bound[:, state], _exponential_sensitivity(q, steps(stop_time)))
    assert np.all(np.abs(nat - py) <= bound)
    assert np.max(np.abs(py[:, 0])) > 0.05  # the plant moves


def test_state_get_set_serialize_continue_identically(native_dir):
    lf = LoadedFmu(native_dir / "fjedr_plant_native_two_link_planar.fmu")
    fmu = lf.instance()
    _drive(lf, fmu, 50, 2)
    check_state_round_trip(lf, fmu, lambda f: _drive(lf, f, 30, 2, 50))
    fmu.freeInstance()


def test_invalid_input_parameter_and_step_give_fmi2error_naming_them(native_dir):
    lf = LoadedFmu(native_dir / "fjedr_plant_native_single_link_rig.fmu")
    fmu = lf.instance(init=False)
    fmu.setReal([lf.vr["joint.La[1]"]], [-2.5e-3])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        fmu.doStep(0.0, 0.01)
    assert any("joint.La[1] = -0.0025" in m and "must be > 0" in m for _, m in lf.messages), lf.messages
    fmu.freeInstance()
    fmu = lf.instance()
    fmu.setReal([lf.vr["u[1]"]], [float("nan")])
    with pytest.raises(FMICallException):
        fmu.doStep(0.0, 0.01)
    assert any("input u[1] = nan is not finite" in m for _, m in lf.messages)
    fmu.setReal([lf.vr["u[1]"]], [1.0])
    for bad in ((0.0, -0.01), (0.0, 1e9)):
        with pytest.raises(FMICallException):
            fmu.doStep(*bad)
    with pytest.raises(FMICallException):
        fmu.setReal([lf.vr["theta[1]"]], [1.0])  # an output
    with pytest.raises(FMICallException):
        fmu.setReal([lf.vr["joint.K[1]"]], [1.0])  # fixed after initialisation
    fmu.doStep(0.0, 0.01)  # still runs
    assert fmu.getReal([lf.vr["u_applied[1]"]]) == [1.0]
    fmu.setReal([lf.vr["u[1]"]], [99.0])
    assert fmu.getReal([lf.vr["u_applied[1]"]]) == [12.0]  # sat(u), eq. (4), directly from the input
    fmu.freeInstance()


def test_urdf_file_parameter_keeps_its_value_and_refuses_another(native_dir):
    """arm3's tables are compiled in: rigid.urdf reads as the pythonfmu FMU's, another file gives fmi2Error naming both."""
    lf = LoadedFmu(native_dir / "fjedr_plant_native_arm3.fmu")
    fmu = lf.instance(init=False)
    vr = lf.vr["rigid.urdf"]
    assert fmu.getString([vr]) == [b"arm3.urdf"]  # fmpy returns the bytes
    fmu.setString([vr], ["arm3.urdf"])  # the built-in value is accepted
    with pytest.raises(FMICallException):
        fmu.setString([vr], ["other.urdf"])
    assert any("rigid.urdf = 'other.urdf'" in m and "tables of 'arm3.urdf' compiled in" in m for _, m in lf.messages)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 0.01)
    with pytest.raises(FMICallException):
        fmu.setString([vr], ["arm3.urdf"])  # fixed after initialisation
    fmu.freeInstance()


# --------------------------------------------------------------------------- a C host, no Python anywhere
@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return compile_host(tmp_path_factory.mktemp("chost_native"))


@pytest.mark.parametrize("model,stop_time", loop_cases(MODELS))
def test_c_host_runs_native_controller_and_plant_with_an_empty_environment(native_dir, host, tmp_path, model,
                                                                           stop_time):
    """The C host, env = {} (no PYTHONPATH, no library path), 20 runs in one process, 20 s each (arm3: 5 s in the
    fast suite): exit 0 and the
    loop of fjedr simulate (the measured theta within 1e-12 rad, dtheta within 1e-10 of its range, u 1e-10 V),
    and bit for bit the loop of ``fjedr simulate --engine native`` (the same C code, the same stage matrices)."""
    plant = load_plant(model)
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    dirs = []
    for name in (f"fjedr_controller_native_n{plant.n}", f"fjedr_plant_native_{model}"):
        with zipfile.ZipFile(native_dir / f"{name}.fmu") as z:
            z.extractall(tmp_path / name)
        dirs.append(tmp_path / name)
        ldd = subprocess.run(["ldd", str(tmp_path / name / "binaries" / "linux64" / f"{name}.so")],
                             capture_output=True, text=True).stdout
        assert "python" not in ldd.lower(), ldd
    bound = bindings_for(native_dir / f"fjedr_controller_native_n{plant.n}.fmu", fmu_parameter_values(ctrl.params))
    out = tmp_path / "host.csv"
    k = steps(stop_time)
    run = run_host(host, dirs[0], dirs[1], steps=k, h=0.01, out=out, controller_params=bound, runs=20,
                   logging=False, env={})
    assert run.returncode == EXIT_OK, run.stderr[-3000:]
    assert "20 run(s)" in run.stdout and "all calls returned fmi2OK" in run.stdout
    ref = fat_loop(model, stop_time)
    assert np.max(np.abs(run.joint("theta") - ref.joint("theta_meas", plant.n)[:k])) <= TOL_THETA
    dth = ref.joint("dtheta", plant.n)[:k]
    assert np.max(np.abs(run.joint("dtheta") - dth)) <= 1e-10 * max(1.0, float(np.max(np.abs(dth))))
    assert np.max(np.abs(run.joint("u") - ref.joint("u", plant.n)[:k])) <= 1e-10
    nat = simulate_native(plant, make_controller("fat", plant, 0.01)[0], stop_time, 0.01)
    for host_col, col in (("u", "u"), ("theta", "theta_meas"), ("theta_m", "theta_m_meas"), ("dtheta", "dtheta")):
        assert run.joint(host_col).tolist() == nat.joint(col, plant.n)[:k].tolist(), host_col
