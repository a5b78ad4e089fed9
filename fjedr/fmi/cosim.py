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
import itertools
import math
import re
import shutil
import tempfile
import time as _time
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..errors import RunError
from ..core.params import ParamError, PlantParams, load_plant
from .portmap import as_port_map, own_names_map
from ..core.result_schema import FMU_RENAMES, column_spec, ordered, result_column
from ..core.safezip import check_archive, extract, read_member
from ..sim.loop import Result, add_tracking_lyapunov, sample_count, summarize, write_result
from .ssp import CONTROLLER, PLANT, Connection, SystemStructure, loop_system, read_ssd, shipped_ssd, LOOPS
from ..build.fmu_build import build_all
from ..core.argtypes import out_dir, positive_float
from .portmap import describe_ports, template
from .ssp import container_description, model_variables

__all__ = ["cosim", "CosimError", "guard_pythonfmu", "is_pythonfmu", "run_libcosim", "build_container",
           "run_container", "ORDERS", "COLUMN_RENAMES", "DEFAULT_FMU_DIR", "default_fmus",
           "add_arguments", "cmd_cosim"]

ORDERS = ("gauss-seidel", "jacobi")
"""Macro-step orders: sequential (controller then plant) or parallel (one-step delay)."""

DEFAULT_FMU_DIR = Path("build") / "fmu"
"""Where ``fjedr build-fmu`` and ``build_fmu.py`` put the FMUs by default: ``build/fmu/`` of the working directory."""

COLUMN_RENAMES = FMU_RENAMES
"""(component, FMU variable base name) -> result column base name: :data:`fjedr.core.result_schema.FMU_RENAMES`."""

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


class CosimError(RunError, RuntimeError):
    """An FMU failed during the co-simulation: names the FMU, the call, the time and the FMU's message."""


# ------------------------------------------------------------------------------------------------ one FMU
_LOG_SINKS: dict[str, list] = {}
_INSTANCE_COUNTER = itertools.count(1)
_CALLBACKS: list = []


def _callbacks():
    """The fmi2CallbackFunctions of every instance this module creates (made once).

    fmpy's C logger proxy (which formats the variadic message) keeps one Python
    logger per process, so one logger serves all instances and routes each
    message by instance name.
    """
    if not _CALLBACKS:
        from ctypes import byref

        from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

        def log(env, instance, status, category, message):
            name = instance.decode("utf-8", "replace") if instance else ""
            text = message.decode("utf-8", "replace") if message else ""
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            _LOG_SINKS.get(name, []).append((label, text))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(cb))
        except Exception:  # noqa: BLE001 - without the proxy the raw format string is logged
            pass
        _CALLBACKS.append((cb, log))
    return _CALLBACKS[0][0]


class Slave:
    """One FMU instance under fmpy, with a logger that keeps the FMU's messages."""

    def __init__(self, role: str, path: Path, workdir: Path):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.role, self.path = role, Path(path)
        self.messages: list[tuple[str, str]] = []
        self.fmu = None
        self.instantiated = False
        self.initialized = False
        if not self.path.exists():
            raise CosimError(f"{role} FMU {self.path}: no such file")
        check_archive(self.path)  # member names and sizes, before fmpy opens it
        try:
            self.md = read_model_description(str(self.path), validate=False)
        except Exception as exc:  # noqa: BLE001 - any unreadable FMU
            raise CosimError(f"{role} FMU {self.path}: cannot read modelDescription.xml: {exc}") from exc
        if self.md.coSimulation is None:
            raise CosimError(f"{role} FMU {self.path}: not a co-simulation FMU")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.label = f"{role} FMU {self.path.name} ({self.md.modelName})"
        unzip = str(extract(self.path, workdir / role))
        self.unzip = Path(unzip)

        self.instance_name = f"{role}_{next(_INSTANCE_COUNTER)}"
        _LOG_SINKS[self.instance_name] = self.messages
        self._callbacks = _callbacks()
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.instance_name)

    def start(self, values: Mapping[str, object]) -> None:
        """Instantiate, set ``values`` (parameters, start values), initialise at t = 0."""
        if is_pythonfmu(self.md, self.unzip):
            self.call("importing the FMU's Python module", None, guard_pythonfmu, self.unzip)
        self.call("fmi2Instantiate", None, self.fmu.instantiate, False, self._callbacks, True)
        self.instantiated = True
        self.call("fmi2SetupExperiment", 0.0, self.fmu.setupExperiment, None, 0.0, None)
        for name, value in values.items():
            self.set_value(name, value)
        self.call("fmi2EnterInitializationMode", 0.0, self.fmu.enterInitializationMode)
        self.call("initialisation (fmi2ExitInitializationMode)", 0.0, self.fmu.exitInitializationMode)
        self.initialized = True
        if self.errors():
            raise self.fail("initialisation", 0.0, None)

    def errors(self) -> list[str]:
        return [m for s, m in self.messages if s in ("ERROR", "FATAL", "DISCARD")]

    def fail(self, call: str, t: float | None, exc: BaseException | None) -> CosimError:
        msgs = self.errors() or [m for _, m in self.messages[-3:]]
        when = f" at t = {t:.6g} s" if t is not None else ""
        what = f": {exc}" if exc is not None else ""
        tail = f"; FMU says: {' | '.join(msgs[-3:])}" if msgs else ""
        return CosimError(f"{self.label}: {call}{when} failed{what}{tail}")

    def call(self, call: str, t: float | None, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - fmpy raises FMICallException, ctypes errors, ...
            raise self.fail(call, t, exc) from exc

    def var(self, name: str, *, causality: str | Sequence[str] | None = None):
        v = self.vars.get(name)
        if v is None:
            raise CosimError(f"{self.label}: no variable {name!r}")
        if causality is not None:
            allowed = (causality,) if isinstance(causality, str) else tuple(causality)
            if v.causality not in allowed:
                raise CosimError(f"{self.label}: {name!r} has causality {v.causality}, expected {' or '.join(allowed)}")
        return v

    def set_value(self, name: str, value) -> None:
        v = self.var(name)
        if v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
            raise CosimError(f"{self.label}: {name!r} (causality {v.causality}, initial {v.initial}) cannot be set "
                             f"before initialisation")
        f = {"Real": (self.fmu.setReal, float), "Integer": (self.fmu.setInteger, int),
             "Enumeration": (self.fmu.setInteger, int), "Boolean": (self.fmu.setBoolean, bool),
             "String": (self.fmu.setString, str)}[v.type]
        self.call(f"setting {name} = {value!r}", None, f[0], [v.valueReference], [f[1](value)])

    def cleanup(self) -> None:
        if self.fmu is None:
            return
        _LOG_SINKS.pop(self.instance_name, None)
        if self.instantiated:
            if self.initialized:
                try:
                    self.fmu.terminate()
                except Exception:  # noqa: BLE001 - the FMU may already be in an error state
                    pass
            try:
                self.fmu.freeInstance()
            except Exception:  # noqa: BLE001
                pass
        self.fmu = None


class _Link:
    """The Real connections from one component to another, as value-reference lists.

    ``scale``: per connection (gain, offset), the destination gets ``gain * (source -
    offset)`` (a port map's unit, sign and zero; :mod:`fjedr.fmi.portmap`); ``None``: values
    are passed unchanged.
    """

    def __init__(self, src: Slave, dst: Slave, conns: list[Connection],
                 scale: Sequence[tuple[float, float]] | None = None):
        self.src, self.dst = src, dst
        for c in conns:
            sv = src.var(c.start_connector, causality="output")
            dv = dst.var(c.end_connector, causality="input")
            if sv.type != "Real" or dv.type != "Real":
                raise CosimError(f"connection {c}: only Real connections are supported ({sv.type} -> {dv.type})")
        self.src_vr = [src.vars[c.start_connector].valueReference for c in conns]
        self.dst_vr = [dst.vars[c.end_connector].valueReference for c in conns]
        identity = scale is None or all(s == (1.0, 0.0) for s in scale)
        self.gain, self.offset = (None, None) if identity else (np.array([g for g, _ in scale], float),
                                                                 np.array([o for _, o in scale], float))

    def convert(self, values: Sequence[float]) -> list[float]:
        """The destination's values of the source's values."""
        if self.gain is None:
            return list(values)
        return (self.gain * (np.asarray(values, float) - self.offset)).tolist()

    def transfer(self, values: Sequence[float], t: float) -> list[float]:
        """Set the destination's inputs from the source's values; returns the values set."""
        out = self.convert(values)
        if self.dst_vr:
            self.dst.call("setReal of its inputs", t, self.dst.fmu.setReal, self.dst_vr, out)
        return out


# ------------------------------------------------------------------------------------------------ helpers
_GUARDED: list = []


def is_pythonfmu(md, unzip_dir: str | Path | None = None) -> bool:
    """Whether an FMU (fmpy model description, extracted directory) was made with PythonFMU."""
    if "pythonfmu" in (md.generationTool or "").lower():
        return True
    return unzip_dir is not None and (Path(unzip_dir) / "resources" / "slavemodule.txt").exists()


def guard_pythonfmu(unzip_dir: str | Path) -> None:
    """Make one more instantiation of an extracted PythonFMU FMU safe in this Python process.

    PythonFMU 0.7.0's ``fmi2Instantiate`` (``findClass`` in PySlaveInstance.cpp)
    calls ``Py_DECREF`` on the *borrowed* dict of the FMU's Python module, once per
    instantiation.  In a Python host (fmpy, libcosimpy) the module stays in
    ``sys.modules``, so the second instantiation of the same FMU in one process
    fails ("module has no attribute <class>") or crashes the process.  The host
    can compensate: right before each ``fmi2Instantiate``, import the FMU's module
    afresh (from the FMU's resources; a module left by an earlier instance is kept
    referenced, never touched) and hold one extra reference to its dict, which the
    instantiation then consumes.  Call this before every instantiation of the FMU
    in this process, also those made by another master here (libcosim).
    """
    import ctypes
    import importlib
    import sys

    res = Path(unzip_dir) / "resources"
    name = (res / "slavemodule.txt").read_text().splitlines()[0].strip()
    old = sys.modules.pop(name, None)
    if old is not None:
        _GUARDED.append(old)  # possibly damaged by an unguarded instantiation: keep it alive, do not touch it
    sys.path.insert(0, str(res))
    try:
        importlib.invalidate_caches()
        module = importlib.import_module(name)
    finally:
        sys.path.remove(str(res))
    _GUARDED.append(module)  # the module must outlive every instance made from it
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(module.__dict__))


def _system_for(connections, controller_fmu: Path, plant_fmu: Path, plant_model: str | None) -> SystemStructure:
    if isinstance(connections, SystemStructure):
        return connections
    if isinstance(connections, (str, Path)):
        return read_ssd(connections)
    if connections is not None:  # explicit (start_element, start_connector, end_element, end_connector) tuples
        s = loop_system(controller_fmu, plant_fmu)
        s.connections = [c if isinstance(c, Connection) else Connection(*c) for c in connections]
        for comp in s.components.values():
            comp.parameters.clear()
        return s.check()
    if plant_model in LOOPS and shipped_ssd(plant_model).exists():
        s = read_ssd(shipped_ssd(plant_model))
        if Path(s.components[CONTROLLER].source).name == controller_fmu.name:
            return s
    return loop_system(controller_fmu, plant_fmu)


def _parameter_values(parameters) -> dict[str, dict[str, object]]:
    """``{"controller": {...}, "plant": {...}}`` from that form or from ``{"plant.joint.K[1]": 2.0}``."""
    out: dict[str, dict[str, object]] = {CONTROLLER: {}, PLANT: {}}
    for key, value in (parameters or {}).items():
        if isinstance(value, Mapping):
            if key not in out:
                raise CosimError(f"parameters: unknown component {key!r} (use 'controller' or 'plant')")
            out[key].update(value)
        else:
            comp, _, var = str(key).partition(".")
            if comp not in out or not var:
                raise CosimError(f"parameters: key {key!r} must be 'controller.<variable>' or 'plant.<variable>'")
            out[comp][var] = value
    return out


def _plant_model(md) -> str:
    return md.modelName.removeprefix("fjedr_plant_")


def _finish(cols: dict, steps: int, step: float, stop_time: float, plant_params: PlantParams,
            controller: Mapping[str, float]) -> Result:
    """The result of rows 0..N: schema order, V_tracking, the summary at the controller's samples.

    ``controller``: the controller FMU's settings as run (``Ts``, ``Kb_hat[i]``, where known).
    """
    res = Result(np.arange(steps + 1) * step, cols)
    kb = [controller.get(f"Kb_hat[{i + 1}]") for i in range(plant_params.n)]
    if all(x is not None for x in kb) and isinstance(plant_params, PlantParams):  # needs the plant's D(theta)
        add_tracking_lyapunov(res, plant_params, kb)
    res.columns = ordered(res.columns)
    res.summary = summarize(res, plant_params, step, stop_time, controller_ts=controller.get("Ts", step))
    return res


def _controller_settings(md, bindings: Mapping[str, object] | None = None) -> dict[str, float]:
    """``Ts`` and ``Kb_hat[i]`` of a controller FMU: start values of ``md``, then the ``bindings``."""
    out = {v.name: float(v.start) for v in md.modelVariables
           if (v.name == "Ts" or v.name.startswith("Kb_hat[")) and v.start is not None}
    out.update({k: float(v) for k, v in (bindings or {}).items() if k in out})
    return out


def _in_schema(name: str) -> bool:
    try:
        column_spec(name)
    except KeyError:
        return False
    return True


@dataclasses.dataclass(frozen=True)
class ExposedPlant:
    """What a plant FMU without a fjedr parameter file tells the summary (:func:`fjedr.sim.loop.summarize`).

    ``name``, ``n`` and the voltage limit ``u_max`` (V per joint, the controller's
    clipping limit); ``joint`` is this object itself, so that ``joint.u_max`` reads
    as it does on a :class:`fjedr.core.params.PlantParams`.
    """

    name: str
    n: int
    u_max: tuple

    @property
    def joint(self) -> "ExposedPlant":
        return self


def no_match_message(md, path) -> str:
    """The error for a plant FMU whose ports fjedr cannot match: its ports with units and a map to fill in."""

    return (f"plant FMU {Path(path).name} ({md.modelName}) has no inputs u[i] / outputs theta[i] that fjedr can "
            f"connect; pass a port map (--map FILE; write one with `fjedr map-template {Path(path).name} > map.toml`)."
            f"\nIts ports:\n{describe_ports(md)}\nA map to fill in:\n{template(md)}")


def _exact_output(name: str, outputs: Mapping[str, object]) -> str:
    """The exact counterpart of a measured output of fjedr's plant FMUs (``theta[i]`` -> ``theta_true[i]``).

    A map on one of fjedr's own plants connects the sensor outputs; the result's
    ``theta`` and ``theta_m`` columns are the true angles (:data:`FMU_RENAMES`), read
    through the same map.
    """
    m = re.fullmatch(r"(theta|theta_m)\[(\d+)\]", name)
    exact = f"{m.group(1)}_true[{m.group(2)}]" if m else name
    return exact if exact in outputs else name


def _mapped_connections(pm, ct: Slave) -> tuple[list[Connection], list, list[Connection], list]:
    """Connections and (gain, offset) per connection of a port map: plant -> controller, controller -> plant."""
    p2c, p2c_scale, c2p, c2p_scale = [], [], [], []
    for i, j in enumerate(pm.joints, start=1):
        for sig, sensor in j.sensors().items():
            if f"{sig}[{i}]" not in ct.vars:
                raise CosimError(f"{ct.label}: no input {sig}[{i}] for {pm.source} joint {i} {sig}")
            p2c.append(Connection(PLANT, sensor.output, CONTROLLER, f"{sig}[{i}]"))
            p2c_scale.append((sensor.gain, sensor.offset))
        c2p.append(Connection(CONTROLLER, f"u[{i}]", PLANT, j.command.input))
        c2p_scale.append((j.command.gain, 0.0))
    return p2c, p2c_scale, c2p, c2p_scale


def _controller_u_max(ct: Slave, n: int) -> tuple | None:
    names = [f"u_max[{i + 1}]" for i in range(n)]
    if not all(x in ct.vars for x in names):
        return None
    return tuple(ct.call("getReal of u_max", None, ct.fmu.getReal, [ct.vars[x].valueReference for x in names]))


def _check_full_scale(pm, u_max) -> None:
    """A normalised command must not be asked for more than +-1: the controller's u_max <= full_scale."""
    for i, j in enumerate(pm.joints):
        full = j.command.full_scale
        if full is not None and u_max is not None and u_max[i] > full * (1 + 1e-12):
            raise CosimError(f"{pm.source}: joint[{i + 1}].command.full_scale = {full!r} V is below the controller's "
                             f"u_max[{i + 1}] = {u_max[i]!r} V: the normalised command would exceed 1 (set the "
                             f"controller's u_max or the full scale)")


def _plant_parameter_values(pl: Slave) -> dict:
    """The plant FMU's Real, Integer and Boolean parameters as set (what the plant exposes)."""
    out = {}
    for v in pl.md.modelVariables:
        if v.causality != "parameter" or v.type not in ("Real", "Integer", "Boolean"):
            continue
        get = {"Real": pl.fmu.getReal, "Integer": pl.fmu.getInteger, "Boolean": pl.fmu.getBoolean}[v.type]
        out[v.name] = pl.call(f"reading parameter {v.name}", None, get, [v.valueReference])[0]
    return out


def _plant_params_from_fmu(pl: Slave, plant_params: PlantParams | None) -> PlantParams | None:
    """The plant's parameters for the summary, with u_max as actually set in the FMU.

    None when none are given and the FMU is not one of fjedr's plants with a shipped model.
    """
    if plant_params is None:
        if "theta_true[1]" not in pl.vars:  # not one of fjedr's plant FMUs
            return None
        try:
            plant_params = load_plant(_plant_model(pl.md))
        except (ValueError, OSError):  # a plant with fjedr's names whose model is not shipped here
            return None
    names = [f"joint.u_max[{i + 1}]" for i in range(plant_params.n)]
    if all(n in pl.vars for n in names):
        u_max = pl.call("getReal of joint.u_max", None, pl.fmu.getReal, [pl.vars[n].valueReference for n in names])
        plant_params = dataclasses.replace(plant_params,
                                           joint=dataclasses.replace(plant_params.joint, u_max=tuple(u_max)))
    return plant_params


# ------------------------------------------------------------------------------------------------ master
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
    if order not in ORDERS:
        raise ValueError(f"order = {order!r}: must be one of {', '.join(ORDERS)}")
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step = {step!r} s: must be a positive finite number")
    steps = _steps(stop_time, step)
    if controller_fmu is None or plant_fmu is None:
        c_def, p_def = default_fmus()
        controller_fmu = controller_fmu or c_def
        plant_fmu = plant_fmu or p_def
    controller_fmu, plant_fmu = Path(controller_fmu), Path(plant_fmu)

    workdir = Path(tempfile.mkdtemp(prefix="fjedr_cosim_"))
    slaves: list[Slave] = []
    wall0 = _time.perf_counter()
    interrupted = _SigintDeferred()
    try:
        ct = Slave(CONTROLLER, controller_fmu, workdir)
        slaves.append(ct)
        pl = Slave(PLANT, plant_fmu, workdir)
        slaves.append(pl)
        pm = as_port_map(port_map)
        if pm is not None:
            if connections is not None:
                raise ValueError("pass either connections (an SSD) or port_map, not both")
            pm.check(pl.md)
            pc, pc_scale, cp, cp_scale = _mapped_connections(pm, ct)
            p2c, c2p = _Link(pl, ct, pc, pc_scale), _Link(ct, pl, cp, cp_scale)
            system_label = pm.source
            values = {CONTROLLER: {}, PLANT: pm.values()}
        else:
            if connections is None and own_names_map(pl.md) is None:
                raise CosimError(no_match_message(pl.md, plant_fmu))
            system = _system_for(connections, controller_fmu, plant_fmu, _plant_model(pl.md))
            system_label = system.path or system.name
            by_role = {CONTROLLER: ct, PLANT: pl}
            for name in system.components:
                if name not in by_role:
                    raise CosimError(f"{system_label}: component {name!r} is not 'controller' or 'plant'")
            p2c = _Link(pl, ct, [c for c in system.connections
                                 if c.start_element == PLANT and c.end_element == CONTROLLER])
            c2p = _Link(ct, pl, [c for c in system.connections
                                 if c.start_element == CONTROLLER and c.end_element == PLANT])
            if len(system.connections) != len(p2c.src_vr) + len(c2p.src_vr):
                raise CosimError(f"{system_label}: only controller <-> plant connections are supported")
            values = _parameter_values({k: dict(v.parameters) for k, v in system.components.items()})
        for role, extra in _parameter_values(parameters).items():
            values[role].update(extra)

        for s in slaves:
            s.start(values[s.role])
        if pm is not None:
            _check_full_scale(pm, _controller_u_max(ct, pm.n))

        rec = {}
        for s in slaves:
            outs = [v for v in s.md.modelVariables if v.causality == "output" and v.type in ("Real", "Integer")]
            rec[s.role] = ([v for v in outs if v.type == "Real"], [v for v in outs if v.type == "Integer"])
        rows = {CONTROLLER: [], PLANT: []}
        sent = []  # per row, the command values set on the plant's inputs (FMU units)

        def record(s: Slave, t: float) -> None:
            reals, ints = rec[s.role]
            row = s.call("getReal of its outputs", t, s.fmu.getReal, [v.valueReference for v in reals]) if reals else []
            if ints:
                row = list(row) + list(s.call("getInteger of its outputs", t, s.fmu.getInteger,
                                              [v.valueReference for v in ints]))
            rows[s.role].append(row)

        def get(link: _Link, t: float):
            return link.src.call("getReal of its outputs", t, link.src.fmu.getReal, link.src_vr) if link.src_vr else []

        sequential = order == "gauss-seidel"
        for k in range(steps + 1):
            if interrupted:
                raise KeyboardInterrupt  # here, between macro steps, not inside an FMU as an "FMU failure"
            t = k * step
            if sequential:
                p2c.transfer(get(p2c, t), t)
                ct.call("fmi2DoStep", t, ct.fmu.doStep, t, step)
                sent.append(c2p.transfer(get(c2p, t), t))
            else:
                y, u_prev = get(p2c, t), get(c2p, t)
                p2c.transfer(y, t)
                sent.append(c2p.transfer(u_prev, t))
                ct.call("fmi2DoStep", t, ct.fmu.doStep, t, step)
            record(pl, t)  # state at t_k, u_applied of the voltage held over [t_k, t_k+1]
            record(ct, t)  # controller outputs computed at t_k
            if k < steps:
                pl.call("fmi2DoStep", t, pl.fmu.doStep, t, step)
        if interrupted:
            raise KeyboardInterrupt
        n_joints = len(c2p.dst_vr)
        exposed = None
        if plant_params is not None or pm is None:
            plant_params = _plant_params_from_fmu(pl, plant_params)
        if plant_params is None:  # no fjedr parameter file: what the FMUs expose
            u_max = _controller_u_max(ct, n_joints) or (math.inf,) * n_joints
            plant_params = ExposedPlant((pm.name if pm is not None else None) or pl.md.modelName, n_joints, u_max)
            exposed = _plant_parameter_values(pl)
        settings = [n for n in _controller_settings(ct.md) if n in ct.vars]
        ctrl_settings = dict(zip(settings, ct.call("getReal of Ts, Kb_hat", None, ct.fmu.getReal,
                                                   [ct.vars[n].valueReference for n in settings])))
        warnings = [f"{s.role}: {m}" for s in slaves for st, m in s.messages if st != "OK"]
    finally:
        interrupted.restore()
        for s in reversed(slaves):
            s.cleanup()
        shutil.rmtree(workdir, ignore_errors=True)
    wall = _time.perf_counter() - wall0

    cols: dict[str, np.ndarray] = {}
    raw: dict[str, np.ndarray] = {}
    own_plant = "theta_true[1]" in pl.vars  # one of fjedr's plant FMUs (true and measured angles)
    for role in (PLANT, CONTROLLER):
        reals, ints = rec[role]
        data = np.array(rows[role], float).reshape(steps + 1, -1)
        for j, v in enumerate(reals + ints):
            if role == PLANT:
                raw[v.name] = data[:, j]
            if role == PLANT and not own_plant:
                if pm is None and _in_schema(v.name):  # fjedr's names, exact angles: kept as named
                    cols[v.name] = data[:, j]
                continue
            name = result_column(role, v.name)
            if name is not None:
                cols[name] = data[:, j]
    if pm is not None:
        for i, jm in enumerate(pm.joints, start=1):
            for sig, sensor in jm.sensors().items():
                reading = _exact_output(sensor.output, raw) if own_plant else sensor.output
                cols[f"{sig}[{i}]"] = sensor.to_fjedr(raw[reading])
    U_sent = np.array(sent, float).reshape(steps + 1, -1)
    for i in range(n_joints):
        if f"u_applied[{i + 1}]" not in cols:  # the voltage the plant was sent (it may clip it further)
            cols[f"u_applied[{i + 1}]"] = (pm.joints[i].command.to_volts(U_sent[:, i]) if pm is not None
                                           else U_sent[:, i])
    res = _finish(cols, steps, step, stop_time, plant_params, ctrl_settings)
    if exposed is not None:
        res.summary["plant_parameters"] = exposed
        res.summary["plant_model"] = "none: the plant FMU's own model (no fjedr parameter file)"
        res.summary["plant_outputs"] = {"kept": [c for c in raw if c in cols],
                                        "not_in_the_result": [c for c in raw if c not in cols]}
    if pm is not None:
        res.summary["port_map"] = pm.source
    res.summary.update({
        "master": "fjedr.cosim (fmpy FMU2Slave)",
        "order": order,
        "command_delay_samples": 0 if sequential else 1,
        "controller_fmu": str(controller_fmu),
        "plant_fmu": str(plant_fmu),
        "system": system_label,
        "wall_time_s": wall,
        "fmu_warnings": warnings[:50],
    })
    return res


# ------------------------------------------------------------------------------------------------ other masters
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
        plant_params = load_plant(_plant_model(mds[PLANT]))
    res = _finish(cols, steps, step, stop_time, plant_params, _controller_settings(mds[CONTROLLER], bindings))
    res.summary.update(info)
    return res


def _steps(stop_time: float, step: float) -> int:
    """Macro steps N of a co-simulation (:func:`fjedr.sim.loop.sample_count`: whole, at most MAX_SAMPLES)."""
    return sample_count(stop_time, step, "cosim")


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
    :class:`fjedr.sim.loop.Result` laid out as :func:`cosim`'s.
    """
    from fmpy import read_model_description
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    ssp = Path(ssp)
    steps = _steps(stop_time, step)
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

    if order not in ORDERS:
        raise ValueError(f"order = {order!r}: must be one of {', '.join(ORDERS)}")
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
    subprocess; its CSV rows at t_0 .. t_N+1 are laid out as :func:`cosim`'s result.
    """
    import csv
    import subprocess
    import sys

    from fmpy import read_model_description

    steps = _steps(stop_time, step)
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


# ------------------------------------------------------------------------------------------------ command line
def default_fmus(fmu_dir: str | Path | None = None, build: bool = False) -> tuple[Path, Path]:
    """The paper case's FMUs (controller n1, plant single_link_rig) in ``fmu_dir``; build them if asked and missing."""
    d = Path(fmu_dir) if fmu_dir else DEFAULT_FMU_DIR
    c, p = d / "fjedr_controller_n1.fmu", d / "fjedr_plant_single_link_rig.fmu"
    if build and not (c.exists() and p.exists()):
        print(f"building the FMUs into {d} ...")
        build_all(d)
    return c, p


def add_arguments(ap) -> None:
    """Add the ``fjedr cosim`` options to an argparse parser."""

    ap.add_argument("--controller", default=None,
                    help=f"controller FMU (default: {DEFAULT_FMU_DIR}/fjedr_controller_n1.fmu, built if missing)")
    ap.add_argument("--plant", default=None,
                    help=f"plant FMU (default: {DEFAULT_FMU_DIR}/fjedr_plant_single_link_rig.fmu, built if missing)")
    ap.add_argument("--ssd", default=None, help="SystemStructure.ssd or .ssp giving the connections and parameter "
                    "bindings (default: models/ssp/<plant model>.ssd)")
    ap.add_argument("--map", default=None, metavar="FILE",
                    help="port map TOML of a plant FMU with its own names (docs/foreign_plants.md; "
                         "`fjedr map-template PLANT.fmu` writes one to fill in)")
    ap.add_argument("--stop-time", type=positive_float, default=20.0, help="run length in s (default: 20)")
    ap.add_argument("--step", type=positive_float, default=0.01, help="macro step in s (default: 0.01)")
    ap.add_argument("--order", choices=ORDERS, default="gauss-seidel",
                    help="gauss-seidel: controller then plant, no extra delay (= simulate); "
                         "jacobi: parallel, one-step command delay (default: gauss-seidel)")
    ap.add_argument("--out", type=out_dir, default="out/cosim", help="output directory (default: out/cosim/)")


def cmd_cosim(args) -> int:
    """``fjedr cosim``: run the loop, write result.csv + summary.json, print a one-line summary."""
    controller, plant = args.controller, args.plant
    if controller is None or plant is None:
        c_def, p_def = default_fmus(build=True)
        controller, plant = controller or c_def, plant or p_def
    import sys

    try:
        res = cosim(controller, plant, stop_time=args.stop_time, step=args.step, order=args.order,
                    connections=getattr(args, "ssd", None), port_map=getattr(args, "map", None))
    except ParamError:
        raise  # a bad option or file (a port map too): fjedr.cli prints it, exit 2
    except (CosimError, ValueError) as exc:
        print(f"fjedr cosim: error: {exc}", file=sys.stderr)
        return 1
    out = write_result(res, args.out)
    s = res.summary

    def f(xs, fmt="{:.4f}"):
        return ", ".join(fmt.format(x) for x in xs)

    print(f"cosim {Path(str(controller)).stem} + {Path(str(plant)).stem} ({args.order}, step {args.step:g} s, "
          f"{s['samples']} samples, {s['wall_time_s']:.2f} s wall): rms|e| [rad] {f(s['rms_error'])}   "
          f"max|e| [rad] {f(s['max_abs_error'])}   max|u| [V] {f(s['max_abs_u'], '{:.2f}')}   "
          f"saturated {f(s['saturation_fraction'], '{:.1%}')} -> {out / 'result.csv'}")
    return 0
