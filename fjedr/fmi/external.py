"""Other masters of fjedr's loops, for the independent checks of :func:`fjedr.fmi.cosim.cosim`.

* :func:`run_libcosim` runs a loop's .ssp archive with libcosim (libcosimpy) in this process;
* :func:`build_container` assembles a loop into one container FMU with ``fmucontainer``,
  :func:`run_container` runs it with the plain ``fmpy simulate`` command.

Each result is laid out as :func:`fjedr.fmi.cosim.cosim`'s (rows 0..N, the same columns
and summary), from the samples the other master recorded at t_0 .. t_N+1.
"""
from __future__ import annotations

import math
import shutil
import tempfile
import time as _time
from pathlib import Path
from typing import Mapping

import numpy as np

from ..core.params import PlantParams, load_plant
from ..core.result_schema import result_column
from ..core.safezip import check_archive, extract, read_member
from ..sim.loop import Result
from .cosim import check_order
from .result import controller_settings, finish_result, macro_steps, plant_model_of
from .slave import CosimError, guard_pythonfmu, is_pythonfmu
from .ssp import CONTROLLER, PLANT, SystemStructure, container_description, model_variables, read_ssd

__all__ = ["run_libcosim", "build_container", "run_container"]


def _shifted(role: str, v, md) -> bool:
    """Whether an output read after a master's step ending at t_k+1 belongs to row k.

    The controller's outputs after doStep(t_k) are those computed at t_k; so are
    the plant's outputs that depend directly on its inputs (``u_applied``: the
    voltage held over the step just taken).  The plant's state outputs after the
    step are those of t_k+1.
    """
    if role == CONTROLLER:
        return True
    inputs = {x.name for x in md.modelVariables if x.causality == "input"}
    for unknown in md.outputs:
        if unknown.variable is v:
            return any(d is not None and d.name in inputs for d in (unknown.dependencies or []))
    return False


def _external_result(samples: Mapping[tuple[str, str], np.ndarray], mds: Mapping[str, object], steps: int,
                     step: float, stop_time: float, plant_params: PlantParams | None, info: dict,
                     bindings: Mapping[str, object] | None = None) -> Result:
    """Rows 0..N of a run recorded by another master at t_0 .. t_N+1 (samples[(role, var)], N+2 values).

    ``bindings``: the controller parameters the master set (e.g. the SSD's), over the FMU's start values.
    """
    cols: dict[str, np.ndarray] = {}
    for role in (PLANT, CONTROLLER):
        md = mds[role]
        for v in md.modelVariables:
            name = result_column(role, v.name)
            if (role, v.name) not in samples or name is None:
                continue
            data = np.asarray(samples[(role, v.name)], float)
            cols[name] = data[1:steps + 2] if _shifted(role, v, md) else data[:steps + 1]
    if plant_params is None:
        plant_params = load_plant(plant_model_of(mds[PLANT]))
    res = finish_result(cols, steps, step, stop_time, plant_params, controller_settings(mds[CONTROLLER], bindings))
    res.summary.update(info)
    return res



def _fmus_of_ssp(ssp: Path, system: SystemStructure, workdir: Path) -> dict[str, Path]:
    """Copy each component's FMU out of the (checked) .ssp into ``workdir``; each FMU is checked too."""
    out = {}
    for comp in system.components.values():
        dest = workdir / Path(comp.source).name
        try:
            dest.write_bytes(read_member(ssp, comp.source))
        except KeyError:
            raise CosimError(f"{ssp}: component {comp.name}: no member {comp.source!r} in the archive") from None
        check_archive(dest)
        out[comp.name] = dest
    return out


def run_libcosim(ssp: str | Path, stop_time: float = 20.0, step: float = 0.01,
                 plant_params: PlantParams | None = None) -> Result:
    """Run a loop's .ssp archive with libcosim (libcosimpy), in this process.

    libcosim loads the SSP itself (components, connections, parameter bindings);
    its fixed-step algorithm steps every FMU from t_k to t_k+1 with the inputs it
    got after the previous step, then transfers the connected outputs: a Jacobi
    scheme, so the plant holds u_k-1 over [t_k, t_k+1] (``simulate(delay=1)``).
    The loop is run to t_N+1 so that row N has the controller's u_N.  Returns a
    :class:`fjedr.sim.loop.Result` laid out as :func:`fjedr.fmi.cosim.cosim`'s.
    """
    from fmpy import read_model_description
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    ssp = Path(ssp)
    steps = macro_steps(stop_time, step)
    ns = int(round(step * 1e9))
    if not math.isclose(ns * 1e-9, step, rel_tol=1e-12):
        raise ValueError(f"step = {step} s is not a whole number of nanoseconds (libcosim's time unit)")
    system = read_ssd(ssp)
    workdir = Path(tempfile.mkdtemp(prefix="fjedr_libcosim_"))
    try:
        fmus = _fmus_of_ssp(ssp, system, workdir)
        mds = {role: read_model_description(str(f), validate=False) for role, f in fmus.items()}
        for role, f in fmus.items():
            unzip = extract(f, workdir / role)
            if is_pythonfmu(mds[role], unzip):
                guard_pythonfmu(unzip)  # libcosim instantiates each component once
        log_output_level(CosimLogLevel.ERROR)
        wall0 = _time.perf_counter()
        ex = CosimExecution.from_ssp_file(str(ssp), step_size=ns)
        index = {info.name.decode(): info.index for info in ex.slave_infos()}
        obs = CosimObserver.create_time_series()
        ex.add_observer(obs)
        watched = []
        for role, md in mds.items():
            for v in md.modelVariables:
                if v.causality == "output" and v.type == "Real":
                    obs.start_time_series(index[role], v.valueReference, CosimVariableType.REAL)
                    watched.append((role, v))
        if not ex.step(steps + 1):
            raise CosimError(f"libcosim: {ssp}: step failed: {get_last_error_message()}")
        wall = _time.perf_counter() - wall0
        samples = {}
        for role, v in watched:
            # libcosimpy 0.0.6 drops one sample per step number 0 it returns: read step 0 apart
            _, n0, first = obs.time_series_real_samples(index[role], v.valueReference, 0, 2)
            _, nums, rest = obs.time_series_real_samples(index[role], v.valueReference, 1, steps + 1)
            if list(n0[:1]) != [0] or list(nums) != list(range(1, steps + 2)):
                raise CosimError(f"libcosim: {role}.{v.name}: expected samples of steps 0..{steps + 1}, "
                                 f"got {list(n0[:1]) + list(nums[:3])}...")
            samples[(role, v.name)] = [first[0], *rest]
        del ex
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    ctrl = system.components.get(CONTROLLER)
    return _external_result(samples, mds, steps, step, stop_time, plant_params, {
        "master": "libcosim (libcosimpy, fixed-step algorithm)", "order": "jacobi", "command_delay_samples": 1,
        "system": str(ssp), "wall_time_s": wall}, bindings=ctrl.parameters if ctrl else None)


def build_container(ssd: str | Path, fmu_dir: str | Path, out: str | Path, *, order: str = "jacobi",
                    step: float = 0.01, fmucontainer: str | Path | None = None) -> Path:
    """Assemble the loop of ``ssd`` into one container FMU with ``fmucontainer`` (a subprocess).

    The description handed to fmucontainer is JSON (:func:`fjedr.fmi.ssp.container_description`):
    the SSD's connections as links, its parameter bindings as start values, every
    output of both FMUs exposed as ``plant.<name>`` / ``controller.<name>``.
    ``order="gauss-seidel"`` builds a *sequential* container (controller, then plant:
    no extra delay), ``"jacobi"`` the default parallel one (one-step delay).
    """
    import json
    import subprocess
    import sys

    check_order(order)
    system = read_ssd(ssd)
    fmu_dir, out = Path(fmu_dir).resolve(), Path(out).resolve()
    outputs = []
    for comp in system.components.values():
        fmu = fmu_dir / Path(comp.source).name
        if not fmu.exists():
            raise CosimError(f"{ssd}: component {comp.name} needs {fmu}, which does not exist")
        _, variables = model_variables(fmu)
        outputs += [(comp.name, name, f"{comp.name}.{name}") for name, v in variables.items()
                    if v.causality == "output"]
    desc = container_description(system, sequential=order == "gauss-seidel", step_size=step, outputs=outputs,
                                 name=out.name)
    work = Path(tempfile.mkdtemp(prefix="fjedr_container_"))
    try:
        for comp in system.components.values():
            shutil.copy2(fmu_dir / Path(comp.source).name, work / Path(comp.source).name)
        (work / "loop.json").write_text(json.dumps(desc, indent=2))
        exe = fmucontainer or Path(sys.executable).with_name("fmucontainer")
        proc = subprocess.run([str(exe), "-container", "loop.json", "-fmu-directory", str(work)],
                              capture_output=True, text=True)
        built = work / out.name
        if proc.returncode != 0 or not built.exists():
            raise CosimError(f"fmucontainer failed (exit {proc.returncode}) on {ssd}:\n{proc.stdout}{proc.stderr}")
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def run_container(container_fmu: str | Path, stop_time: float = 20.0, step: float = 0.01,
                  plant_params: PlantParams | None = None, fmpy_cli: str | Path | None = None,
                  order: str | None = None) -> Result:
    """Run a container FMU made by :func:`build_container` with the plain ``fmpy simulate`` command.

    ``fmpy simulate <fmu> --output-interval <step> --stop-time <t_N+1>`` in a
    subprocess; its CSV rows at t_0 .. t_N+1 are laid out as :func:`fjedr.fmi.cosim.cosim`'s result.
    """
    import csv
    import subprocess
    import sys

    from fmpy import read_model_description

    steps = macro_steps(stop_time, step)
    container_fmu = Path(container_fmu)
    work = Path(tempfile.mkdtemp(prefix="fjedr_container_run_"))
    try:
        # the embedded FMUs' model descriptions, to lay the columns out
        mds = {}
        names = [i.filename for i in check_archive(container_fmu)]
        embedded = [n for n in names if n.endswith("/modelDescription.xml") and n.count("/") >= 2]
        for name in embedded:
            path = work / name.replace("/", "_")
            path.write_bytes(read_member(container_fmu, name))
            md = read_model_description(str(path), validate=False)
            role = PLANT if md.modelName.startswith("fjedr_plant_") else CONTROLLER
            mds[role] = md
        if set(mds) != {PLANT, CONTROLLER}:
            raise CosimError(f"{container_fmu}: expected an embedded controller and plant FMU, found {sorted(mds)}")
        csv_path = work / "result.csv"
        exe = fmpy_cli or Path(sys.executable).with_name("fmpy")
        cmd = [str(exe), "simulate", str(container_fmu), "--output-interval", repr(step),
               "--stop-time", repr((steps + 1) * step), "--output-file", str(csv_path)]
        wall0 = _time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = _time.perf_counter() - wall0
        if proc.returncode != 0 or not csv_path.exists():
            raise CosimError(f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{proc.stdout}{proc.stderr}")
        with open(csv_path, newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader)
            data = np.array([[float(x) for x in row] for row in reader])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if data.shape[0] != steps + 2 or not np.allclose(data[:, 0], np.arange(steps + 2) * step, atol=1e-9 * step):
        raise CosimError(f"{container_fmu}: fmpy simulate gave {data.shape[0]} rows, expected {steps + 2} at "
                         f"multiples of {step} s")
    samples = {}
    for j, name in enumerate(header[1:], start=1):
        role, _, var = name.partition(".")
        if role in (PLANT, CONTROLLER):
            samples[(role, var)] = data[:, j]
    return _external_result(samples, mds, steps, step, stop_time, plant_params, {
        "master": "fmucontainer container FMU run by fmpy simulate", "order": order or "see container",
        "command_delay_samples": {"gauss-seidel": 0, "jacobi": 1}.get(order), "system": str(container_fmu),
        "wall_time_s": wall})

