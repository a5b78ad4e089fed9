"""Batched engine: many closed loops of one model, integrated together in one numpy loop.

:func:`simulate_batch` runs B plants (same model kind, any parameter values) with
B controllers (all FAT or all baseline, same structure) through the timing of
:func:`fjedr.sim.loop.simulate`, with every array carrying a leading batch axis:

* the plants: the ETDRK4 substep of :class:`fjedr.core.integrate.Integrator`, whose
  stage and update matrices (one set per member, from each member's own
  Integrator) are stacked and applied with one batched product per stage;
* the FAT controllers: the pure laws of :mod:`fjedr.core.controller` (``estimates``,
  ``fictitious_control``, ``voltage_control``, ``weight_rates``), which accept a
  leading batch axis, with the gains stacked (:class:`FatBatch`);
* the baseline controllers: :class:`fjedr.core.baseline.BaselineController` itself,
  whose step is elementwise, with its gains replaced by stacked arrays.

Each member's summary is :func:`fjedr.sim.loop.summarize` of its own columns, so the
metrics are those of the per-run loop; the trajectories agree with it to
rounding (tested: <= 1e-12 rad).  A member whose state leaves the plant's
plausible bound (:meth:`fjedr.core.plant.Plant.check_state`: non-finite or beyond
:attr:`~fjedr.core.plant.Plant.state_bound`) or whose command is not finite is reported
as diverged (None): its per-run record, with the run's exception, is the caller's
to compute.

:func:`batch_key` says which runs can share a batch (None: not batchable; the
per-run loop is used).  Batchable today: the closed-form single link (the paper's
rig and the Quanser model); multi-link models solve eq. (1) per member and fall
back to the per-run loop.
"""
from __future__ import annotations

import copy
import dataclasses
import time
from typing import Any, Callable

import numpy as np

from ..errors import RunError
from ..core.basis import basis_at
from ..core.controller import FatController, OBSERVER_KEYS, initial_weights
from ..core.fat_laws import (estimates, eta_observer, fictitious_control, motor_lead, regressor_signals,
                             voltage_control, weight_rates)
from ..core.differentiator import filtered_derivative
from ..core.integrate import Integrator
from ..core.params import PlantParams, joint_vector
from ..core.plant import Plant, make_disturbance, measure, sat
from ..core.reference import make_reference
from .loop import Result, sample_count, summarize

__all__ = ["batch_key", "simulate_batch", "run_grouped", "FatBatch", "BatchTimeout"]


class BatchTimeout(RunError, TimeoutError):
    """The batch ran past its deadline."""


def batch_key(plant: PlantParams, controller, ts: float, delay: int = 0, integrator: Integrator | None = None):
    """Hashable key of the runs that can be integrated together, or None if this run is not batchable.

    Same model kind (closed-form single link), controller kind and structure (basis size and frequency, velocity source, reference), sample time,
    delay and ETDRK4 substep count.  ``integrator``: the plant's own, if already built.
    """
    if plant.kind != "single_link":
        return None
    m = (integrator or Integrator(Plant(plant))).substeps(ts)
    if isinstance(controller, FatController):
        p = controller.params
        if p.velocity == "measured":   # simulate() does not pass dtheta: the per-run loop reports that
            return None
        ctrl = ("fat", p.beta, p.omega, p.velocity, p.reference, p.regressor, bool(p.hold_saturated),
                p.tau_eta > 0.0)
    elif type(controller).__name__ == "BaselineController":
        p = controller.params
        ctrl = ("baseline", p.tau_v, p.reference)
    else:
        return None
    return (plant.kind, plant.n, m, ctrl, float(ts), int(delay))


class FatBatch:
    """B FAT controllers stepped together: :meth:`FatController.step` with a leading batch axis.

    Built from B configured :class:`FatController` objects (same n, beta, omega,
    velocity source, reference, regressor, hold_saturated and use of the eta observer);
    their gains and initial weights are stacked.
    """

    def __init__(self, ctrls: list[FatController]):
        c0 = ctrls[0]
        self.n, self.ts = c0.n, c0.ts
        g = [c.gains for c in ctrls]
        stack = lambda name: np.stack([getattr(x, name) for x in g])  # noqa: E731
        self.K_D, self.Kb_hat, self.alpha, self.Lambda = (stack(k) for k in ("K_D", "Kb_hat", "alpha", "Lambda"))
        self.r_inv, self.u_max = stack("r_inv"), stack("u_max")
        wide = max(x.inv_q.shape[-1] for x in g)  # beta if a member has one g weight per term (Q_g_order_power)
        self.inv_q = np.stack([np.broadcast_to(x.inv_q, x.inv_q.shape[:-1] + (wide,)) for x in g])
        sig = stack("sigma")
        self.sigma = sig if np.any(sig) else None
        self.kw, self.phase = g[0].kw, g[0].phase
        self._tau_v = np.array([[float(c.params.tau_v)] for c in ctrls])
        self._tau_md = np.array([[float(c.params.tau_md)] for c in ctrls])
        self._observe = c0.params.tau_eta > 0.0
        self._tau_eta = np.array([[float(c.params.tau_eta)] for c in ctrls])
        self._tau_m = np.array([[float(c.params.tau_m)] for c in ctrls])
        self._Tm_hat = np.stack([joint_vector(c.params.Tm_hat, c.n) for c in ctrls])
        self._tau_lead = np.array([[float(c.params.tau_lead)] for c in ctrls])
        self._ts_1 = np.array([float(c0.ts)])
        self._measured = c0.params.velocity == "measured"
        self._ref = make_reference(c0.params.reference, c0.n)
        self._regressor, self._hold = c0.params.regressor, bool(c0.params.hold_saturated)
        self.W = np.stack([initial_weights(c.params, c.n, c.gains.beta) for c in ctrls])
        B, n = len(ctrls), self.n
        self._k = 0
        self._theta_prev = np.zeros((B, n))
        self._dtheta_est = np.zeros((B, n))
        self._theta_md_prev = np.zeros((B, n))
        self._dtheta_md = np.zeros((B, n))
        self._obs = {key: np.zeros((B, n)) for key in OBSERVER_KEYS}
        self._rates = np.empty_like(self.W)
        self.last: dict = {}

    def step(self, t, theta, theta_m, dtheta=None):
        """Commands u (B, n) in V for measured angles (B, n); then every member's weights are updated."""
        theta_d, dtheta_d, ddtheta_d = self._ref(t)
        first = self._k == 0
        if self._measured:
            dth = dtheta
        else:
            dth = np.zeros_like(theta) if first else filtered_derivative(theta, self._theta_prev, self._dtheta_est,
                                                                         self._tau_v, self._ts_1)
        z = basis_at(t, self.kw, self.phase)
        D_hat, C_hat, g_hat, eta_hat = estimates(self.W, z)
        theta_md, e, S, v, dv = fictitious_control(theta, dth, theta_d, dtheta_d, ddtheta_d, D_hat, C_hat, g_hat,
                                                   self.K_D, self.Lambda, self.r_inv, self._regressor)
        dtheta_md = np.zeros_like(theta) if first else filtered_derivative(
            theta_md, self._theta_md_prev, self._dtheta_md, self._tau_md, self._ts_1)
        if self._observe:
            o = self._obs
            if not first:
                dthm = filtered_derivative(theta_m, o["theta_m_prev"], o["dtheta_m_est"], self._tau_m, self._ts_1)
                o["ddtheta_m_f"] = filtered_derivative(dthm, o["dtheta_m_est"], o["ddtheta_m_f"], self._tau_eta,
                                                       self._ts_1)
                o["dtheta_m_est"] = dthm
                o["eta_obs"], o["lowpass"] = eta_observer(o["u_prev"], dthm, o["ddtheta_m_f"], o["eta_hat_prev"],
                                                          o["lowpass"], self.Kb_hat, self._Tm_hat, self._tau_eta,
                                                          self._ts_1)
            o["theta_m_prev"] = theta_m.copy()
            u_unsat, e_theta = voltage_control(theta_m, theta_md, dtheta_md, eta_hat + o["eta_obs"], self.Kb_hat,
                                               self.alpha)
            u_unsat, o["v_m_prev"], o["dv_m"] = motor_lead(u_unsat, dtheta_md, e_theta, o["v_m_prev"], o["dv_m"],
                                                           self.Kb_hat, self.alpha, self._Tm_hat, self._tau_lead,
                                                           self._ts_1, first)
        else:
            u_unsat, e_theta = voltage_control(theta_m, theta_md, dtheta_md, eta_hat, self.Kb_hat, self.alpha)
        u = np.minimum(np.maximum(u_unsat, -self.u_max), self.u_max)
        if self._observe:
            self._obs["u_prev"], self._obs["eta_hat_prev"] = u, eta_hat
        a, w = regressor_signals(v, dv, dtheta_d, ddtheta_d, self._regressor)
        rates = weight_rates(z, S, w, a, e_theta, self.W, self.inv_q, self.sigma, out=self._rates)
        rates *= self._ts_1
        if self._hold:
            rates[u != u_unsat] = 0.0  # rows (member, joint) of the clipped joints
        self.W += rates
        self._k += 1
        self._theta_prev = theta.copy()
        self._dtheta_est = dth
        self._theta_md_prev = theta_md
        self._dtheta_md = dtheta_md
        self.last = {"theta_d": theta_d, "u_unsat": u_unsat}
        return u

    def diagnostics(self) -> dict:
        """theta_d, u_unsat of the last step and the Frobenius norm of each weight block, per member (B,)."""
        n = self.n
        sq = np.einsum("bjcs,bjcs->bc", self.W, self.W)     # squared norm per packed column block c
        d = dict(self.last)
        d["norm_W_D"] = np.sqrt(sq[:, :n].sum(axis=1))
        d["norm_W_C"] = np.sqrt(sq[:, n:2 * n].sum(axis=1))
        d["norm_W_g"] = np.sqrt(sq[:, 2 * n])
        d["norm_W_eta"] = np.sqrt(sq[:, 2 * n + 1])
        return d


def _baseline_batch(ctrls):
    """One :class:`BaselineController` whose per-joint gains are the members' gains stacked (B, n)."""
    batch = copy.copy(ctrls[0])
    for key in ("kp", "kv", "Ti", "r", "u_max"):
        setattr(batch, key, np.stack([joint_vector(getattr(c, key), c.n) for c in ctrls]))
    batch.reset()
    return batch


class _PlantBatch:
    """B single-link plants, one ETDRK4 interval at a time (:meth:`Integrator.step` per member, stacked)."""

    def __init__(self, plants: list[PlantParams], ts: float, integrators=None):
        integs = integrators or [Integrator(Plant(p)) for p in plants]
        models = [it.plant for it in integs]
        plans = [it.plan(ts) for it in integs]   # (substeps, stage matrices, update matrix) per member
        self.m = plans[0][0]
        if any(p[0] != self.m for p in plans):
            raise ValueError("members of a batch must have the same ETDRK4 substep count")
        self.n = n = models[0].n
        self.stages = [np.stack([p[1][s] for p in plans]) for s in range(4)]
        self.Y_new = np.stack([p[2] for p in plans])
        self.widths = [G.shape[2] for G in self.stages]
        self.u_max = np.stack([m.u_max for m in models])
        self.state_bound = np.stack([m.state_bound for m in models])   # fjedr.core.plant.Plant.check_state
        self.La = np.stack([m.La for m in models])
        # the single link's N (rigid.SingleLink.nonlinear_acceleration) with its coefficient stacked (B, 1)
        self.rigid = copy.copy(models[0].rigid)
        self.rigid.nonlinear_gain = np.stack([m.rigid.nonlinear_gain for m in models])
        self.B = len(plants)
        self._z = np.zeros((self.B, 10 * n))

    def step(self, x, u, phi):
        """States (B, 5n) after one interval with u (B, n) held and saturated (eq. 4), disturbance phi (B, n)."""
        n, z = self.n, self._z
        z[:, 5 * n:6 * n] = (np.minimum(np.maximum(u, -self.u_max), self.u_max) - phi) / self.La
        N = self.rigid.nonlinear_acceleration
        for _ in range(self.m):
            z[:, :5 * n] = x
            for k, (G, w) in enumerate(zip(self.stages, self.widths)):
                Sy = np.einsum("bij,bj->bi", G, z[:, :w])      # G @ z per member
                z[:, (6 + k) * n:(7 + k) * n] = N(Sy)
            x = np.einsum("bij,bj->bi", self.Y_new, z)
        return x


def _disturbance_batch(dists: list, n: int):
    """phi(t) of B members (B, n): :func:`fjedr.core.plant.make_disturbance` once per shape, times each amplitude.

    Members whose disturbances differ only in amplitude share one unit-amplitude shape, so
    phi_b(t) = amplitude_b * unit(t) (to rounding of the per-run product; exact for constant,
    sinusoid and step).  Constant and absent disturbances give one array for the whole run.
    """
    shapes: dict = {}
    for b, d in enumerate(dists):
        shapes.setdefault(dataclasses.replace(d, amplitude=1.0), []).append(b)
    amp = np.array([[d.amplitude if d.kind != "none" else 0.0] for d in dists])
    units = [(make_disturbance(shape, n), np.array(idx)) for shape, idx in shapes.items()]
    unit = np.zeros((len(dists), n))

    def phi(t):
        for f, idx in units:
            unit[idx] = f(t)
        return amp * unit

    if all(d.kind in ("none", "constant") for d in dists):
        static = phi(0.0)
        return lambda t: static
    return phi


def run_grouped(keys: list, run_one: Callable[[int], Any], run_group: Callable[[list[int]], list]) -> list:
    """One result per entry of ``keys``: ``run_one(i)`` where the key is None (no batch takes that run), first; then
    ``run_group(indices)`` (a list, one result per index) for each set of equal keys, in the order of their first
    member.  What a campaign chunk and the study tuner share: :func:`batch_key` per run, then :func:`simulate_batch`
    per group and the per-run loop for the rest."""
    groups: dict = {}
    for i, key in enumerate(keys):
        groups.setdefault(key, []).append(i)
    results: list = [None] * len(keys)
    for i in groups.pop(None, []):
        results[i] = run_one(i)
    for idx in groups.values():
        for i, res in zip(idx, run_group(idx)):
            results[i] = res
    return results


def simulate_batch(plants: list[PlantParams], controllers: list, stop_time: float = 20.0, ts: float = 0.01,
                   x0s=None, delay: int = 0, deadline: float | None = None,
                   integrators: list[Integrator] | None = None) -> list[Result | None]:
    """Run B closed loops together; one :class:`fjedr.sim.loop.Result` per member (None: it ran away or diverged).

    Parameters
    ----------
    plants : list of PlantParams
        One plant per member, all with the same :func:`batch_key` (with their controller).
    controllers : list
        Freshly built controllers (all FatController or all BaselineController), one per member.
    stop_time, ts : float, s
    x0s : list of (5n,) arrays or None, optional
        Initial states (None: at rest, theta = 0).
    delay : {0, 1}
        As in :func:`fjedr.sim.loop.simulate`.
    deadline : float, optional
        ``time.perf_counter()`` value after which :class:`BatchTimeout` is raised.
    integrators : list of Integrator, optional
        The members' integrators if already built (else built here).

    Returns
    -------
    list of Result (columns theta, theta_d, u, u_applied, u_unsat, weight norms) or None.
    """
    B = len(plants)
    batch = _PlantBatch(plants, ts, integrators)
    n = batch.n
    fat = isinstance(controllers[0], FatController)
    ctrl = FatBatch(controllers) if fat else _baseline_batch(controllers)
    steps = sample_count(stop_time, ts, "simulate_batch")
    x0s = [None] * B if x0s is None else x0s
    x = np.stack([np.zeros(5 * n) if x0 is None else np.asarray(x0, float) for x0 in x0s])
    phi_of = _disturbance_batch([p.disturbance for p in plants], n)
    meas_groups = _sensor_groups(plants)
    time_ = np.arange(steps + 1) * ts
    TH = np.empty((steps + 1, B, n))
    THD = np.empty((steps + 1, B, n))
    U = np.empty((steps + 1, B, n))
    UA = np.empty((steps + 1, B, n))
    UU = np.empty((steps + 1, B, n))
    norms: dict[str, np.ndarray] = {}
    u_held = np.zeros((B, n))
    runaway = ~np.all(np.abs(x) <= batch.state_bound, axis=1)   # Plant.check_state, per member
    with np.errstate(all="ignore"):   # a diverging member must not stop the others
        for k in range(steps + 1):
            if deadline is not None and time.perf_counter() > deadline:
                raise BatchTimeout(f"batch of {B} runs passed its deadline at t = {time_[k]:g} s")
            t = time_[k]
            th, thm = x[:, :n], x[:, 2 * n:3 * n]
            u = ctrl.step(t, *_measure_members(th, thm, meas_groups, k))
            u_now = u if delay == 0 else u_held
            d = ctrl.diagnostics()
            TH[k], THD[k], U[k], UU[k] = th, d["theta_d"], u, d["u_unsat"]
            UA[k] = sat(u_now, batch.u_max)
            for name in ("norm_W_D", "norm_W_C", "norm_W_g", "norm_W_eta"):
                if name in d:
                    norms.setdefault(name, np.empty((steps + 1, B)))[k] = d[name]
            if k < steps:
                x = batch.step(x, u_now, phi_of(t))
                runaway |= ~np.all(np.abs(x) <= batch.state_bound, axis=1)
            u_held = u
    series = {"theta": TH, "theta_d": THD, "u": U, "u_applied": UA, "u_unsat": UU}
    return [None if runaway[b] or not (np.all(np.isfinite(U[:, b])) and np.all(np.isfinite(UU[:, b])))
            else _member_result(time_, series, norms, b, p, ts, stop_time) for b, p in enumerate(plants)]


def _sensor_groups(plants: list[PlantParams]) -> list[tuple]:
    """[(MeasurementParams, member indices)]: members with the same sensor model are measured together."""
    by_meas: dict = {}
    for b, p in enumerate(plants):
        by_meas.setdefault(p.measurement, []).append(b)
    return [(m, np.array(idx)) for m, idx in by_meas.items()]


def _measure_members(th, thm, groups: list[tuple], k: int):
    """Measured (theta, theta_m) of every member at sample k: :func:`fjedr.core.plant.measure` per sensor group."""
    if len(groups) == 1:
        return measure(th, thm, groups[0][0], k)
    th_meas, thm_meas = np.empty_like(th), np.empty_like(thm)
    for m, idx in groups:
        th_meas[idx], thm_meas[idx] = measure(th[idx], thm[idx], m, k)
    return th_meas, thm_meas


def _member_result(time_, series: dict, norms: dict, b: int, plant: PlantParams, ts: float,
                   stop_time: float) -> Result:
    """Member b's :class:`Result`: the per-joint columns of ``series`` ((steps+1, B, n) arrays), the norms, the summary."""
    n = next(iter(series.values())).shape[2]
    cols = {f"{name}[{i + 1}]": arr[:, b, i] for i in range(n) for name, arr in series.items()}
    cols.update({name: arr[:, b] for name, arr in norms.items()})
    res = Result(time_, cols)
    res.summary = summarize(res, plant, ts, stop_time)
    return res
