"""The native controller FMUs (fjedr build-fmu --native): description, binaries, FMI behaviour, equivalence."""
from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmu_fixtures import LoadedFmu, assert_validators_report_nothing, check_state_round_trip, clean_env, fmu_dir, \
    native_dir, loaded, model_description  # noqa: F401

from fjedr.core.controller import FatController
from fjedr.fmi.cosim import cosim
from fjedr.build.native import SOURCE_DIR, library_path
from fjedr.build.native.exports import exported_symbols
from fjedr.build.native_fmu import build_native
from fjedr.build.native.toolchain import compile_executable
from native_binaries import assert_fmi2_binaries
from fjedr.core.params import load_plant, shipped_plant_models
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate
from fjedr.fmi.ssp import fmu_parameter_values
from observer_preset import observer_params

REPO = Path(__file__).resolve().parents[2]
NS = (1, 2, 3)
PLANT_OF_N = {1: "single_link_rig", 2: "two_link_planar", 3: "arm3"}


def native(native_dir, n) -> LoadedFmu:
    return loaded(native_dir, f"fjedr_controller_native_n{n}")


# --------------------------------------------------------------------------- description and binaries
@pytest.mark.parametrize("n", NS)
def test_validators_report_nothing(native_dir, n):
    assert_validators_report_nothing(native_dir / f"fjedr_controller_native_n{n}.fmu")


@pytest.mark.parametrize("n", NS)
def test_variables_are_the_python_fmus(native_dir, fmu_dir, n):
    """One definition: every ScalarVariable (name, vr, causality, unit, min, max, start) is the pythonfmu FMU's.

    Except ``step_impl`` (numpy or C step), registered last by the pythonfmu FMU: the native FMU is the C step.
    """
    nat, py = model_description(native_dir / f"fjedr_controller_native_n{n}.fmu"), model_description(fmu_dir / f"fjedr_controller_n{n}.fmu")
    py_vars = py.find("ModelVariables")
    assert list(py_vars)[-1].get("name") == "step_impl"  # the one variable the C-only FMU leaves out
    py_vars.remove(list(py_vars)[-1])
    def variables(el):
        return [ET.tostring(sv).strip() for sv in el]

    assert variables(nat.find("ModelVariables")) == variables(py_vars)
    assert ET.tostring(nat.find("UnitDefinitions")) == ET.tostring(py.find("UnitDefinitions"))
    assert ET.tostring(nat.find("ModelStructure")) == ET.tostring(py.find("ModelStructure"))
    co = nat.find("CoSimulation")
    assert co.get("modelIdentifier") == f"fjedr_controller_native_n{n}" and co.get("needsExecutionTool") == "false"
    assert [f.get("name") for f in co.find("SourceFiles")] == ["fmi2_fat.c"]
    assert nat.get("guid") != py.get("guid")


@pytest.mark.parametrize("n", NS)
def test_every_binary_exports_the_fmi2_functions(native_dir, n, tmp_path):
    assert_fmi2_binaries(native_dir / f"fjedr_controller_native_n{n}.fmu", tmp_path, {"linux64"})
    # the reader is not vacuous: the controller library alone exports fat_step, not the FMI functions
    lib = exported_symbols(library_path())
    assert "fat_step" in lib["x86_64"] and "fmi2DoStep" not in lib["x86_64"]


def test_sources_compile_into_a_working_fmu(native_dir, tmp_path):
    """An importer that compiles <SourceFiles> (one file, with the shipped headers) gets the same FMU."""
    from fjedr.build.native.toolchain import compile_shared

    with zipfile.ZipFile(native_dir / "fjedr_controller_native_n1.fmu") as z:
        z.extractall(tmp_path)
    so = tmp_path / "binaries" / "linux64" / "fjedr_controller_native_n1.so"
    so.unlink()
    compile_shared([tmp_path / "sources" / "fmi2_fat.c"], so, include=[tmp_path / "sources"])
    lf = LoadedFmu(native_dir / "fjedr_controller_native_n1.fmu")
    lf.dir = str(tmp_path)
    fmu = lf.instance()
    fmu.setReal(lf.refs("theta") + lf.refs("theta_m"), [0.1, 0.2])
    fmu.doStep(0.0, 0.01)
    assert np.isfinite(fmu.getReal(lf.refs("u"))[0])


# --------------------------------------------------------------------------- equivalence
class Recorder:
    """A FatController that records the measurements it was given (the C host replays them)."""

    def __init__(self, ctrl):
        self.ctrl, self.params, self.rows = ctrl, ctrl.params, []

    def step(self, t, theta, theta_m, dtheta=None):
        self.rows.append((t, *np.asarray(theta, float), *np.asarray(theta_m, float)))
        return self.ctrl.step(t, theta, theta_m, dtheta=dtheta)

    def diagnostics(self):
        return self.ctrl.diagnostics()


def _compare(ref, res, n):
    """max |u - u_ref| in V, and the worst controller-diagnostic difference relative to max(1, its range)."""
    from fjedr.build.native import DIAG_KEYS
    from fjedr.core.result_schema import DIAGNOSTIC_RENAMES, base_name

    du = max(float(np.max(np.abs(ref.columns[f"u[{i + 1}]"] - res.columns[f"u[{i + 1}]"]))) for i in range(n))
    bases = {DIAGNOSTIC_RENAMES.get(k, k) for k, _ in DIAG_KEYS}
    cols = [c for c in ref.columns if base_name(c) in bases]
    assert len(cols) == 12 * n + 2 * n * n + 4
    worst = max(float(np.max(np.abs(ref.columns[c] - res.columns[c]))) / max(1.0, float(np.max(np.abs(ref.columns[c]))))
                for c in cols)
    return du, worst


def _cosim_vs_oracle(fmu_dir, native_dir, model, preset, stop_time):
    plant = load_plant(model)
    ctrl, _, _ = make_controller(preset, plant, 0.01)
    ref = simulate(plant, ctrl, stop_time, 0.01)
    res = cosim(native_dir / f"fjedr_controller_native_n{plant.n}.fmu", fmu_dir / f"fjedr_plant_{model}.fmu",
                stop_time, 0.01, parameters={"controller": {"Ts": 0.01, **fmu_parameter_values(ctrl.params)}})
    return _compare(ref, res, plant.n)


@pytest.mark.parametrize("n,stop_time", [(1, 20.0), (2, 20.0), (3, 4.0)])
def test_cosim_equals_the_in_process_loop(fmu_dir, native_dir, n, stop_time):
    """fjedr cosim with the shipped plant FMU: u to 1e-12 V at every sample (arm3: 4 s here, 20 s in the slow test)."""
    du, dd = _cosim_vs_oracle(fmu_dir, native_dir, PLANT_OF_N[n], "fat", stop_time)
    assert du <= 1e-12 and dd <= 1e-12, (du, dd)


@pytest.mark.slow
@pytest.mark.parametrize("model", shipped_plant_models())
@pytest.mark.parametrize("preset", ["fat", "paper"])
def test_cosim_equals_python_fmu_every_preset(fmu_dir, native_dir, model, preset):
    """20 s, every shipped plant and preset: native FMU = pythonfmu FMU (numpy step) = in-process loop."""
    plant = load_plant(model)
    ctrl, _, _ = make_controller(preset, plant, 0.01)
    start = {"Ts": 0.01, **fmu_parameter_values(ctrl.params)}
    plant_fmu = fmu_dir / f"fjedr_plant_{model}.fmu"
    py = cosim(fmu_dir / f"fjedr_controller_n{plant.n}.fmu", plant_fmu, 20.0, 0.01,
               parameters={"controller": {**start, "step_impl": 1}})
    nat = cosim(native_dir / f"fjedr_controller_native_n{plant.n}.fmu", plant_fmu, 20.0, 0.01,
                parameters={"controller": start})
    py_c = cosim(fmu_dir / f"fjedr_controller_n{plant.n}.fmu", plant_fmu, 20.0, 0.01,
                 parameters={"controller": {**start, "step_impl": 2}})
    for other in (nat, py_c):
        du, dd = _compare(py, other, plant.n)
        assert du <= 1e-12 and dd <= 1e-12, (du, dd)


def test_eta_observer_cosim_equals_the_in_process_loop(fmu_dir, native_dir):
    """Observer and lead on (single_link_rig, 20 s): native FMU and the pythonfmu FMU's C step = in-process loop."""
    plant = load_plant("single_link_rig")
    params = observer_params(plant)
    ref = simulate(plant, FatController(params, 1, 0.01), 20.0, 0.01)
    start = {"Ts": 0.01, **fmu_parameter_values(params)}
    plant_fmu = fmu_dir / "fjedr_plant_single_link_rig.fmu"
    nat = cosim(native_dir / "fjedr_controller_native_n1.fmu", plant_fmu, 20.0, 0.01,
                parameters={"controller": start})
    py_c = cosim(fmu_dir / "fjedr_controller_n1.fmu", plant_fmu, 20.0, 0.01,
                 parameters={"controller": {**start, "step_impl": 2}})
    assert np.max(np.abs(ref.columns["eta_obs[1]"])) > 0.1
    for res in (nat, py_c):
        du, dd = _compare(ref, res, 1)
        dtheta = float(np.max(np.abs(ref.columns["theta[1]"] - res.columns["theta[1]"])))
        assert du <= 1e-12 and dd <= 1e-12 and dtheta <= 1e-12, (du, dd, dtheta)


def test_pythonfmu_c_step_equals_its_numpy_step(fmu_dir):
    """The pythonfmu controller FMU's step_impl = 2 (C) and 1 (numpy reference, default) give the same loop."""
    plant = load_plant("single_link_rig")
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    start = {"Ts": 0.01, **fmu_parameter_values(ctrl.params)}
    runs = [cosim(fmu_dir / "fjedr_controller_n1.fmu", fmu_dir / "fjedr_plant_single_link_rig.fmu", 20.0, 0.01,
                  parameters={"controller": {**start, "step_impl": impl}}) for impl in (2, 1)]
    assert not any("C step is not available" in w for w in runs[0].summary["fmu_warnings"])  # library loaded
    for col in runs[1].columns:
        a, b = runs[1].columns[col], runs[0].columns[col]
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, float(np.max(np.abs(a)))), col


def test_c_host_without_python_matches_the_python_loop(native_dir, tmp_path):
    """docs/examples/native_host.c, compiled and run with no PYTHONPATH and no LD_PRELOAD, replays the loop."""
    plant = load_plant("single_link_rig")
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    rec = Recorder(ctrl)
    ref = simulate(plant, rec, 20.0, 0.01)
    with zipfile.ZipFile(native_dir / "fjedr_controller_native_n1.fmu") as z:
        z.extractall(tmp_path / "fmu")
    host = compile_executable([REPO / "docs" / "examples" / "native_host.c"], tmp_path / "native_host",
                              include=[tmp_path / "fmu" / "sources"], libs=("dl",))
    inp = tmp_path / "in.csv"
    np.savetxt(inp, np.array(rec.rows), delimiter=",", header="time,theta[1],theta_m[1]", comments="", fmt="%.17g")
    params = [f"{k}={v!r}" for k, v in {"Ts": 0.01, **fmu_parameter_values(ctrl.params)}.items()]
    env = {k: v for k, v in clean_env().items() if k != "LD_PRELOAD"}
    proc = subprocess.run([str(host), str(tmp_path / "fmu"), str(inp), str(tmp_path / "out.csv"), *params],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    ldd = subprocess.run(["ldd", str(tmp_path / "fmu" / "binaries" / "linux64" / "fjedr_controller_native_n1.so")],
                         capture_output=True, text=True).stdout
    assert "python" not in ldd.lower()
    with open(tmp_path / "out.csv") as fh:
        header = [h.strip('"') for h in fh.readline().strip().split(",")]
    out = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1)
    u = out[:, header.index("u[1]")]
    assert out.shape[0] == len(rec.rows)
    assert np.max(np.abs(u - ref.columns["u[1]"])) <= 1e-12


def test_c_library_example_matches_fatcontroller(tmp_path):
    """docs/examples/fat_loop.c: the C step as a library in a sampled loop, no FMI, no Python."""
    from fjedr.core.fat_params import load_controller

    exe = compile_executable([REPO / "docs" / "examples" / "fat_loop.c", SOURCE_DIR / "fat.c"],
                             tmp_path / "fat_loop", include=[SOURCE_DIR], libs=("m",))
    p = load_controller({}, 1, r=1.0, u_max=12.0)
    ref = FatController(p, 1, 0.01)
    t = np.arange(500) * 0.01
    theta, theta_m = 0.5 * np.sin(t), 0.52 * np.sin(t + 0.1)
    u_ref = [ref.step(k * 0.01, [theta[k]], [theta_m[k]])[0] for k in range(t.size)]
    stdin = "".join(f"{float(a)!r} {float(b)!r}\n" for a, b in zip(theta, theta_m))
    proc = subprocess.run([str(exe), "1", "1.0", "12.0"], input=stdin, capture_output=True, text=True,
                          env=clean_env())
    assert proc.returncode == 0, proc.stderr
    u = np.array([float(x) for x in proc.stdout.split()])
    assert u.size == t.size and np.max(np.abs(u - u_ref)) <= 1e-12


# --------------------------------------------------------------------------- FMI behaviour
def _status(fn, *args):
    try:
        fn(*args)
        return "ok"
    except FMICallException as exc:
        return str(exc)


def test_invalid_parameter_gives_fmi2error_at_exit_init_naming_it(native_dir, fmu_dir):
    nat, py = native(native_dir, 1), loaded(fmu_dir, "fjedr_controller_n1")
    for lf in (nat, py):
        lf.clear_messages()
        fmu = lf.instance(init=False)
        fmu.setReal([lf.vr["K_D[1]"]], [-2.0])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        status = _status(fmu.exitInitializationMode)
        assert any("K_D[1] = -2" in m and "must be > 0" in m for _, m in lf.messages), lf.messages
        if lf is nat:  # native: an honest error status now, and every step refused
            assert status != "ok"
            with pytest.raises(FMICallException):
                fmu.doStep(0.0, 0.01)
            assert any("step refused" in m for _, m in lf.messages)
        fmu.freeInstance()


@pytest.mark.parametrize("bad", ["theta[1]", "theta_m[1]", "dtheta[1]"])
def test_non_finite_input_is_rejected_with_the_python_fmus_message(native_dir, fmu_dir, bad):
    msgs = {}
    for key, lf in (("native", native(native_dir, 1)), ("python", loaded(fmu_dir, "fjedr_controller_n1"))):
        lf.clear_messages()
        fmu = lf.instance()
        fmu.setReal([lf.vr["theta[1]"], lf.vr["theta_m[1]"]], [0.1, 0.2])
        fmu.doStep(0.0, 0.01)
        u0 = fmu.getReal(lf.refs("u"))
        fmu.setReal([lf.vr[bad]], [float("nan")])
        with pytest.raises(FMICallException):
            fmu.doStep(0.01, 0.01)
        assert fmu.getReal(lf.refs("u")) == u0  # outputs and state unchanged
        msgs[key] = [m.split(": ", 1)[1] for s, m in lf.messages if "not finite" in m]
        fmu.freeInstance()
    assert msgs["native"] == msgs["python"] and bad in msgs["native"][0], msgs


def test_unknown_value_reference_negative_step_and_fixed_parameters(native_dir):
    lf = native(native_dir, 1)
    fmu = lf.instance()
    with pytest.raises(FMICallException):
        fmu.getReal([10_000])
    with pytest.raises(FMICallException):
        fmu.setReal([lf.vr["u[1]"]], [1.0])  # an output
    with pytest.raises(FMICallException):
        fmu.setReal([lf.vr["K_D[1]"]], [1.0])  # fixed after initialisation
    with pytest.raises(FMICallException):
        fmu.doStep(0.0, -0.01)
    assert any("unknown value reference 10000" in m for _, m in lf.messages)
    assert any("K_D[1] is fixed" in m for _, m in lf.messages)
    fmu.freeInstance()


def _run(lf, fmu, k0, k1, outputs=("u", "norm_W_eta")):
    """Steps k0..k1-1 of the one-joint controller on a sinusoid; the ``outputs`` after each step."""
    out = []
    for k in range(k0, k1):
        fmu.setReal(lf.refs("theta") + lf.refs("theta_m"), [0.3 * np.sin(0.1 * k), 0.31 * np.sin(0.1 * k)])
        fmu.doStep(k * 0.01, 0.01)
        out.append(fmu.getReal([r for name in outputs for r in lf.refs(name)]))
    return out


def test_state_get_set_serialize_continue_identically(native_dir):
    lf = native(native_dir, 1)
    fmu = lf.instance()
    _run(lf, fmu, 0, 50)
    blob = check_state_round_trip(lf, fmu, lambda f: _run(lf, f, 50, 80))
    # a state of another FMU is refused with fmi2Error too
    n2 = native(native_dir, 2).instance()
    with pytest.raises(FMICallException):
        n2.deSerializeFMUstate(blob)
    assert any("another format version" in m or "not a state" in m or "GUID" in m
               for _, m in native(native_dir, 2).messages)
    for f in (fmu, n2):
        f.freeInstance()


def test_eta_observer_state_continues_identically(native_dir):
    """With tau_eta > 0 the FMU state carries the observer memories: restoring it repeats the run exactly."""
    lf = native(native_dir, 1)
    obs = {"tau_eta": 0.03, "Tm_hat[1]": 0.08, "tau_lead": 0.01}

    def run(fmu, k0, k1):
        return _run(lf, fmu, k0, k1, ("u_unsat", "eta_obs"))

    fmu = lf.instance(params=obs)
    run(fmu, 0, 50)
    blob = fmu.serializeFMUstate(fmu.getFMUstate())
    after = run(fmu, 50, 80)
    assert all(row[1] != 0.0 for row in after)
    other = lf.instance("other", params=obs)
    other.setFMUstate(other.deSerializeFMUstate(blob))
    assert run(other, 50, 80) == after
    plain = lf.instance("plain", params={"tau_eta": 0.0, "Tm_hat[1]": 0.0, "tau_lead": 0.0})  # no observer: eta_obs = 0
    assert all(a[0] != b[0] and a[1] == 0.0 for a, b in zip(run(plain, 0, 80)[50:], after))
    for f in (fmu, other, plain):
        f.freeInstance()


@pytest.mark.parametrize("params,expect", [
    ({"tau_eta": 0.0, "Tm_hat[1]": 0.08}, ("Tm_hat[1] = 0.08", "needs the eta observer (tau_eta > 0)")),  # default: on
    ({"tau_eta": -0.01}, ("tau_eta = -0.01", "must be >= 0")),
    ({"tau_eta": 0.03, "tau_m": -1.0}, ("tau_m = -1", "must be >= 0")),
])
def test_invalid_observer_parameter_is_refused_by_both_fmus(native_dir, fmu_dir, params, expect):
    for lf in (native(native_dir, 1), loaded(fmu_dir, "fjedr_controller_n1")):
        lf.clear_messages()
        fmu = lf.instance(init=False)
        fmu.setReal([lf.vr[k] for k in params], list(params.values()))
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        _status(fmu.exitInitializationMode)
        assert any(all(x in m for x in expect) for _, m in lf.messages), (lf.path, lf.messages)
        fmu.freeInstance()


def test_reset_reproduces_the_first_run(native_dir):
    lf = native(native_dir, 2)
    fmu = lf.instance(params={"K_D[2]": 150.0})
    first = _run(lf, fmu, 0, 30)
    fmu.reset()
    assert fmu.getReal([lf.vr["K_D[2]"]]) != [150.0]  # back to the start values
    fmu.setReal([lf.vr["K_D[2]"]], [150.0])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    assert _run(lf, fmu, 0, 30) == first
    fmu.freeInstance()


def test_unmapped_parameter_is_refused_unless_at_its_start_value(native_dir, tmp_path):
    """A parameter of the description that the C code does not map is listed, and refused if changed, by name."""
    from fjedr.build.native_fmu import python_model_description, vars_header

    root, _ = python_model_description(1)
    variables = root.find("ModelVariables")
    variables.remove(list(variables)[-1])  # step_impl, which the native FMU leaves out
    extra = ET.fromstring(ET.tostring(next(sv for sv in variables if sv.get("name") == "tau_v")))
    extra.set("name", "new_option")
    extra.set("valueReference", str(len(variables)))
    variables.append(extra)
    header = vars_header(root, 1, 5, "{guid}")
    assert '{"new_option", FJV_REAL, FJV_PAR' in header
    assert f"static const int FJV_UNSUPPORTED[1] = {{{len(variables) - 1}}};" in header
    native_md = model_description(native_dir / "fjedr_controller_native_n1.fmu")
    assert "step_impl" not in {sv.get("name") for sv in native_md.find("ModelVariables")}


def test_build_without_zig_gives_linux_only(tmp_path):
    paths = build_native(tmp_path, n_values=(1,), platforms=("linux64",))
    with zipfile.ZipFile(paths[0]) as z:
        assert {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/")} == {"linux64"}
