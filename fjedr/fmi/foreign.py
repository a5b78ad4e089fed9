"""Plant FMUs fjedr did not generate, stepped in volts and read in fjedr's units through a port map.

:class:`FmuPlant` wraps such an FMU (fmpy, through :class:`fjedr.fmi.slave.Slave`),
:class:`InProcessPlant` puts fjedr's own plant model behind the same interface, and
:func:`run_loop` closes the sampled loop of an in-process fjedr controller around either.
:class:`ForeignPlant` is the plant FMU as ``fjedr tune`` runs it, :func:`perturbed_maps`
the port maps of a campaign or a robust tuning.  The black-box identification (ERA) and the
analysis built on these adapters are in :mod:`fjedr.analysis.foreign`.
"""
from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.acceptance import Case
from ..core.integrate import Integrator
from ..core.plant import Plant, sat
from ..core.result_schema import DIAGNOSTIC_RENAMES, ordered
from ..sim.loop import Result, column_names, sample_count, summarize
from .result import ExposedPlant
from .slave import CosimError, Slave
from .wiring import no_match_message
from .portmap import PortMap, as_port_map, own_names_map

__all__ = ["FmuPlant", "InProcessPlant", "run_loop", "ForeignPlant", "tune_cases", "perturbed_maps"]


class FmuPlant:
    """A plant FMU with its own names, stepped in volts and read in fjedr's units through a port map.

    Parameters
    ----------
    path : path of the plant FMU
    port_map : map path, :class:`fjedr.fmi.portmap.PortMap`, or None (fjedr's own names)
    parameters : mapping, optional
        Extra values set before initialisation (after the map's).
    """

    def __init__(self, path, port_map=None, parameters=None):
        self.path = Path(path)
        self._workdir = Path(tempfile.mkdtemp(prefix="fjedr_foreign_"))
        self._starts = 0
        self._slave = None
        probe = Slave("plant", self.path, self._workdir / "probe")
        self.md = probe.md
        pm = as_port_map(port_map) or own_names_map(self.md)
        if pm is None:
            raise CosimError(no_match_message(self.md, self.path))
        self.map = pm.check(self.md)
        self.n = pm.n
        self.values = {**pm.values(), **dict(parameters or {})}
        self.can_get_state = bool(self.md.coSimulation.canGetAndSetFMUstate)
        self._slave = probe
        self._begin(probe)

    def _begin(self, slave) -> None:
        slave.start(self.values)
        self._slave = slave
        v = slave.vars
        self._cmd_vr = [v[j.command.input].valueReference for j in self.map.joints]
        self._cmd_gain = np.array([j.command.gain for j in self.map.joints])
        self._sensors = {sig: [(v[j.sensors()[sig].output].valueReference, j.sensors()[sig])
                               for j in self.map.joints] for sig in ("theta", "theta_m", "dtheta")
                         if all(sig in j.sensors() for j in self.map.joints)}

    @property
    def label(self) -> str:
        return self.map.name or self.md.modelName

    def restart(self) -> None:
        """A fresh instance at t = 0 (for re-simulation)."""

        self._slave.cleanup()
        self._starts += 1
        self._begin(Slave("plant", self.path, self._workdir / f"run{self._starts}"))

    def read(self) -> dict[str, np.ndarray]:
        """The mapped outputs now, in fjedr's units: ``theta``, ``theta_m``, ``dtheta`` (those mapped)."""
        s = self._slave
        out = {}
        for sig, pairs in self._sensors.items():
            raw = s.call(f"getReal of {sig}", None, s.fmu.getReal, [vr for vr, _ in pairs])
            out[sig] = np.array([sensor.to_fjedr(x) for (_, sensor), x in zip(pairs, raw)])
        return out

    def step(self, t: float, dt: float, u) -> None:
        """Hold the voltage ``u`` (V, per joint) over [t, t + dt]."""
        s = self._slave
        s.call("setReal of the command", t, s.fmu.setReal, self._cmd_vr, (self._cmd_gain * np.asarray(u)).tolist())
        s.call("fmi2DoStep", t, s.fmu.doStep, t, dt)

    def snapshot(self):
        """The FMU state (fmi2GetFMUstate), or None when the FMU cannot get its state."""
        return self._slave.fmu.getFMUstate() if self.can_get_state else None

    def restore(self, token) -> None:
        self._slave.fmu.setFMUstate(token)

    def release(self, token) -> None:
        """Free a state taken by :meth:`snapshot` (fmi2FreeFMUstate)."""
        if token is not None:
            self._slave.fmu.freeFMUstate(token)

    def close(self) -> None:
        if self._slave is not None:
            self._slave.cleanup()
        shutil.rmtree(self._workdir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class InProcessPlant:
    """fjedr's own plant model (:class:`fjedr.core.plant.Plant`, true states read) behind :class:`FmuPlant`'s interface."""

    can_get_state = True

    def __init__(self, plant_params):
        self.params = plant_params
        self.plant = Plant(plant_params)
        self.n = self.plant.n
        self.label = f"{plant_params.name} (in process)"
        self._integ = Integrator(self.plant)
        self.x = np.zeros(5 * self.n)

    def restart(self) -> None:
        self.x = np.zeros(5 * self.n)

    def read(self) -> dict[str, np.ndarray]:
        n = self.n
        return {"theta": self.x[:n].copy(), "dtheta": self.x[n:2 * n].copy(), "theta_m": self.x[2 * n:3 * n].copy()}

    def step(self, t: float, dt: float, u) -> None:
        self.x = self._integ.step(self.x, dt, sat(np.asarray(u, float), self.plant.u_max), np.zeros(self.n))

    def snapshot(self):
        return self.x.copy()

    def restore(self, token) -> None:
        self.x = token.copy()

    def release(self, token) -> None:
        pass

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- the loop
def run_loop(plant, ctrl, stop_time: float = 20.0, ts: float = 0.01, on_sample: Callable[[int], None] | None = None):
    """The sampled loop of a fjedr controller (in process) with ``plant`` (FmuPlant or InProcessPlant).

    The timing of :func:`fjedr.sim.loop.simulate` (and of ``cosim``'s Gauss-Seidel order): the
    outputs at t_k go to ``ctrl.step``, its u_k is held over [t_k, t_k+1].  ``on_sample(k)``
    is called after the controller's step at t_k, before the plant's.  Returns a
    :class:`fjedr.sim.loop.Result` with ``theta[i]``, ``theta_m[i]`` (and ``dtheta[i]`` where the
    plant gives it), ``u[i]``, ``u_applied[i]`` (V sent) and the controller's diagnostics,
    summarised by :func:`fjedr.sim.loop.summarize` (u_max: the controller's).
    """

    n = plant.n
    steps = sample_count(stop_time, ts, "run_loop")
    measured = getattr(ctrl.params, "velocity", None) == "measured"
    ys, us, diags = [], [], []
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            y = plant.read()
            if measured and "dtheta" not in y:
                raise ValueError(f"{plant.label}: the controller takes the measured velocity: map dtheta")
            u = np.asarray(ctrl.step(k * ts, y["theta"], y["theta_m"], dtheta=y.get("dtheta") if measured else None),
                           float)
            ys.append(y)
            us.append(u)
            diags.append({key: np.array(v, float) for key, v in ctrl.diagnostics().items()})
            if on_sample is not None:
                on_sample(k)
            if k < steps:
                plant.step(k * ts, ts, u)
    cols = {}
    for sig in ys[0]:
        Y = np.array([y[sig] for y in ys])
        cols.update({f"{sig}[{i + 1}]": Y[:, i] for i in range(n)})
    U = np.array(us)
    cols.update({f"u[{i + 1}]": U[:, i] for i in range(n)})
    cols.update({f"u_applied[{i + 1}]": U[:, i] for i in range(n)})
    for key in diags[0]:
        stacked = np.array([d[key] for d in diags]).reshape(len(diags), -1)
        for j, cname in enumerate(column_names(DIAGNOSTIC_RENAMES.get(key, key), diags[0][key])):
            cols[cname] = stacked[:, j]
    res = Result(np.arange(steps + 1) * ts, ordered(cols))
    res.summary = summarize(res, ExposedPlant(plant.label, n, tuple(np.asarray(ctrl.params.u_max, float))), ts,
                            stop_time, controller_ts=ts)
    return res


# --------------------------------------------------------------------------- fjedr tune on a plant FMU
@dataclasses.dataclass(frozen=True)
class ForeignPlant:
    """A plant FMU with its port map as ``fjedr tune`` runs it: in process, with a candidate FAT controller.

    Looks like a :class:`fjedr.core.params.PlantParams` to the tuner where it needs one: ``name``,
    ``n`` and ``joint.r``, ``joint.u_max`` (the controller's transmission ratio and voltage
    limit, from the plant model the start preset belongs to, ``like``).
    """

    fmu: str
    port_map: PortMap
    name: str
    n: int
    r: tuple
    u_max: tuple

    @classmethod
    def load(cls, fmu, port_map, like) -> "ForeignPlant":
        """From an FMU path, a map (path or PortMap) and the PlantParams whose r and u_max the controller uses."""
        pm = as_port_map(port_map)
        with FmuPlant(fmu, pm) as fp:
            n, label, pm = fp.n, fp.label, fp.map
        if n != like.n:
            raise ValueError(f"{fmu}: {n} joints, but the start preset's plant {like.name} has {like.n}")
        return cls(str(fmu), pm, label, n, tuple(like.joint.r), tuple(like.joint.u_max))

    @property
    def joint(self) -> "ForeignPlant":
        return self

    def simulate(self, ctrl, stop_time: float = 20.0, ts: float = 0.01):
        """:func:`run_loop` of ``ctrl`` with a fresh instance of the FMU."""
        with FmuPlant(self.fmu, self.port_map) as fp:
            return run_loop(fp, ctrl, stop_time, ts)

    def perturbed(self, rel: float, seed: int) -> "ForeignPlant":
        """This plant with the map's Real parameters perturbed as sample ``seed`` of :func:`perturbed_maps`."""
        return dataclasses.replace(self, port_map=perturbed_maps(self.port_map, 1, rel, seed)[1][1])


def tune_cases(plant: ForeignPlant, robust: int = 3, seed: int = 1000, rel: float = 0.2) -> list:
    """``fjedr tune``'s cases on a plant FMU: the nominal map (bounds x1) and ``robust`` perturbed maps (x2).

    No disturbance case: a black-box plant has no input for the disturbance phi of eq. (3).
    """

    return [Case("nominal", plant, 1.0)] + [Case(f"perturbed seed {seed + i}", plant.perturbed(rel, seed + i), 2.0)
                                           for i in range(1, robust + 1)]


def perturbed_maps(pm: PortMap, samples: int, rel: float, seed: int = 1) -> list[tuple[str, PortMap, dict]]:
    """The nominal map and ``samples`` maps whose numeric ``[parameters]`` are each off by up to +-rel.

    Sample s (seeds seed .. seed + samples - 1) multiplies every Real-valued parameter of
    the map by 1 + rel * U(-1, 1) drawn from ``numpy.random.default_rng(s)`` in the map's
    order (integers, booleans and strings are kept).  Returns (name, map, values) triples.
    """
    numeric = [k for k, v in pm.parameters.items() if isinstance(v, float)]
    out = [("nominal", pm, {})]
    for s in range(seed, seed + samples):
        f = 1.0 + rel * np.random.default_rng(s).uniform(-1.0, 1.0, len(numeric))
        values = {k: float(pm.parameters[k] * x) for k, x in zip(numeric, f)}
        out.append((f"perturbed_{s}", pm.with_parameters(values), values))
    return out
