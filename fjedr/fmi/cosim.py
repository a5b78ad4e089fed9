"""Fixed-step co-simulation master for a controller FMU and a plant FMU (fmpy ``FMU2Slave``).

The loop's wiring comes from an SSP ``SystemStructure.ssd`` (:mod:`fjedr.fmi.ssp`):
by default the shipped ``models/ssp/<plant model>.ssd``; its parameter bindings are
applied before initialisation, then the ``parameters`` argument on top.

Time grid and macro step
------------------------
N = round(stop_time / step) steps, communication points t_k = k * step (from the
step count, never a running sum), k = 0 .. N.  Every FMU is stepped with
``doStep(t_k, step)``.  Per macro step k:

``order="gauss-seidel"`` (sequential, controller first)::

    y_k = plant outputs at t_k        -> set on the controller
    controller.doStep(t_k)            -> u_k = controller outputs
    u_k                               -> set on the plant
    plant.doStep(t_k)                 (x_k -> x_k+1 with u_k held)

u_k is applied over [t_k, t_k+1]: this is :func:`fjedr.sim.loop.simulate` with
``delay=0``, bit for bit when the FMUs run the same fjedr code.

``order="jacobi"`` (parallel)::

    y_k = plant outputs at t_k, u_k-1 = controller outputs after its step at t_k-1
    y_k -> controller, u_k-1 -> plant (u_-1 = the controller's initial output u = 0)
    controller.doStep(t_k); plant.doStep(t_k)

The plant holds u_k-1 over [t_k, t_k+1]: one sample of extra delay, which is
``simulate(delay=1)``.  This is the timing of libcosim's fixed-step algorithm and of
a non-sequential ``fmucontainer`` container (see docs/cosim.md).

The last point t_N gets a controller step (so that row N holds u_N, as in
``simulate``) but no plant step.  Experiments are set up without a stop time,
because that last controller step ends at t_N + step.

Result rows and columns
-----------------------
Row k holds the plant's outputs at t_k (read after its inputs for step k are set,
so ``u_applied`` = sat of the voltage it holds over [t_k, t_k+1]) and the
controller's outputs after its step at t_k.  Columns are those of
:mod:`fjedr.core.result_schema`, the same as ``simulate``'s: FMU variables are renamed
where the FMU uses another name for the same quantity
(:data:`fjedr.core.result_schema.FMU_RENAMES`): the plant's true ``theta_true[i]``,
``theta_m_true[i]`` become ``theta[i]``, ``theta_m[i]``; its measured ``theta[i]``,
``theta_m[i]`` become ``theta_meas[i]``, ``theta_m_meas[i]``; the controller's
``theta_d_used[i]``, ``dtheta_used[i]`` become ``theta_d[i]``, ``dtheta_est[i]``.
The errors of the summary are taken at the controller's samples (its ``Ts``), also
when the macro step is finer.
"""
from __future__ import annotations

import dataclasses
import math
import shutil
import tempfile
import time as _time
from pathlib import Path
from typing import Mapping

import numpy as np

from ..build.fmu_build import build_all
from ..core.params import PlantParams
from ..core.result_schema import FMU_RENAMES, column_spec, result_column
from ..sim.loop import Result
from .result import (ExposedPlant, controller_settings, finish_result, macro_steps, plant_parameter_values,
                     plant_params_from_fmu)
from .slave import CosimError, Slave
from .ssp import CONTROLLER, PLANT
from .wiring import Wiring, controller_u_max, check_full_scale, exact_output, wire

__all__ = ["cosim", "CosimError", "check_order", "ORDERS", "COLUMN_RENAMES", "DEFAULT_FMU_DIR", "default_fmus"]

ORDERS = ("gauss-seidel", "jacobi")
"""Macro-step orders: sequential (controller then plant) or parallel (one-step delay)."""

DEFAULT_FMU_DIR = Path("build") / "fmu"
"""Where ``fjedr build-fmu`` and ``build_fmu.py`` put the FMUs by default: ``build/fmu/`` of the working directory."""

COLUMN_RENAMES = FMU_RENAMES
"""(component, FMU variable base name) -> result column base name: :data:`fjedr.core.result_schema.FMU_RENAMES`."""


def check_order(order: str) -> None:
    """A ValueError unless ``order`` is one of :data:`ORDERS`."""
    if order not in ORDERS:
        raise ValueError(f"order = {order!r}: must be one of {', '.join(ORDERS)}")


def default_fmus(fmu_dir: str | Path | None = None, build: bool = False) -> tuple[Path, Path]:
    """The paper case's FMUs (controller n1, plant single_link_rig) in ``fmu_dir``; build them if asked and missing."""
    d = Path(fmu_dir) if fmu_dir else DEFAULT_FMU_DIR
    c, p = d / "fjedr_controller_n1.fmu", d / "fjedr_plant_single_link_rig.fmu"
    if build and not (c.exists() and p.exists()):
        print(f"building the FMUs into {d} ...")
        build_all(d)
    return c, p


class _SigintDeferred:
    """While alive, SIGINT sets this flag instead of raising inside whatever runs (an FMU's Python code
    would turn the KeyboardInterrupt into fmi2Error: "FMU failure").  The master checks the flag between
    macro steps and raises KeyboardInterrupt there.  A second SIGINT raises at once.  Only in the main
    thread (signal handlers cannot be set elsewhere); :meth:`restore` puts the previous handler back."""

    def __init__(self):
        import signal
        import threading

        self.hits = 0
        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame):
        self.hits += 1
        if self.hits > 1:
            raise KeyboardInterrupt

    def __bool__(self) -> bool:
        return self.hits > 0

    def restore(self) -> None:
        if self._old is not None:
            import signal

            signal.signal(signal.SIGINT, self._old)
            self._old = None

@dataclasses.dataclass
class _Run:
    """What a co-simulation recorded, read from the FMUs before they were freed."""

    wiring: Wiring
    outputs: dict  # role -> (Real output variables, Integer output variables), in the order of the rows
    rows: dict  # role -> one list of output values per macro step
    sent: list  # per row, the command values set on the plant's inputs (FMU units)
    own_plant: bool  # one of fjedr's plant FMUs (true and measured angles)
    plant_params: object  # PlantParams or ExposedPlant, for the summary
    exposed: dict | None  # a plant without a fjedr parameter file: its parameter values
    controller_settings: dict  # Ts, Kb_hat[i] as run
    warnings: list
    wall: float


def cosim(controller_fmu: str | Path | None = None, plant_fmu: str | Path | None = None, stop_time: float = 20.0,
          step: float = 0.01, order: str = "gauss-seidel", parameters: Mapping | None = None,
          connections=None, plant_params: PlantParams | None = None, port_map=None) -> Result:
    """Co-simulate a controller FMU and a plant FMU with a fixed macro step.

    Parameters
    ----------
    controller_fmu, plant_fmu : path, optional
        The FMUs (default: the paper case in :data:`DEFAULT_FMU_DIR`,
        ``fjedr_controller_n1.fmu`` and ``fjedr_plant_single_link_rig.fmu``).
    stop_time, step : float, s
        Run length and macro step; stop_time must be a whole number of steps.
    order : {"gauss-seidel", "jacobi"}
        Macro-step order (module docstring): gauss-seidel reproduces
        ``simulate(delay=0)``, jacobi ``simulate(delay=1)``.
    parameters : mapping, optional
        Start values set before initialisation, after the SSD's parameter bindings:
        ``{"controller": {"K_D[1]": 2.0}, "plant": {...}}`` or
        ``{"controller.K_D[1]": 2.0}``.
    connections : path of a .ssd / .ssp, :class:`fjedr.fmi.ssp.SystemStructure`, or list of
        ``(start_element, start_connector, end_element, end_connector)``, optional
        Default: the shipped ``models/ssp/<plant model>.ssd`` if it names this
        controller FMU, else the standard loop derived from the model descriptions.
        Element names are ``controller`` and ``plant``.
    plant_params : PlantParams, optional
        For the summary (default: loaded from the plant FMU's model name, u_max read
        back from the FMU; for a plant without a fjedr parameter file, what the FMUs
        expose: n, the controller's u_max and the plant's parameter values).
    port_map : path of a map TOML, :class:`fjedr.fmi.portmap.PortMap` or its table, optional
        How a plant FMU with its own names meets the controller (:mod:`fjedr.fmi.portmap`):
        the connections with their unit conversions, and values set on the plant
        before initialisation.  Without a map, fjedr's own names are connected; a plant
        without them raises a CosimError listing its ports and a map to fill in.
        Exclusive with ``connections``.  Result columns: ``theta[i]`` (and
        ``theta_m[i]``, ``dtheta[i]`` where mapped) in rad / rad/s and ``u_applied[i]``
        (V, the command the plant was sent); the plant's other outputs are not result
        columns (``summary["plant_outputs"]`` names them).

    Returns
    -------
    fjedr.sim.loop.Result
        Rows k = 0..N at t_k = k*step; columns as described in the module docstring;
        ``summary`` = :func:`fjedr.sim.loop.summarize` plus the master's settings and the
        FMUs' warnings.

    Raises
    ------
    CosimError
        An FMU call failed (naming the FMU, the call, the time and the FMU's log),
        or the description does not fit the FMUs.  Both FMUs are terminated and
        freed first.
    """
    check_order(order)
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step = {step!r} s: must be a positive finite number")
    steps = macro_steps(stop_time, step)
    if controller_fmu is None or plant_fmu is None:
        c_def, p_def = default_fmus()
        controller_fmu = controller_fmu or c_def
        plant_fmu = plant_fmu or p_def
    controller_fmu, plant_fmu = Path(controller_fmu), Path(plant_fmu)
    run = _run(controller_fmu, plant_fmu, steps, step, order == "gauss-seidel", parameters, connections,
               plant_params, port_map)
    cols, raw = _columns(run, steps)
    res = finish_result(cols, steps, step, stop_time, run.plant_params, run.controller_settings)
    res.summary.update(_plant_summary(run, cols, raw))
    res.summary.update({
        "master": "fjedr.cosim (fmpy FMU2Slave)",
        "order": order,
        "command_delay_samples": 0 if order == "gauss-seidel" else 1,
        "controller_fmu": str(controller_fmu),
        "plant_fmu": str(plant_fmu),
        "system": run.wiring.label,
        "wall_time_s": run.wall,
        "fmu_warnings": run.warnings[:50],
    })
    return res


def _run(controller_fmu: Path, plant_fmu: Path, steps: int, step: float, sequential: bool, parameters,
         connections, plant_params: PlantParams | None, port_map) -> _Run:
    """Instantiate both FMUs, run the macro steps, read what the summary needs; the FMUs are always freed."""
    workdir = Path(tempfile.mkdtemp(prefix="fjedr_cosim_"))
    slaves: list[Slave] = []
    wall0 = _time.perf_counter()
    interrupted = _SigintDeferred()
    try:
        ct = Slave(CONTROLLER, controller_fmu, workdir)
        slaves.append(ct)
        pl = Slave(PLANT, plant_fmu, workdir)
        slaves.append(pl)
        w = wire(ct, pl, connections, port_map, parameters)
        for s in slaves:
            s.start(w.values[s.role])
        if w.port_map is not None:
            check_full_scale(w.port_map, controller_u_max(ct, w.port_map.n))
        outputs = {s.role: _recorded_outputs(s) for s in slaves}
        rows, sent = _macro_steps(ct, pl, w, outputs, steps, step, sequential, interrupted)
        plant_params, exposed = _summary_plant(ct, pl, w, plant_params)
        settings = _settings_as_run(ct)
        warnings = [f"{s.role}: {m}" for s in slaves for st, m in s.messages if st != "OK"]
    finally:
        interrupted.restore()
        for s in reversed(slaves):
            s.cleanup()
        shutil.rmtree(workdir, ignore_errors=True)
    wall = _time.perf_counter() - wall0
    return _Run(w, outputs, rows, sent, "theta_true[1]" in pl.vars, plant_params, exposed, settings, warnings, wall)


def _recorded_outputs(s: Slave) -> tuple[list, list]:
    """The Real and the Integer outputs of a slave, recorded every macro step."""
    outs = [v for v in s.md.modelVariables if v.causality == "output" and v.type in ("Real", "Integer")]
    return [v for v in outs if v.type == "Real"], [v for v in outs if v.type == "Integer"]


def _read_outputs(s: Slave, outputs: tuple[list, list], t: float) -> list:
    """One row of a slave's recorded outputs at ``t``: the Reals, then the Integers."""
    reals, ints = outputs
    row = s.call("getReal of its outputs", t, s.fmu.getReal, [v.valueReference for v in reals]) if reals else []
    if ints:
        row = list(row) + list(s.call("getInteger of its outputs", t, s.fmu.getInteger,
                                      [v.valueReference for v in ints]))
    return row


def _source_values(link, t: float):
    """The source's current values of a link's connections."""
    return link.src.call("getReal of its outputs", t, link.src.fmu.getReal, link.src_vr) if link.src_vr else []


def _macro_steps(ct: Slave, pl: Slave, w: Wiring, outputs: dict, steps: int, step: float, sequential: bool,
                 interrupted: _SigintDeferred) -> tuple[dict, list]:
    """Macro steps k = 0..N in the given order (module docstring); the rows of both slaves and the commands sent."""
    rows = {CONTROLLER: [], PLANT: []}
    sent = []  # per row, the command values set on the plant's inputs (FMU units)
    for k in range(steps + 1):
        if interrupted:
            raise KeyboardInterrupt  # here, between macro steps, not inside an FMU as an "FMU failure"
        t = k * step
        if sequential:
            w.p2c.transfer(_source_values(w.p2c, t), t)
            ct.call("fmi2DoStep", t, ct.fmu.doStep, t, step)
            sent.append(w.c2p.transfer(_source_values(w.c2p, t), t))
        else:
            y, u_prev = _source_values(w.p2c, t), _source_values(w.c2p, t)
            w.p2c.transfer(y, t)
            sent.append(w.c2p.transfer(u_prev, t))
            ct.call("fmi2DoStep", t, ct.fmu.doStep, t, step)
        # the plant's state at t_k, u_applied of the voltage held over [t_k, t_k+1]; the controller's outputs of t_k
        rows[PLANT].append(_read_outputs(pl, outputs[PLANT], t))
        rows[CONTROLLER].append(_read_outputs(ct, outputs[CONTROLLER], t))
        if k < steps:
            pl.call("fmi2DoStep", t, pl.fmu.doStep, t, step)
    if interrupted:
        raise KeyboardInterrupt
    return rows, sent


def _summary_plant(ct: Slave, pl: Slave, w: Wiring, plant_params: PlantParams | None):
    """The plant for the summary and, for a plant without a fjedr parameter file, its parameter values.

    Given or loaded parameters (u_max read back from the FMU); else what the FMUs expose.
    """
    n_joints = len(w.c2p.dst_vr)
    if plant_params is not None or w.port_map is None:
        plant_params = plant_params_from_fmu(pl, plant_params)
    if plant_params is not None:
        return plant_params, None
    u_max = controller_u_max(ct, n_joints) or (math.inf,) * n_joints
    name = (w.port_map.name if w.port_map is not None else None) or pl.md.modelName
    return ExposedPlant(name, n_joints, u_max), plant_parameter_values(pl)


def _settings_as_run(ct: Slave) -> dict[str, float]:
    """The controller FMU's ``Ts`` and ``Kb_hat[i]`` as run."""
    settings = [n for n in controller_settings(ct.md) if n in ct.vars]
    return dict(zip(settings, ct.call("getReal of Ts, Kb_hat", None, ct.fmu.getReal,
                                      [ct.vars[n].valueReference for n in settings])))


def _in_schema(name: str) -> bool:
    try:
        column_spec(name)
    except KeyError:
        return False
    return True


def _columns(run: _Run, steps: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The result columns of the recorded rows (module docstring), mapped angles and the commands sent included;
    and every plant output by its FMU name."""
    cols, raw = _output_columns(run, steps)
    pm = run.wiring.port_map
    if pm is not None:
        for i, jm in enumerate(pm.joints, start=1):
            for sig, sensor in jm.sensors().items():
                reading = exact_output(sensor.output, raw) if run.own_plant else sensor.output
                cols[f"{sig}[{i}]"] = sensor.to_fjedr(raw[reading])
    U_sent = np.array(run.sent, float).reshape(steps + 1, -1)
    for i in range(len(run.wiring.c2p.dst_vr)):
        if f"u_applied[{i + 1}]" not in cols:  # the voltage the plant was sent (it may clip it further)
            cols[f"u_applied[{i + 1}]"] = (pm.joints[i].command.to_volts(U_sent[:, i]) if pm is not None
                                           else U_sent[:, i])
    return cols, raw


def _output_columns(run: _Run, steps: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Result columns of the slaves' outputs, and every plant output by its FMU name."""
    cols: dict[str, np.ndarray] = {}
    raw: dict[str, np.ndarray] = {}
    for role in (PLANT, CONTROLLER):
        reals, ints = run.outputs[role]
        data = np.array(run.rows[role], float).reshape(steps + 1, -1)
        for j, v in enumerate(reals + ints):
            if role == PLANT:
                raw[v.name] = data[:, j]
            if role == PLANT and not run.own_plant:
                if run.wiring.port_map is None and _in_schema(v.name):  # fjedr's names, exact angles: kept as named
                    cols[v.name] = data[:, j]
                continue
            name = result_column(role, v.name)
            if name is not None:
                cols[name] = data[:, j]
    return cols, raw


def _plant_summary(run: _Run, cols: Mapping[str, np.ndarray], raw: Mapping[str, np.ndarray]) -> dict:
    """What the summary says of a plant without a fjedr parameter file and of a port map."""
    out = {}
    if run.exposed is not None:
        out["plant_parameters"] = run.exposed
        out["plant_model"] = "none: the plant FMU's own model (no fjedr parameter file)"
        out["plant_outputs"] = {"kept": [c for c in raw if c in cols],
                                "not_in_the_result": [c for c in raw if c not in cols]}
    if run.wiring.port_map is not None:
        out["port_map"] = run.wiring.port_map.source
    return out
