"""Build the foreign test plants into a directory: what a user's exporter would hand to fjedr.

* :func:`build_modelica_rig`: ``modelica_rig_plant.py`` with pythonfmu, then units
  declared in modelDescription.xml as a Modelica tool would (deg, deg/s, A, 1).
* :func:`build_own_names_rig`: the same with fjedr's own port names (no map needed);
* :func:`build_c_rig`: ``c_rig/c_rig.c`` compiled by the system C compiler against the
  FMI 2.0 headers fmpy ships (``fmpy/c-code``), zipped with its hand-written
  ``modelDescription.xml``.
"""
from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

MODELICA_UNITS = {"link.phi": "deg", "link.w": "deg/s", "motor.phi": "deg", "motor.i": "A", "motor.v": "1"}
_UNIT_DEFINITIONS = """<UnitDefinitions>
\t\t<Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
\t\t<Unit name="deg/s"><BaseUnit rad="1" s="-1" factor="0.017453292519943295"/></Unit>
\t\t<Unit name="A"><BaseUnit A="1"/></Unit>
\t\t<Unit name="1"/>
\t</UnitDefinitions>
\t"""


def _declare_units(xml: str) -> str:
    for name, unit in MODELICA_UNITS.items():
        xml, count = re.subn(rf'(<ScalarVariable name="{re.escape(name)}"[^>]*>\s*<Real)', rf'\1 unit="{unit}"', xml)
        assert count == 1, name
    return xml.replace("<LogCategories>", _UNIT_DEFINITIONS + "<LogCategories>", 1)


def _pythonfmu_build(script: Path, out_dir: Path, project_files=()) -> Path:
    """``FmuBuilder.build_FMU`` in a fresh Python, as an exporter runs it.

    Not in the test process: a pythonfmu FMU instantiated there earlier put its resources
    folder, with a pythonfmu copy that has no binaries, first on ``sys.path``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    code = ("import sys; from pythonfmu.builder import FmuBuilder; "
            "print(FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2], project_files=set(sys.argv[3:])))")
    proc = subprocess.run([sys.executable, "-c", code, str(script), str(out_dir), *map(str, project_files)],
                          capture_output=True, text=True, check=True)
    return Path(proc.stdout.strip().splitlines()[-1])


def build_modelica_rig(out_dir: Path) -> Path:
    """The pythonfmu plant with Modelica-style names (no state get/set), in ``out_dir``."""
    fmu = _pythonfmu_build(HERE / "modelica_rig_plant.py", out_dir)
    with zipfile.ZipFile(fmu) as z:
        entries = {i.filename: z.read(i.filename) for i in z.infolist()}
    entries["modelDescription.xml"] = _declare_units(entries["modelDescription.xml"].decode()).encode()
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return fmu


def build_own_names_rig(out_dir: Path) -> Path:
    """The same pythonfmu rig with fjedr's own port names (u[1], theta[1], theta_m[1]), in ``out_dir``."""
    return _pythonfmu_build(HERE / "own_names_plant.py", out_dir, [HERE / "modelica_rig_plant.py"])


def build_c_rig(out_dir: Path) -> Path:
    """The C plant (state get/set, serialisation), compiled with gcc, in ``out_dir``."""
    import fmpy

    out_dir = Path(out_dir)
    work = out_dir / "c_rig_build"
    (work / "binaries" / "linux64").mkdir(parents=True, exist_ok=True)
    so = work / "binaries" / "linux64" / "c_rig.so"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Wno-unused-parameter", f"-I{headers}",
                    str(HERE / "c_rig" / "c_rig.c"), "-o", str(so), "-lm"], check=True, capture_output=True, text=True)
    fmu = out_dir / "c_rig.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(HERE / "c_rig" / "modelDescription.xml", "modelDescription.xml")
        z.write(so, "binaries/linux64/c_rig.so")
        z.write(HERE / "c_rig" / "c_rig.c", "sources/c_rig.c")
    return fmu
