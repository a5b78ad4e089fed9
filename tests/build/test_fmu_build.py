"""Integration tests of the FMU build: validation, modelDescription quality, bundling, one process."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmu_fixtures import REPO, all_fmu_names, clean_env, fmu_dir  # noqa: F401

from fjedr.build.fmu_build import unit_definition

FMU_NAMES = all_fmu_names()


def _md(fmu_dir: Path, name: str) -> ET.Element:
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def test_build_makes_every_fmu(fmu_dir):
    built = sorted(p.stem for p in fmu_dir.glob("*.fmu"))
    assert built == sorted(FMU_NAMES)
    assert {f"fjedr_plant_{m}" for m in ("single_link_rig", "quanser_rotflex", "two_link_planar", "arm3")} <= set(built)


@pytest.mark.parametrize("name", FMU_NAMES)
def test_fmpy_validate_reports_nothing(fmu_dir, name):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", FMU_NAMES)
def test_fmutool_check_reports_no_error(fmu_dir, name):
    exe = Path(sys.executable).with_name("fmutool")
    proc = subprocess.run([str(exe), "-input", str(fmu_dir / f"{name}.fmu"), "-check"], capture_output=True,
                          text=True)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "ERROR" not in out and "compliant with FMI-2.0" in out and "No semantic error" in out, out


@pytest.mark.parametrize("name", FMU_NAMES)
def test_model_description_is_complete(fmu_dir, name):
    root = _md(fmu_dir, name)
    assert root.get("modelName") == name
    assert root.get("generationTool").startswith("fjedr ")
    assert root.get("description")
    co = root.find("CoSimulation")
    assert co.get("modelIdentifier") == name
    assert co.get("canGetAndSetFMUstate") == "true" and co.get("canSerializeFMUstate") == "true"
    de = root.find("DefaultExperiment")
    assert (float(de.get("startTime")), float(de.get("stopTime")), float(de.get("stepSize"))) == (0.0, 20.0, 0.01)
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    outputs, n_units = [], 0
    for i, sv in enumerate(root.find("ModelVariables")):
        typ = sv[0]
        assert sv.get("description"), sv.get("name")
        assert sv.get("causality") and sv.get("variability"), sv.get("name")
        if sv.get("causality") == "input":
            assert sv.get("initial") is None  # FMI 2.0: no 'initial' on inputs
        else:
            assert sv.get("initial") == "exact", sv.get("name")
            assert typ.get("start") is not None, sv.get("name")
        if sv.get("causality") == "output":
            outputs.append(str(i + 1))
        if typ.get("unit"):
            n_units += 1
            assert typ.get("unit") in units
    assert n_units > 20
    listed = [u.get("index") for u in root.find("ModelStructure/Outputs")]
    assert listed == outputs
    assert root.find("ModelStructure/InitialUnknowns") is None


def test_bounds_units_and_dependencies(fmu_dir):
    root = _md(fmu_dir, "fjedr_plant_two_link_planar")
    sv = {v.get("name"): v for v in root.find("ModelVariables")}
    assert sv["joint.K[2]"][0].get("unit") == "N.m/rad" and sv["joint.K[2]"][0].get("min") == "0.0"
    assert sv["rigid.m1"][0].get("unit") == "kg"
    assert sv["measurement.seed"][0].tag == "Integer" and sv["measurement.seed"][0].get("min") == "1"
    assert sv["disturbance.kind"][0].get("max") == "5"
    assert sv["joint.K[1]"][0].get("start") == "20.0"
    names = [v.get("name") for v in root.find("ModelVariables")]
    deps = {names[int(u.get("index")) - 1]: u.get("dependencies") for u in root.find("ModelStructure/Outputs")}
    assert deps["u_applied[2]"] == str(names.index("u[2]") + 1)
    assert deps["theta[1]"] == "" and deps["energy"] == ""
    croot = _md(fmu_dir, "fjedr_controller_n2")
    csv = {v.get("name"): v for v in croot.find("ModelVariables")}
    assert csv["Kb_hat[2]"][0].get("unit") == "V.s/rad"
    assert csv["reference.kind"][0].get("min") == "1" and csv["reference.kind"][0].get("max") == "3"
    assert csv["beta"].get("variability") == "constant" and csv["beta"][0].get("start") == "5"
    assert csv["D_hat[1,2]"].get("causality") == "output"
    units = {u.get("name"): u[0].attrib for u in croot.find("UnitDefinitions")}
    assert units["V"] == {"kg": "1", "m": "2", "s": "-3", "A": "-1"}


def test_unit_definition():
    assert unit_definition("N*m/rad") == ("N.m/rad", {"kg": 1, "m": 2, "s": -2, "rad": -1})
    assert unit_definition("kg*m^2") == ("kg.m2", {"kg": 1, "m": 2})
    assert unit_definition("1/s") == ("1/s", {"s": -1})
    assert unit_definition("rad^2/s^4") == ("rad2/s4", {"s": -4, "rad": 2})
    assert unit_definition("ohm") == ("Ohm", {"kg": 1, "m": 2, "s": -3, "A": -2})
    assert unit_definition("V*s/rad")[1] == {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}
    with pytest.raises(ValueError):
        unit_definition("furlong")


@pytest.mark.parametrize("name", FMU_NAMES)
def test_resources_are_self_contained(fmu_dir, name):
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        files = set(z.namelist())
        reqs = z.read("resources/requirements.txt").decode().split()
        module = z.read("resources/slavemodule.txt").decode().strip()
        script = z.read(f"resources/{module}.py").decode()
        build = json.loads(z.read("resources/fjedr/_fmu_build.json"))
    assert module == name
    for f in ("fjedr/__init__.py", "fjedr/core/params.py", "fjedr/core/plant.py", "fjedr/core/integrate.py", "fjedr/core/controller.py",
              "fjedr/fmi/fmu_state.py", "fjedr_fmu_base.py", "models/single_link_rig.toml", "models/arm3.urdf"):
        assert f"resources/{f}" in files, f
    assert f"binaries/linux64/{name}.so" in files
    assert any(r.startswith("numpy") for r in reqs) and any(r.startswith("scipy") for r in reqs)
    assert any(r.startswith("pin") for r in reqs) == (name == "fjedr_plant_arm3")
    assert build["build"] in script
    assert not any("__pycache__" in f for f in files)


def test_scripts_and_classes_are_unique(fmu_dir):
    classes = []
    for name in FMU_NAMES:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            classes += re.findall(r"^class (\w+)\(", z.read(f"resources/{name}.py").decode(), re.M)
    assert len(classes) == len(set(classes)) == len(FMU_NAMES)


def test_all_fmus_in_one_clean_process(fmu_dir, tmp_path):
    """Every FMU together in one process whose only fjedr is the one bundled in the FMUs."""
    script = textwrap.dedent(f"""
        import sys
        from pathlib import Path
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        assert "fjedr" not in sys.modules
        insts, dirs = [], []
        for name in {FMU_NAMES!r} + ["fjedr_controller_n1", "fjedr_plant_single_link_rig"]:
            path = str(Path({str(fmu_dir)!r}) / (name + ".fmu"))
            md = read_model_description(path)
            d = extract(path)
            f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=name, instanceName=name + str(len(insts)))
            f.instantiate()
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            f.exitInitializationMode()
            vr = {{v.name: v.valueReference for v in md.modelVariables}}
            insts.append((f, vr))
            dirs.append(d)
        for k in range(5):
            for f, vr in insts:
                f.doStep(k * 0.01, 0.01)
        vals = [f.getReal([vr["theta_m[1]"]])[0] for f, vr in insts]
        assert all(v == v for v in vals)
        import fjedr, fjedr_fmu_base
        here = Path(fjedr.__file__).resolve()
        assert any(here.is_relative_to(Path(d).resolve()) for d in dirs), here
        print("FJEDR_FROM", here)
        for f, _ in insts:
            f.terminate()
            f.freeInstance()
        print("OK", len(insts))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=str(tmp_path),
                          env=clean_env(), timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"OK {len(FMU_NAMES) + 2}" in proc.stdout


def test_docs_are_generated_and_current(fmu_dir):
    fresh = (fmu_dir / "fmu.md").read_text()
    repo = (REPO / "docs" / "fmu.md").read_text()
    for name in FMU_NAMES:
        assert f"`{name}.fmu`" in fresh
        root = _md(fmu_dir, name)
        for sv in root.find("ModelVariables"):
            base = sv.get("name").split("[")[0]
            assert f"`{base}" in fresh, base
    marker = "## Reference"
    assert fresh.split(marker, 1)[1] == repo.split(marker, 1)[1], \
        "docs/fmu.md is out of date: run `python build_fmu.py`"


def test_build_in_a_process_that_already_runs_an_fmu(fmu_dir, tmp_path):
    """An FMU instantiated in-process imports its bundled pythonfmu; a later build must not use that copy."""
    script = textwrap.dedent(f"""
        import sys, zipfile
        from pathlib import Path
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fjedr.build.fmu_build import build_all
        path = str(Path({str(fmu_dir)!r}) / "fjedr_plant_single_link_rig.fmu")
        md = read_model_description(path)
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="running")
        f.instantiate()
        import pythonfmu
        bundled = Path(pythonfmu.__file__).resolve()
        out = build_all({str(tmp_path / "again")!r}, docs=None, n_values=(1,), models=["single_link_rig"])
        for p in out:
            names = zipfile.ZipFile(p).namelist()
            assert any(n.startswith("binaries/linux64/") for n in names), (p, bundled)
        print("BUNDLED", bundled)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=clean_env())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # the premise: the running FMU really had put its own pythonfmu copy in charge
    assert "resources" in proc.stdout.split("BUNDLED", 1)[1], proc.stdout


# --------------------------------------------------------------------------- GUID: a content hash
def test_guid_is_a_content_hash_of_description_and_resources():
    from fjedr.build.fmu_build import content_guid

    root = ET.fromstring('<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{x}" '
                         'generationDateAndTime="2026-01-01T00:00:00Z"><ModelVariables>'
                         '<ScalarVariable name="a"><Real start="1.0"/></ScalarVariable></ModelVariables>'
                         '</fmiModelDescription>')
    files = {"resources/m.py": b"x = 1\n", "binaries/linux64/m.so": b"\x7fELF1",
             "resources/__pycache__/m.cpython-311.pyc": b"cache"}
    guid = content_guid(root, files)
    assert re.fullmatch(r"\{[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\}", guid)
    same = ET.fromstring(ET.tostring(root))
    same.set("guid", "{other}")
    same.set("generationDateAndTime", "2030-05-05T05:05:05Z")
    assert content_guid(same, dict(files, **{"binaries/linux64/m.so": b"\x7fELF2",
                                               "resources/__pycache__/m.cpython-311.pyc": b"other"})) == guid
    changed = ET.fromstring(ET.tostring(root))
    changed.find("ModelVariables/ScalarVariable/Real").set("start", "2.0")
    assert content_guid(changed, files) != guid
    assert content_guid(root, dict(files, **{"resources/m.py": b"x = 2\n"})) != guid
    assert content_guid(root, dict(files, **{"resources/extra.toml": b""})) != guid


def test_same_sources_build_the_same_guid_and_every_fmu_its_own(fmu_dir, tmp_path):
    from fjedr.build.fmu_build import build_all

    again = build_all(tmp_path / "again", docs=None, n_values=(1,), models=["single_link_rig"])
    for path in again:
        first, second = _md(fmu_dir, path.stem), ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
        assert first.get("guid") == second.get("guid"), path.stem
    guids = [_md(fmu_dir, name).get("guid") for name in FMU_NAMES]
    assert len(set(guids)) == len(guids)


def test_loader_refuses_a_guid_of_another_build(fmu_dir):
    import fmu_fixtures
    from fmpy.fmi2 import FMU2Slave

    lf = fmu_fixtures.loaded(fmu_dir, "fjedr_controller_n1")
    f = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=lf.dir,
                  modelIdentifier="fjedr_controller_n1", instanceName="wrong_guid")
    with pytest.raises(Exception, match="Failed to instantiate"):
        f.instantiate(callbacks=fmu_fixtures._callbacks(), loggingOn=True)
    said = [m for inst, _, m in fmu_fixtures._LOG if inst == "wrong_guid"]
    assert any("GUID {00000000-0000-0000-0000-000000000000} does not match" in m for m in said), said


def test_linux_binary_is_the_native_loader_in_front_of_pythonfmu(fmu_dir):
    for name in FMU_NAMES:
        names = zipfile.ZipFile(fmu_dir / f"{name}.fmu").namelist()
        assert f"binaries/linux64/{name}.so" in names and f"binaries/linux64/{name}_pythonfmu.so" in names
        assert f"binaries/win64/{name}.dll" in names
