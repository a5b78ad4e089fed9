"""FMI 3.0 native plant FMUs (fjedr.build.native_fmi3): validated by fmpy, array ports, the FMI 2.0 FMU's numbers."""
from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

from fmu_fixtures import native_dir  # noqa: F401
from fjedr.build.native_plant_fmu import native_plant_models
from loops import fat_loop, loop_cases, steps
from native_binaries import assert_fmi3_binaries
from fjedr.core.params import load_plant
from fjedr.core.presets import make_controller
from fjedr.fmi.ssp import bindings_for, fmu_parameter_values

MODELS = native_plant_models()


@pytest.fixture(scope="module")
def fmus(native_dir) -> Path:
    """FMI 3.0 and FMI 2.0 native plants and controllers in one folder (``fjedr build-fmu --native``)."""
    return native_dir


class Fmu3:
    """An initialised FMU3Slave with name -> (value reference, size) of its variables."""

    def __init__(self, path: Path, params: dict | None = None, fmi2_named: dict | None = None):
        from fmpy.fmi3 import FMU3Slave

        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=path.stem)
        self.fmu.instantiate()
        self.fmu.enterInitializationMode(startTime=0.0)
        for name, value in (params or {}).items():
            self.fmu.setFloat64([self.vars[name].valueReference], list(np.atleast_1d(value)))
        self.set_fmi2_named(fmi2_named or {})
        self.fmu.exitInitializationMode()

    def size(self, name: str) -> int:
        v = self.vars[name]
        return int(np.prod([int(d.start) for d in v.dimensions])) if v.dimensions else 1

    def set_fmi2_named(self, values: dict) -> None:
        """Set parameters given by their FMI 2.0 names (``K_D[2]``: element 2 of the array ``K_D``)."""
        for name, value in values.items():
            base, _, idx = name.partition("[")
            v = self.vars[base]
            if v.type == "Float64":
                cur = list(self.fmu.getFloat64([v.valueReference], self.size(base)))
                cur[int(idx.rstrip("]")) - 1 if idx else 0] = float(value)
                self.fmu.setFloat64([v.valueReference], cur)
            elif v.type == "Int32":
                self.fmu.setInt32([v.valueReference], [int(value)])
            else:
                self.fmu.setBoolean([v.valueReference], [bool(value)])

    def get(self, name: str) -> list[float]:
        return list(self.fmu.getFloat64([self.vars[name].valueReference], self.size(name)))

    def set(self, name: str, values) -> None:
        self.fmu.setFloat64([self.vars[name].valueReference], [float(x) for x in np.atleast_1d(values)])


class Fmu2:
    def __init__(self, path: Path, params: dict | None = None):
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=path.stem)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (params or {}).items():
            if isinstance(value, int) and not isinstance(value, bool):
                self.fmu.setInteger([self.vr[name]], [value])
            elif isinstance(value, bool):
                self.fmu.setBoolean([self.vr[name]], [value])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])
        self.fmu.exitInitializationMode()

    def refs(self, base: str) -> list[int]:
        return [self.vr[n] for n in self.vr if n == base or n.startswith(base + "[")]


OUTPUTS = ("theta", "theta_m", "theta_true", "dtheta", "theta_m_true", "dtheta_m", "i_a", "tau_s", "u_applied",
           "energy")


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validates_and_ports_are_arrays(fmus, model):
    from fmpy.validation import validate_fmu

    path = fmus / f"fjedr_plant_native3_{model}.fmu"
    assert validate_fmu(str(path)) == []
    md3, md2 = read_model_description(str(path)), read_model_description(str(fmus / f"fjedr_plant_native_{model}.fmu"))
    assert md3.fmiVersion == "3.0" and md3.coSimulation.canGetAndSetFMUstate
    n = load_plant(model).n
    by3 = {v.name: v for v in md3.modelVariables}
    for name in ("theta", "u", "phi", "joint.K", "x0.theta", "u_applied"):
        assert by3[name].dimensions and int(by3[name].dimensions[0].start) == n, name
    for v in md2.modelVariables:  # every FMI 2.0 scalar is an element of the FMI 3.0 variable of its base name
        base = v.name.split("[")[0]
        assert by3[base].unit == v.unit and by3[base].causality == v.causality, v.name
    assert by3["time"].causality == "independent"


@pytest.mark.parametrize("fmu", [f"fjedr_plant_native3_{m}" for m in MODELS] + ["fjedr_controller_native3_n1",
                                                                                "fjedr_controller_native3_n2"])
def test_every_binary_exports_every_fmi3_function(fmus, fmu, tmp_path):
    assert_fmi3_binaries(fmus / f"{fmu}.fmu", tmp_path, {"x86_64-linux"})


@pytest.mark.parametrize("model", MODELS)
def test_outputs_equal_the_fmi2_fmu_bit_for_bit(fmus, model):
    """Open loop under fmpy for 10 s with an initial angle: every output of the FMI 3.0 FMU is the FMI 2.0 FMU's."""
    n = load_plant(model).n
    f3 = Fmu3(fmus / f"fjedr_plant_native3_{model}.fmu", {"x0.theta": [0.3] * n})
    f2 = Fmu2(fmus / f"fjedr_plant_native_{model}.fmu", {f"x0.theta[{i + 1}]": 0.3 for i in range(n)})
    for k in range(1000):
        u = [9.0 * np.sin(0.7 * k / (i + 1)) for i in range(n)]
        f3.set("u", u)
        f2.fmu.setReal(f2.refs("u"), u)
        f3.fmu.doStep(k * 0.01, 0.01)
        f2.fmu.doStep(k * 0.01, 0.01)
        for name in OUTPUTS:
            assert f3.get(name) == list(f2.fmu.getReal(f2.refs(name))), (k, name)
    assert f3.fmu.getInt32([f3.vars["sample"].valueReference], 1)[0] == 1000


@pytest.mark.parametrize("model,stop_time", loop_cases(MODELS))
def test_loop_with_the_native_controller_equals_the_in_process_loop(fmus, model, stop_time):
    """The FMI 2.0 native controller and the FMI 3.0 native plant, Gauss-Seidel at Ts for 20 s (arm3: 5 s in the
    fast suite): theta within 1e-12."""
    plant = load_plant(model)
    n = plant.n
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    ref = fat_loop(model, stop_time)
    c = Fmu2(fmus / f"fjedr_controller_native_n{n}.fmu", {"Ts": 0.01, **{
        k: v for k, v in fmu_parameter_values(ctrl.params).items()}})
    p = Fmu3(fmus / f"fjedr_plant_native3_{model}.fmu")
    theta = []
    for k in range(steps(stop_time)):
        theta.append(p.get("theta_true"))
        c.fmu.setReal(c.refs("theta") + c.refs("theta_m"), p.get("theta") + p.get("theta_m"))
        c.fmu.doStep(k * 0.01, 0.01)
        p.set("u", c.fmu.getReal(c.refs("u")))
        p.fmu.doStep(k * 0.01, 0.01)
    assert np.max(np.abs(np.array(theta) - ref.joint("theta", n)[:steps(stop_time)])) <= 1e-12


def test_state_serialize_and_errors(fmus):
    f = Fmu3(fmus / "fjedr_plant_native3_two_link_planar.fmu")
    for k in range(30):
        f.set("u", [3.0, -2.0])
        f.fmu.doStep(k * 0.01, 0.01)
    blob = f.fmu.serializeFMUState(f.fmu.getFMUState())
    run = []
    for k in range(30, 60):
        f.fmu.doStep(k * 0.01, 0.01)
        run.append(f.get("theta_true"))
    f.fmu.setFMUState(f.fmu.deserializeFMUState(blob))
    again = []
    for k in range(30, 60):
        f.fmu.doStep(k * 0.01, 0.01)
        again.append(f.get("theta_true"))
    assert again == run
    with pytest.raises(FMICallException):
        f.fmu.getFloat64([f.vars["theta"].valueReference], 1)  # theta has 2 values
    with pytest.raises(FMICallException):
        f.fmu.getFloat64([f.vars["sample"].valueReference], 1)  # an Int32
    f.set("u", [float("nan"), 0.0])
    with pytest.raises(FMICallException):
        f.fmu.doStep(0.6, 0.01)
    bad = bytearray(blob)
    bad[40] ^= 0xFF
    with pytest.raises(FMICallException):
        f.fmu.deserializeFMUState(bytes(bad))


@pytest.mark.parametrize("model,stop_time", loop_cases(MODELS))
def test_fmi3_controller_and_plant_loop_equals_the_fmi2_loop_and_simulate(fmus, model, stop_time):
    """Both FMI 3.0 FMUs under fmpy, Gauss-Seidel at Ts for 20 s (arm3: 5 s in the fast suite): u and theta as with
    the FMI 2.0 native FMUs
    (bit for bit: the same C code) and within 1e-12 of the in-process loop."""
    from fmpy.validation import validate_fmu

    plant = load_plant(model)
    n = plant.n
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    values = {"Ts": 0.01, **fmu_parameter_values(ctrl.params)}
    cpath = fmus / f"fjedr_controller_native3_n{n}.fmu"
    assert validate_fmu(str(cpath)) == []
    bound = bindings_for(fmus / f"fjedr_controller_native_n{n}.fmu", values)
    c3, p3 = Fmu3(cpath, fmi2_named=bound), Fmu3(fmus / f"fjedr_plant_native3_{model}.fmu")
    c2, p2 = Fmu2(fmus / f"fjedr_controller_native_n{n}.fmu", bound), Fmu2(fmus / f"fjedr_plant_native_{model}.fmu")
    th3, u3, th2, u2 = [], [], [], []
    for k in range(steps(stop_time)):
        th3.append(p3.get("theta_true"))
        c3.set("theta", p3.get("theta"))
        c3.set("theta_m", p3.get("theta_m"))
        c3.fmu.doStep(k * 0.01, 0.01)
        u3.append(c3.get("u"))
        p3.set("u", u3[-1])
        p3.fmu.doStep(k * 0.01, 0.01)
        th2.append(list(p2.fmu.getReal(p2.refs("theta_true"))))
        c2.fmu.setReal(c2.refs("theta") + c2.refs("theta_m"), p2.fmu.getReal(p2.refs("theta") + p2.refs("theta_m")))
        c2.fmu.doStep(k * 0.01, 0.01)
        u2.append(list(c2.fmu.getReal(c2.refs("u"))))
        p2.fmu.setReal(p2.refs("u"), u2[-1])
        p2.fmu.doStep(k * 0.01, 0.01)
    assert th3 == th2 and u3 == u2
    ref = fat_loop(model, stop_time)
    assert np.max(np.abs(np.array(th3) - ref.joint("theta", n)[:steps(stop_time)])) <= 1e-12
    assert np.max(np.abs(np.array(u3) - ref.joint("u", n)[:steps(stop_time)])) <= 1e-10
    assert len(c3.get("D_hat")) == n * n and [int(d.start) for d in c3.vars["D_hat"].dimensions] == [n, n]


@pytest.mark.parametrize("model,stop_time", loop_cases(MODELS))
def test_fmi3_c_host_runs_the_loop_with_an_empty_environment(fmus, model, stop_time, tmp_path):
    """tests/chost/fjedr_host3.c (compiled against fmpy's fmi3Functions.h), env = {}: the FMI 3.0 native controller
    and plant for 20 s (arm3: 5 s in the fast suite), exit 0, theta within 1e-12 rad and u within 1e-10 V of
    fjedr simulate."""
    from fjedr.build.native_common import fmi_headers_dir
    from fjedr.build.native.toolchain import compile_executable

    plant = load_plant(model)
    n = plant.n
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    bound = bindings_for(fmus / f"fjedr_controller_native_n{n}.fmu", {"Ts": 0.01, **fmu_parameter_values(ctrl.params)})
    exe = compile_executable([Path(__file__).parents[1] / "chost" / "fjedr_host3.c"], tmp_path / "host3",
                             include=[fmi_headers_dir()], libs=("dl",))
    args, mds = [], {}
    for role, name in (("c", f"fjedr_controller_native3_n{n}"), ("p", f"fjedr_plant_native3_{model}")):
        path = fmus / f"{name}.fmu"
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp_path / name)
        mds[role] = read_model_description(str(path))
        args += [str(tmp_path / name / "binaries" / "x86_64-linux" / f"{name}.so"), mds[role].guid]
    vr = {r: {v.name: v for v in md.modelVariables} for r, md in mds.items()}
    refs = [vr["c"][k].valueReference for k in ("theta", "theta_m", "u")] + \
        [vr["p"][k].valueReference for k in ("theta", "theta_m", "u", "theta_true")]
    params = []
    for name, value in bound.items():
        base, _, idx = name.partition("[")
        v = vr["c"][base]
        if v.type == "Float64":
            size = int(np.prod([int(d.start) for d in v.dimensions])) if v.dimensions else 1
            params.append(f"c:{v.valueReference}:{int(idx.rstrip(']')) - 1 if idx else 0}:{size}={float(value)!r}")
        else:
            params.append(f"{'i' if v.type == 'Int32' else 'b'}:{v.valueReference}={int(value)}")
    k = steps(stop_time)
    proc = subprocess.run([str(exe), *args, str(n), str(k), "0.01", *map(str, refs), *params], capture_output=True,
                          text=True, env={})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "all calls returned fmi3OK" in proc.stderr
    out = np.array([[float(x) for x in line.split(",")] for line in proc.stdout.splitlines()])
    ref = fat_loop(model, stop_time)
    assert out.shape == (k, 1 + 2 * n)
    assert np.max(np.abs(out[:, 1:1 + n] - ref.joint("theta", n)[:k])) <= 1e-12
    assert np.max(np.abs(out[:, 1 + n:] - ref.joint("u", n)[:k])) <= 1e-10
