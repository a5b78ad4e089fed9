"""Excitation experiments for identification: ``fjedr excite``.

An experiment is a voltage sequence u_k (V, per joint, held over each sample Ts) for the
rig's DAQ, of one of three shapes, each with a band [f_lo, f_hi] (Hz) and a peak
amplitude (V):

* ``multisine``: sines on the grid of 1/period within the band, random phases (seeded),
  scaled to the peak; the joints get independent phases, so their inputs are uncorrelated;
* ``prbs``: a maximum-length binary sequence of +-amplitude whose clock period is
  0.4 / f_hi (its spectrum is flat to within 3 dB up to f_hi), one shift per joint;
* ``chirp``: a logarithmic sweep f_lo -> f_hi (joint 2 sweeps down).

Optionally around a stabilising motor-angle loop, u = u_exc + k_p (theta_m(0) - theta_m),
which keeps the arm near where it starts.  Before anything is written the experiment
is run on the nominal model (in process, its sensors included): the largest |theta|,
|theta_m| and the share of samples at |u| = u_max must stay within the limits, else one
:class:`~fjedr.params.ParamError` names the limit and the value reached.
"""
from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from ..core.atomic import atomic_open
from ..core.params import ParamError, PlantParams, joint_vector
from .log import MAX_SATURATED
from ..sim.loop import sample_count
from ..sim.loop import simulate
from ..analysis.foreign import FmuPlant, run_loop

__all__ = ["Experiment", "SIGNALS", "excitation", "Playback", "run_in_process", "run_fmu", "check_limits",
           "write_voltage_csv", "write_log"]

SIGNALS = ("multisine", "prbs", "chirp")


@dataclasses.dataclass(frozen=True)
class Experiment:
    """An excitation experiment (see the module docstring); times in s, frequencies in Hz, volts in V."""

    signal: str = "multisine"
    f_lo: float = 0.1
    f_hi: float = 5.0
    amplitude: float = 3.0
    duration: float = 60.0
    ts: float = 0.01
    seed: int = 1
    period: float = 20.0
    """multisine period (s): the frequency grid is 1/period."""
    kp: float = 0.0
    """motor-angle loop gain (V/rad), 0 = open loop."""

    def check(self, u_max) -> None:
        """Refuse an experiment that is not well defined: one ParamError naming the option."""
        if self.signal not in SIGNALS:
            raise ParamError("--signal", "--signal", self.signal, f"must be one of {list(SIGNALS)}")
        nyq = 0.5 / self.ts
        if not (0 < self.f_lo < self.f_hi <= nyq):
            raise ParamError("--band", "--band", [self.f_lo, self.f_hi], f"must satisfy 0 < f_lo < f_hi <= "
                             f"the Nyquist frequency {nyq:g} Hz")
        top = float(np.min(u_max))
        if not (0 < self.amplitude <= top):
            raise ParamError("--amplitude", "--amplitude", self.amplitude, f"must be in (0, u_max = {top:g}] V")
        if not (self.kp >= 0 and math.isfinite(self.kp)):
            raise ParamError("--loop-kp", "--loop-kp", self.kp, "must be a finite number >= 0 (V/rad)")
        if self.signal == "multisine" and self.f_lo < 1.0 / self.period:
            raise ParamError("--band", "--band", self.f_lo, f"f_lo must be >= 1/period = {1 / self.period:g} Hz "
                             "(the multisine's frequency grid)")


def excitation(exp: Experiment, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(time (N+1,), u (N+1, n)) of the experiment: samples t_k = k Ts, k = 0 .. duration/Ts."""

    steps = sample_count(exp.duration, exp.ts, "excite")
    t = np.arange(steps + 1) * exp.ts
    rng = np.random.default_rng(exp.seed)
    if exp.signal == "multisine":
        k = np.arange(math.ceil(exp.f_lo * exp.period - 1e-9), math.floor(exp.f_hi * exp.period + 1e-9) + 1)
        f = k / exp.period
        cols = []
        for _ in range(n):
            ph = rng.uniform(0, 2 * math.pi, f.size)
            s = np.sin(2 * math.pi * np.outer(t, f) + ph).sum(axis=1)
            cols.append(s)
        u = np.column_stack(cols)
    elif exp.signal == "prbs":
        from scipy.signal import max_len_seq

        clock = max(1, int(round(0.4 / exp.f_hi / exp.ts)))
        chips = steps // clock + 2
        bits = max(4, math.ceil(math.log2(chips + 1)))
        state = rng.integers(0, 2, bits)
        state[0] = 1                     # any non-zero register state
        seq = max_len_seq(bits, state=state)[0]
        cols = []
        for i in range(n):
            s = np.roll(2.0 * seq - 1.0, i * seq.size // (n + 1))
            cols.append(np.repeat(np.resize(s, chips), clock)[:steps + 1])
        u = np.column_stack(cols)
    else:
        from scipy.signal import chirp

        cols = [chirp(t, exp.f_lo, exp.duration, exp.f_hi, method="logarithmic") if i % 2 == 0 else
                chirp(exp.duration - t, exp.f_lo, exp.duration, exp.f_hi, method="logarithmic") for i in range(n)]
        u = np.column_stack(cols)
    u = u - u.mean(axis=0)
    u *= exp.amplitude / np.max(np.abs(u), axis=0)
    return t, u


class Playback:
    """A "controller" that plays the excitation, optionally inside the motor-angle loop (module docstring).

    ``step(t, theta, theta_m)`` returns u_k = sat(u_exc,k + k_p (theta_m,0 - theta_m)) (V).
    """

    def __init__(self, u_exc: np.ndarray, ts: float, u_max, kp: float = 0.0):
        self.u_exc, self.ts, self.kp = np.asarray(u_exc, float), ts, kp
        self.params = type("PlaybackParams", (), {"velocity": "estimated", "u_max": tuple(np.ravel(u_max)),
                                                   "reference": None})()
        self.u_max = np.asarray(u_max, float)
        self._k = 0
        self._ref = None
        self._last = np.zeros(self.u_exc.shape[1])

    def step(self, t, theta, theta_m, dtheta=None):
        k = min(int(round(t / self.ts)), self.u_exc.shape[0] - 1)
        if self._ref is None:
            self._ref = np.array(theta_m, float)
        u = self.u_exc[k] + self.kp * (self._ref - np.asarray(theta_m, float))
        self._last = u
        return np.clip(u, -self.u_max, self.u_max)

    def diagnostics(self) -> dict:
        return {"theta_d": np.zeros_like(self._last), "u_unsat": self._last.copy()}


def run_in_process(plant: PlantParams, exp: Experiment, u_exc: np.ndarray):
    """The experiment on fjedr's plant model (sensors included): ``fjedr.sim.simulate`` with :class:`Playback`.

    Returns the :class:`fjedr.sim.Result` (``theta_meas[i]``, ``theta_m_meas[i]``, ``u[i]``, true states).
    """

    ctrl = Playback(u_exc, exp.ts, plant.joint.u_max, exp.kp)
    return simulate(plant, ctrl, stop_time=exp.duration, ts=exp.ts)


def run_fmu(fmu, port_map, exp: Experiment, u_exc: np.ndarray, u_max):
    """The experiment on a plant FMU through its port map (:class:`fjedr.foreign.FmuPlant`, fjedr's loop timing).

    Returns the :class:`fjedr.sim.Result` of :func:`fjedr.foreign.run_loop` (``theta[i]``, ``theta_m[i]``
    as the FMU's sensors give them, ``u[i]``).
    """

    with FmuPlant(fmu, port_map) as plant:
        ctrl = Playback(u_exc, exp.ts, u_max, exp.kp)
        return run_loop(plant, ctrl, stop_time=exp.duration, ts=exp.ts)


def check_limits(res, n: int, u_max, theta_max: float, theta_m_max) -> dict:
    """Largest |theta|, |theta_m| (true states) and saturated share of a nominal run; ParamError beyond a limit."""
    th = np.column_stack([res.columns[f"theta[{i + 1}]"] for i in range(n)])
    thm = np.column_stack([res.columns[f"theta_m[{i + 1}]"] for i in range(n)])
    u = np.column_stack([res.columns[f"u_unsat[{i + 1}]"] for i in range(n)])
    u_max = joint_vector(u_max, n)
    theta_m_max = joint_vector(theta_m_max, n)
    got = {"max_abs_theta": np.max(np.abs(th), axis=0).tolist(), "max_abs_theta_m": np.max(np.abs(thm), axis=0).tolist(),
           "saturated_share": np.mean(np.abs(u) >= u_max * (1 - 1e-9), axis=0).tolist()}
    for i in range(n):
        if got["max_abs_theta"][i] > theta_max:
            raise ParamError("excite", f"max |theta[{i + 1}]| on the nominal model", round(got["max_abs_theta"][i], 4),
                             f"exceeds --theta-max {theta_max:g} rad: lower --amplitude, narrow --band or use "
                             "--loop-kp")
        if got["max_abs_theta_m"][i] > theta_m_max[i]:
            raise ParamError("excite", f"max |theta_m[{i + 1}]| on the nominal model",
                             round(got["max_abs_theta_m"][i], 4), f"exceeds --theta-m-max {theta_m_max[i]:g} rad: "
                             "lower --amplitude or use --loop-kp")
        if got["saturated_share"][i] > MAX_SATURATED:
            raise ParamError("excite", f"share of samples at |u[{i + 1}]| = u_max on the nominal model",
                             round(got["saturated_share"][i], 4), f"exceeds {MAX_SATURATED:.0%}: the log would be "
                             "refused as saturated; lower --amplitude or --loop-kp")
    return got


def write_voltage_csv(path, t: np.ndarray, u: np.ndarray) -> Path:
    """The voltage sequence for the DAQ: ``time,u[1],..`` (s, V), written atomically."""
    return _write_csv(path, {"time": t, **{f"u[{i + 1}]": u[:, i] for i in range(u.shape[1])}})


def write_log(path, t, u, theta, theta_m) -> Path:
    """A log as ``fjedr identify`` reads it: ``time, u[i], theta[i], theta_m[i]`` (s, V, rad)."""
    n = u.shape[1]
    cols = {"time": t}
    cols.update({f"u[{i + 1}]": u[:, i] for i in range(n)})
    cols.update({f"theta[{i + 1}]": theta[:, i] for i in range(n)})
    cols.update({f"theta_m[{i + 1}]": theta_m[:, i] for i in range(n)})
    return _write_csv(path, cols)


def log_of_result(res, n: int, measured: bool = True):
    """(time, u, theta, theta_m) of a run: the sensor columns (``theta_meas``) of an in-process run, else ``theta``."""
    pick = (lambda s: f"{s}_meas") if measured and "theta_meas[1]" in res.columns else (lambda s: s)
    get = lambda s: np.column_stack([res.columns[f"{pick(s)}[{i + 1}]"] for i in range(n)])  # noqa: E731
    u = np.column_stack([res.columns[f"u[{i + 1}]"] for i in range(n)])
    return res.time, u, get("theta"), get("theta_m")


def _write_csv(path, cols: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        for row in np.column_stack(list(cols.values())):
            w.writerow([repr(float(v)) for v in row])
    return path
