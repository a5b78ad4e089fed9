"""Comparison controller: a P-PI cascade on voltage.

In the style of the axis controller of the RobotR3 robot example of the Modelica
Standard Library: a proportional position loop gives a speed reference, a PI loop
on the motor speed gives the voltage, saturated at u_max.  Per joint, at sample k::

    w_ref = dtheta_d + kp (theta_d - theta)                 (link side, rad/s)
    w     = r * dtheta_m (differentiated motor angle)        (link side, rad/s)
    u     = kv (w_ref - w) + x_I,   x_I += Ts kv/Ti (w_ref - w)
    command = clip(u, -u_max, u_max)

The integrator is frozen while the command is saturated and the speed error
would push it further into saturation (conditional integration, anti-windup).
Position feedback uses the link angle, as the paper's controller does.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .differentiator import filtered_derivative
from .params import from_mapping, param, table
from .reference import ReferenceParams, make_reference

__all__ = ["BaselineParams", "BaselineController", "load_baseline"]


@dataclasses.dataclass(frozen=True)
class BaselineParams:
    """Gains of the P-PI cascade, per joint (scalars broadcast)."""

    kp: tuple = param("1/s", "position-loop gain", rule="positive", vector="broadcast", default=4.0)
    kv: tuple = param("V*s/rad", "speed-loop proportional gain (link-side speed)", rule="positive",
                      vector="broadcast", default=1.0)
    Ti: tuple = param("s", "speed-loop integral time", rule="positive", vector="broadcast", default=0.1)
    tau_v: float = param("s", "filter time constant of the motor-speed differentiator", rule="nonnegative",
                         default=0.01)
    reference: ReferenceParams = table(ReferenceParams, "built-in reference trajectory")


def load_baseline(data, n: int, file=None) -> BaselineParams:
    """Validate a baseline table (``reference`` may be a sub-table)."""
    return from_mapping(BaselineParams, data, file=file, n=n)


class BaselineController:
    """Discrete P-PI cascade; same interface as :class:`fjedr.core.controller.FatController`."""

    def __init__(self, params: BaselineParams, n: int, ts: float, r, u_max):
        self.params, self.n, self.ts = params, n, float(ts)
        self.r = np.asarray(r, float) * np.ones(n)
        self.u_max = np.asarray(u_max, float) * np.ones(n)
        self.kp, self.kv, self.Ti = (np.asarray(getattr(params, k), float) for k in ("kp", "kv", "Ti"))
        self.reference = make_reference(params.reference)
        self.reset()

    def reset(self) -> None:
        self.x_I = np.zeros(self.n)
        self.theta_m_prev = None        # previous motor angle; None before the first sample
        self.w_m = np.zeros(self.n)     # differentiated motor angle (motor side), rad/s
        self._diag: dict = {}

    def step(self, t, theta, theta_m, dtheta=None, theta_d=None, dtheta_d=None, ddtheta_d=None):
        theta, theta_m = np.asarray(theta, float), np.asarray(theta_m, float)
        for name, val in (("theta", theta), ("theta_m", theta_m)):
            if not np.all(np.isfinite(val)):
                raise ValueError(f"{name} = {val.tolist()} is not finite")
        if theta_d is None:
            if self.reference is None:
                raise ValueError("reference kind is 'external' but no theta_d was given")
            theta_d, dtheta_d, _ = self.reference(t)
        dtheta_d = np.zeros(self.n) if dtheta_d is None else np.asarray(dtheta_d, float)
        if self.theta_m_prev is not None:
            self.w_m = filtered_derivative(theta_m, self.theta_m_prev, self.w_m, self.params.tau_v, self.ts)
        self.theta_m_prev = theta_m.copy()
        w = self.r * self.w_m
        w_ref = dtheta_d + self.kp * (theta_d - theta)
        ew = w_ref - w
        u = self.kv * ew + self.x_I
        cmd = np.clip(u, -self.u_max, self.u_max)
        windup = (u != cmd) & (np.sign(ew) == np.sign(u))
        self.x_I = np.where(windup, self.x_I, self.x_I + self.ts * self.kv / self.Ti * ew)
        self._diag = {"theta_d": np.asarray(theta_d, float), "e": theta - theta_d, "w_ref": w_ref, "w": w,
                      "u_unsat": u}
        return cmd

    def diagnostics(self) -> dict:
        return self._diag

    def get_state(self) -> dict:
        prev = None if self.theta_m_prev is None else self.theta_m_prev.tolist()
        return {"x_I": self.x_I.tolist(), "theta_m_prev": prev, "w_m": self.w_m.tolist()}

    def set_state(self, s: dict) -> None:
        self.x_I = np.array(s["x_I"], float)
        self.theta_m_prev = None if s["theta_m_prev"] is None else np.array(s["theta_m_prev"], float)
        self.w_m = np.array(s["w_m"], float)
