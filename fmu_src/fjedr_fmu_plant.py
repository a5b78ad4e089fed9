"""Thin FMU wrapper of :class:`fjedr.core.plant.Plant` + :class:`fjedr.core.integrate.Integrator` (one FMU per model).

Timing contract (see docs/fmu.md, "Timing")
-------------------------------------------
The outputs at a communication point t are those of the state x(t): after
initialisation x = x0 at the start time, after ``do_step(t, dt)`` the state at
t + dt.  The measured outputs ``theta``, ``theta_m`` are the sensor model
(:func:`fjedr.core.plant.measure`: noise, quantisation) of that state with sample
index k = round(t / Ts), as :func:`fjedr.sim.loop.simulate` measures x_k.
``do_step(t, dt)`` integrates eqs. (1)-(3) over [t, t + dt] with the inputs set
before the call held constant: the voltage ``u`` is saturated to +-u_max
(eq. 4) inside the integrator, the disturbance is ``phi`` (input) plus the
built-in disturbance model evaluated at t.  A step within 1e-9*Ts of Ts is
taken as exactly Ts (masters often compute the step as a difference of
communication points), so a master stepping at Ts reproduces the in-process
loop bit for bit.

Only ``u_applied`` (= sat(u)) depends directly on an input; every other output
depends on the state only.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fjedr.core.integrate import Integrator
from fjedr.core.params import (DisturbanceParams, JointParams, MeasurementParams, ParamError, Planar2LinkParams,
                          SingleLinkParams, UrdfParams, plant_from_dict)
from fjedr.core.plant import Plant, make_disturbance, measure, sat, unpack
from fjedr_fmu_base import ParamSpec, SlaveBase, specs_from_dataclass, Ts_SPEC

__all__ = ["PlantSlave", "OUTPUTS"]

_RIGID = {"single_link": SingleLinkParams, "planar_2link": Planar2LinkParams, "urdf": UrdfParams}

_X0 = (("theta", "rad", "link angle"), ("dtheta", "rad/s", "link velocity"),
       ("theta_m", "rad", "motor angle (motor side of r)"), ("dtheta_m", "rad/s", "motor velocity (motor side of r)"),
       ("i_a", "A", "armature current"))

OUTPUTS = (
    # name, unit, variability, description; per joint unless marked scalar
    ("theta", "rad", "discrete", "measured link angle: sensor model of theta_true at sample k = round(t/Ts)"),
    ("theta_m", "rad", "discrete", "measured motor angle: sensor model of theta_m_true at sample k = round(t/Ts)"),
    ("theta_true", "rad", "continuous", "true link angle"),
    ("dtheta", "rad/s", "continuous", "true link velocity"),
    ("theta_m_true", "rad", "continuous", "true motor angle (motor side of r)"),
    ("dtheta_m", "rad/s", "continuous", "true motor velocity (motor side of r)"),
    ("i_a", "A", "continuous", "armature current"),
    ("tau_s", "N*m", "continuous", "spring torque K (r theta_m - theta), link side"),
)


class PlantSlave(SlaveBase):
    """FJEDR plant FMU of one model file.  See the module docstring for the timing contract."""

    N = 1
    KIND = "single_link"
    MODEL_FILE = ""
    """Model file name in resources/models/ (the URDF of a urdf arm is found relative to it)."""
    TS = 0.01

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n = self.N
        self._plant: Plant | None = None
        self._integ: Integrator | None = None
        self._x = None
        self._t = 0.0
        self._k = 0

        self.add_parameters([Ts_SPEC], {"Ts": float(self.TS)}, n)
        specs = specs_from_dataclass(_RIGID[self.KIND], "rigid.", ("rigid",))
        specs += specs_from_dataclass(JointParams, "joint.", ("joint",))
        specs += specs_from_dataclass(MeasurementParams, "measurement.", ("measurement",))
        specs += specs_from_dataclass(DisturbanceParams, "disturbance.", ("disturbance",))
        self.add_parameters(specs, self.DEFAULTS, n)
        x0 = [ParamSpec(f"x0.{name}", ("x0", name), "Real", True, unit, f"initial {doc}")
              for name, unit, doc in _X0]
        self.add_parameters(x0, {"x0": {name: [0.0] * n for name, _, _ in _X0}}, n)
        self.add("Integer", "n", "local", "constant", "number of joints (fixed in this FMU)", lambda: n)

        self._in = np.zeros(2 * n)
        self._in_names = [f"u[{i + 1}]" for i in range(n)] + [f"phi[{i + 1}]" for i in range(n)]
        self._u, self._phi = self._in[:n], self._in[n:]
        for i in range(n):
            self.add("Real", f"u[{i + 1}]", "input", "continuous",
                     f"voltage command to the amplifier, saturated to +-joint.u_max, eq. (4) (joint {i + 1})",
                     (lambda j=i: self._in[j]), (lambda v, j=i: self._in.__setitem__(j, v)), unit="V")
        for i in range(n):
            self.add("Real", f"phi[{i + 1}]", "input", "continuous",
                     f"voltage disturbance phi of eq. (3), added to the built-in disturbance (joint {i + 1})",
                     (lambda j=n + i: self._in[j]), (lambda v, j=n + i: self._in.__setitem__(j, v)), unit="V")

        self._out = np.zeros(len(OUTPUTS) * n + 1)
        for b, (name, unit, var, doc) in enumerate(OUTPUTS):
            for i in range(n):
                self.add("Real", f"{name}[{i + 1}]", "output", var, f"{doc} (joint {i + 1})",
                         (lambda j=b * n + i: self._out[j]), unit=unit)
        for i in range(n):
            self.add("Real", f"u_applied[{i + 1}]", "output", "continuous",
                     f"applied voltage sat(u) of eq. (4), from the input u (joint {i + 1})",
                     (lambda i=i: float(sat(self._u[i], self._par["joint.u_max"][i]))), unit="V",
                     depends=(f"u[{i + 1}]",))
        self.add("Real", "energy", "output", "continuous",
                 "stored energy: link and motor kinetic, spring, gravity, magnetic", lambda: self._out[-1], unit="J")
        self.add("Integer", "sample", "output", "discrete", "sample index k = round(t/Ts) of the measured outputs",
                 lambda: self._k)
        self._set_x(self._x0_vector())

    # ------------------------------------------------------------------ library objects
    def _x0_vector(self) -> np.ndarray:
        return np.concatenate([np.asarray(self._par[f"x0.{name}"], float) for name, _, _ in _X0])

    def _build(self) -> None:
        res = Path(self.resources) if self.resources else Path(".")
        file = res / "models" / self.MODEL_FILE
        ts = self._par["Ts"]
        if not (math.isfinite(ts) and ts > 0):
            raise ParamError(file, "Ts", ts, "must be > 0 (sensor sample time, s)")
        table = self.param_table({k: v for k, v in self.DEFAULTS.items()}, file)
        table.pop("x0", None)
        params = plant_from_dict(table, file=file)
        for name, unit, doc in _X0:
            val = self._par[f"x0.{name}"]
            if not np.isfinite(val).all():
                raise ParamError(file, f"x0.{name}", val, f"every entry must be a finite number (initial {doc}, {unit})")
        x0 = self._x0_vector()
        self._params = params
        self._plant = Plant(params)
        self._integ = Integrator(self._plant)
        self._dist = make_disturbance(params.disturbance, self.N)
        self._ts = ts
        self._t = self._t_start
        self._set_x(x0, self.sample_index(self._t, ts))

    def _set_x(self, x: np.ndarray, k: int = 0) -> None:
        n = self.N
        self._x, self._k = np.array(x, float), int(k)
        th, dth, thm, dthm, ia = unpack(self._x, n)
        o = self._out
        if self._plant is None:  # before initialisation: no sensor model yet
            o[0:n], o[n:2 * n] = th, thm
            o[7 * n:8 * n] = 0.0
            o[-1] = 0.0
        else:
            o[0:n], o[n:2 * n] = measure(th, thm, self._params.measurement, self._k)
            o[7 * n:8 * n] = self._plant.spring_torque(self._x)
            o[-1] = self._plant.energy(self._x)
        o[2 * n:7 * n] = self._x

    def _step(self, t: float, dt: float) -> bool:
        bad = self.check_inputs(self._in, self._in_names)
        if bad:
            self._error(bad)
            return False
        ts = self._ts
        if abs(dt - ts) <= 1e-9 * ts:
            dt = ts
        if abs(t - self._t) > 1e-9 * ts:
            self._warn_once("time", f"{self.modelName}: do_step at t = {t!r} s but the FMU is at {self._t!r} s; "
                                    f"continuing from its state at {self._t!r} s")
        phi = self._phi + self._dist(self.snap(t, ts))
        x = self._integ.step(self._x, dt, self._u.copy(), phi)
        if not np.isfinite(x).all():
            self._error(f"{self.modelName}: the state is not finite after the step from t = {t!r} s with "
                        f"u = {self._u.tolist()!r}, phi = {self._phi.tolist()!r}; step rejected, state unchanged")
            return False
        self._t = t + dt
        self._set_x(x, self.sample_index(self._t, ts))
        return True

    # ------------------------------------------------------------------ state
    def _lib_state(self) -> dict:
        return {"inputs": self._in.tolist(), "x": self._x.tolist(), "t": self._t, "k": self._k}

    def _restore_lib_state(self, s: dict) -> None:
        self._in[:] = s["inputs"]
        self._t = float(s["t"])
        self._set_x(np.array(s["x"], float), int(s["k"]))
