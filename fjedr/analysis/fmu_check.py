"""Cross-check of the python-control plant linearisation against finite differences of a plant FMU."""
from __future__ import annotations

import math
import re
import sys
import time as _time
from pathlib import Path

import numpy as np

from ..fmi import fmu_state
from ..core.params import PlantParams, load_plant
from ..core.plant import make_disturbance
from .models import plant_nlsys


FMU_CHECK_RTOL = 1e-4
"""Entry-wise relative tolerance of the FMU cross-check (:func:`fmu_linearization_check`)."""

FMU_CHECK_FLOOR = 1e-5
"""Absolute floor of the entry-wise comparison, as a fraction of the matrix's largest entry.

``python-control``'s ``linearize`` differentiates the plant's right-hand side by
forward differences with a step of 1e-6: its rounding error is about
2.2e-16 / 1e-6 = 2e-10 times the size of the right-hand side, i.e. of the largest
Jacobian entries in the same row.  An entry smaller than ``FMU_CHECK_FLOOR`` times
the largest entry of the matrix cannot be known to 1e-4 relative from that
reference, so it is compared against ``FMU_CHECK_FLOOR * max|J|`` instead of
itself (an absolute error of at most 1e-9 max|J| at the tolerance)."""

_FMU_TRUE_STATE = ("theta_true", "dtheta", "theta_m_true", "dtheta_m", "i_a")
"""Plant FMU outputs holding the true state, in the order of :data:`fjedr.core.plant.STATE_NAMES`."""


class PlantFmu:
    """A plant FMU loaded with fmpy whose state can be set to any plant state.

    The state is set through the FMU's own serialised state (header line + JSON, read
    and written by :mod:`fjedr.fmi.fmu_state`): ``serializeFMUstate`` once after initialisation, then
    for each evaluation the keys ``x`` (plant state), ``t``, ``k`` (time and sample
    index) and ``inputs`` (``u``, ``phi``) are replaced, the blob is handed back with
    ``deSerializeFMUstate`` / ``setFMUstate``, and ``doStep`` is called.  The new
    state is read from the true-state outputs ``theta_true, dtheta, theta_m_true,
    dtheta_m, i_a``.  Use as a context manager (the extracted copy is removed on close).
    """

    def __init__(self, path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no plant FMU at {self.path}")
        self.md = read_model_description(str(self.path))
        self._dir = extract(str(self.path))
        vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.n = sum(1 for v in self.md.modelVariables if re.fullmatch(r"u\[\d+\]", v.name))
        if not self.n or "theta_true[1]" not in vr:
            raise ValueError(f"{self.path} is not an fjedr plant FMU (no u[i] inputs / theta_true[i] outputs)")
        self._out = [vr[f"{b}[{i + 1}]"] for b in _FMU_TRUE_STATE for i in range(self.n)]
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=f"fjedr_linear_check_{id(self)}")
        # A pythonfmu FMU runs its Python in this process: instantiating it puts its resources folder at the
        # front of sys.path and imports what it bundles (pythonfmu) from there.  Undo both, so that later
        # imports in this process (e.g. fjedr.build.fmu_build -> pythonfmu.builder) find the installed packages
        # and not a copy inside the extracted folder, which close() removes.
        path_before, mods_before = list(sys.path), set(sys.modules)
        self.fmu.instantiate()
        sys.path[:] = path_before
        for name in [m for m in sys.modules if m not in mods_before]:
            f = getattr(sys.modules[name], "__file__", None) or ""
            if f.startswith(str(self._dir)):
                del sys.modules[name]
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        st = self.fmu.getFMUstate()
        self._base = fmu_state.from_bytes(self.fmu.serializeFMUstate(st))
        self.fmu.freeFMUstate(st)
        self.ts = float(self._base["params"]["Ts"])
        self.evaluations = 0

    @property
    def params(self) -> dict:
        """The FMU's parameter values (FMU names: ``joint.K``, ``rigid.m``, ...)."""
        return dict(self._base["params"])

    def set_state(self, x, u, t: float, phi=None) -> None:
        n = self.n
        s = dict(self._base)
        s["x"] = [float(v) for v in np.asarray(x, float)]
        s["t"] = float(t)
        s["k"] = int(round(t / self.ts))
        s["inputs"] = [float(v) for v in np.asarray(u, float)] + [float(v) for v in (np.zeros(n) if phi is None
                                                                                      else np.asarray(phi, float))]
        h = self.fmu.deSerializeFMUstate(fmu_state.to_bytes(s))
        self.fmu.setFMUstate(h)
        self.fmu.freeFMUstate(h)

    def step(self, x, u, t: float, dt: float, comm_steps: int = 1, phi=None) -> np.ndarray:
        """Plant state after ``dt`` s from ``x`` at time ``t`` with ``u`` (V) held, in ``comm_steps`` doStep calls."""
        self.set_state(x, u, t, phi)
        h = dt / comm_steps
        tc = float(t)
        for _ in range(comm_steps):
            status = self.fmu.doStep(currentCommunicationPoint=tc, communicationStepSize=h)
            if status not in (None, 0):
                raise RuntimeError(f"{self.path.name}: doStep at t = {tc} returned status {status}")
            tc = tc + h
        self.evaluations += 1
        return np.array(self.fmu.getReal(self._out), float)

    def close(self) -> None:
        import shutil

        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def fmu_params_mismatch(plant_params: PlantParams, fmu_params: dict) -> list[str]:
    """Dynamics parameters (``rigid.*``, ``joint.*``) where a plant FMU differs from ``plant_params``."""
    bad = []
    for key, val in fmu_params.items():
        sect, _, field = key.partition(".")
        if sect not in ("rigid", "joint"):
            continue
        obj = plant_params.rigid if sect == "rigid" else plant_params.joint
        if not hasattr(obj, field):
            bad.append(f"{key} (not a parameter of the analysed plant)")
            continue
        mine = getattr(obj, field)
        if isinstance(val, str) or isinstance(mine, (str, Path)):
            if Path(str(mine)).name != Path(str(val)).name:
                bad.append(f"{key}: FMU {val!r}, plant {mine!r}")
            continue
        a, b = np.asarray(val, float), np.asarray(mine, float)
        if a.shape != np.broadcast(a, b).shape or not np.allclose(a, b, rtol=1e-12, atol=0.0):
            bad.append(f"{key}: FMU {val!r}, plant {mine!r}")
    return bad


def fmu_step_jacobian(plant_fmu, x, u, dt: float, t: float = 0.0, phi=None, comm_steps: int = 1,
                      rel_step: float = 1e-4) -> dict:
    """Discrete Jacobians of a plant FMU's step by central differences: x_{k+1} ~ Phi x_k + Gamma u_k.

    Parameters
    ----------
    plant_fmu : PlantFmu or path of a plant FMU
    x : (5n,) plant state; u : (n,) voltage (V), held over the step (must lie inside
        +-u_max, where the saturation (4) is the identity)
    dt : float
        Step length, s, covered by ``comm_steps`` equal ``doStep`` calls (1: what a
        master stepping at dt does; more: the FMU integrates with shorter substeps).
    t : float
        Time of the step (the built-in disturbance is evaluated there).
    phi : (n,) extra disturbance input of the FMU (default 0).
    rel_step : float
        Perturbation of entry j: ``rel_step * max(|x_j|, 1)`` (same for u).  The
        FMU step is smooth in x and u (fixed substeps, no events), so truncation
        (~ step^2) and rounding (~ 1e-16 |x| / step) are both below 1e-8 relative.

    Returns
    -------
    dict: ``Phi`` (5n, 5n), ``Gamma`` (5n, n), ``x_next`` (5n,), ``evaluations``.
    """
    own = not isinstance(plant_fmu, PlantFmu)
    fm = PlantFmu(plant_fmu) if own else plant_fmu
    try:
        x, u = np.asarray(x, float), np.asarray(u, float)
        n = fm.n
        if x.shape != (5 * n,) or u.shape != (n,):
            raise ValueError(f"x must have {5 * n} and u {n} entries for this FMU, got {x.shape} and {u.shape}")
        u_max = np.asarray(fm.params.get("joint.u_max", [math.inf] * n), float)
        hu = rel_step * np.maximum(np.abs(u), 1.0)
        if np.any(np.abs(u) + hu >= u_max):
            raise ValueError(f"u = {u.tolist()} is at or beyond +-u_max = {u_max.tolist()}: the step is not "
                             f"differentiable there (saturation, eq. 4)")
        f = lambda xx, uu: fm.step(xx, uu, t, dt, comm_steps, phi)  # noqa: E731
        ev0 = fm.evaluations
        x_next = f(x, u)
        cols = []
        for j in range(x.size):
            d = np.zeros(x.size)
            d[j] = rel_step * max(abs(x[j]), 1.0)
            cols.append((f(x + d, u) - f(x - d, u)) / (2 * d[j]))
        Phi = np.array(cols).T
        cols = []
        for j in range(n):
            d = np.zeros(n)
            d[j] = hu[j]
            cols.append((f(x, u + d) - f(x, u - d)) / (2 * d[j]))
        Gamma = np.array(cols).T
        return {"Phi": Phi, "Gamma": Gamma, "x_next": x_next, "evaluations": fm.evaluations - ev0}
    finally:
        if own:
            fm.close()


def zoh_step_matrices(plant_sys, x, u, phi, t: float, dt: float, along=None):
    """ZOH discretisation (``control.sample_system``) of the python-control linearisation of the plant.

    ``along=None``: linearised at ``(x, u, phi)`` and discretised over ``dt`` -- the
    frozen-point model :func:`sampled_loop` uses.  ``along``: a sequence of m states
    at the midpoints of m equal sub-intervals of the step; the plant is linearised at
    each, discretised over dt/m, and the pieces are composed::

        Phi = Phi_m ... Phi_1,   Gamma = sum_i Phi_m ... Phi_{i+1} Gamma_i

    the transition matrices of the linearisation along the step's own trajectory
    (exponential midpoint rule, error O((dt/m)^2)), which is what the Jacobian of the
    nonlinear step equals.  Returns ``(Phi, Gamma)``.
    """
    import control as ct

    n = len(np.atleast_1d(u))
    uu = np.concatenate((np.asarray(u, float), np.asarray(phi, float) * np.ones(n)))
    pts, h = ([np.asarray(x, float)], dt) if along is None else ([np.asarray(p, float) for p in along], dt / len(along))
    m = pts[0].size
    Phi, Gam = np.eye(m), np.zeros((m, n))
    for xp in pts:
        lin = ct.linearize(plant_sys, xp, uu, t=t)
        Pd = ct.sample_system(ct.ss(np.asarray(lin.A, float), np.asarray(lin.B, float)[:, :n], np.eye(m),
                                    np.zeros((m, n))), h, method="zoh")
        Pa, Pb = np.asarray(Pd.A, float), np.asarray(Pd.B, float)
        Phi, Gam = Pa @ Phi, Pa @ Gam + Pb
    return Phi, Gam


def entrywise_relative_error(ref, other, floor: float = FMU_CHECK_FLOOR) -> dict:
    """max_ij |other_ij - ref_ij| / max(|ref_ij|, floor * max|ref|), with where it is reached.

    See :data:`FMU_CHECK_FLOOR` for the floor.
    """
    ref, other = np.asarray(ref, float), np.asarray(other, float)
    scale = float(np.abs(ref).max()) if ref.size else 0.0
    den = np.maximum(np.abs(ref), floor * scale) if scale > 0 else np.ones_like(ref)
    r = np.abs(other - ref) / den
    i = np.unravel_index(int(np.argmax(r)), r.shape)
    return {"max": float(r.max()), "entry": [int(v) for v in i], "ref": float(ref[i]), "other": float(other[i]),
            "matrix_max_abs": scale}


def fmu_linearization_check(plant_params, plant_fmu, x, u, t: float = 0.0, dt: float | None = None,
                            phi=None, segments: int = 32, comm_steps: int = 16, rel_step: float = 1e-4,
                            frozen_only: bool = False) -> dict:
    """Cross-check of the python-control linearisation against finite differences of a plant FMU.

    Three Jacobians of the step over ``dt`` (default: the FMU's Ts) from ``(x, u)``
    at time ``t``:

    * ``fmu``: the FMU's own step, one ``doStep(t, dt)`` (what a master does);
    * ``fmu_fine``: the same step in ``comm_steps`` doStep calls (the FMU's
      integrator with ``comm_steps`` times shorter substeps: its discretisation
      error is removed from the comparison);
    * the ZOH of the python-control linearisation, ``frozen`` at (x, u) -- the
      model :func:`analyze` uses -- and ``along`` the step (``segments``
      sub-intervals, linearised at the midpoint states of the fine FMU
      trajectory, see :func:`zoh_step_matrices`).

    Criterion (the check): ``along`` vs ``fmu_fine`` within :data:`FMU_CHECK_RTOL`
    entry-wise (:func:`entrywise_relative_error`, floor :data:`FMU_CHECK_FLOOR`) in
    Phi and Gamma.  At an equilibrium the step's trajectory does not move, the three
    linear models coincide and ``frozen`` vs ``fmu`` is held to the same tolerance.
    Away from one, ``frozen`` differs from the step's Jacobian by O(dt |dA/dt|) (the
    linearisation changes along the step): reported as ``frozen_vs_fmu``, with
    ``fmu_vs_fmu_fine`` (the FMU's integration error at dt), not part of the criterion.

    ``frozen_only``: only ``frozen`` vs ``fmu`` (for an equilibrium; much cheaper).

    Returns
    -------
    dict of plain data: ``t``, ``x``, ``u``, ``dt``, ``criterion``, the comparisons
    (each with ``Phi`` and ``Gamma`` results of :func:`entrywise_relative_error`),
    ``max_rel`` (of the check), ``passes``, ``params_mismatch``, ``time_s``.
    """
    t0 = _time.perf_counter()
    if isinstance(plant_params, (str, Path)):
        plant_params = load_plant(plant_params)
    own = not isinstance(plant_fmu, PlantFmu)
    fm = PlantFmu(plant_fmu) if own else plant_fmu
    try:
        n = plant_params.n
        if fm.n != n:
            raise ValueError(f"{fm.path.name} has {fm.n} joints, the plant {n}")
        mismatch = fmu_params_mismatch(plant_params, fm.params)
        dt = fm.ts if dt is None else float(dt)
        x, u = np.asarray(x, float), np.asarray(u, float)
        phi_in = np.zeros(n) if phi is None else np.asarray(phi, float)
        # the disturbance enters eq. (3) additively: it moves the trajectory, not the Jacobians at a state
        phi_tot = phi_in + make_disturbance(plant_params.disturbance, n)(t)
        psys = plant_nlsys(plant_params)

        J1 = fmu_step_jacobian(fm, x, u, dt, t, phi_in, 1, rel_step)
        frozen = zoh_step_matrices(psys, x, u, phi_tot, t, dt)
        out = {"fmu": fm.path.name, "t": float(t), "x": x.tolist(), "u": u.tolist(), "dt": dt,
               "params_mismatch": mismatch,
               "frozen_vs_fmu": _both(frozen, (J1["Phi"], J1["Gamma"]))}
        if frozen_only:
            check = out["frozen_vs_fmu"]
            out["criterion"] = (f"frozen-point ZOH vs one FMU doStep, entry-wise relative <= {FMU_CHECK_RTOL:g} "
                                f"(floor {FMU_CHECK_FLOOR:g} max|J|; valid at an equilibrium)")
        else:
            out.update(_along_comparisons(fm, psys, x, u, phi_in, phi_tot, t, dt, segments, comm_steps, rel_step,
                                          J1))
            check = out["along_vs_fmu_fine"]
            out["criterion"] = (f"ZOH of the linearisation along the step ({segments} segments) vs the FMU step in "
                                f"{comm_steps} doStep calls, entry-wise relative <= {FMU_CHECK_RTOL:g} "
                                f"(floor {FMU_CHECK_FLOOR:g} max|J|)")
        out["max_rel"] = max(check["Phi"]["max"], check["Gamma"]["max"])
        out["passes"] = bool(out["max_rel"] <= FMU_CHECK_RTOL and not mismatch)
        out["rel_step"] = rel_step
        out["time_s"] = _time.perf_counter() - t0
        return out
    finally:
        if own:
            fm.close()


def _both(ref, other) -> dict:
    """:func:`entrywise_relative_error` of Phi and of Gamma of two (Phi, Gamma) pairs."""
    return {"Phi": entrywise_relative_error(ref[0], other[0]),
            "Gamma": entrywise_relative_error(ref[1], other[1])}


def _along_comparisons(fm, psys, x, u, phi_in, phi_tot, t: float, dt: float, segments: int, comm_steps: int,
                       rel_step: float, J1: dict) -> dict:
    """The ZOH of the linearisation along the step vs the FMU's fine step (the check) and vs its one doStep."""
    Jf = fmu_step_jacobian(fm, x, u, dt, t, phi_in, comm_steps, rel_step)
    h = dt / segments
    mids, xc = [], fm.step(x, u, t, 0.5 * h, 1, phi_in)
    mids.append(xc)
    for i in range(1, segments):
        xc = fm.step(xc, u, t + (i - 0.5) * h, h, 1, phi_in)
        mids.append(xc)
    along = zoh_step_matrices(psys, x, u, phi_tot, t, dt, along=mids)
    return {"along_vs_fmu_fine": _both(along, (Jf["Phi"], Jf["Gamma"])),
            "fmu_vs_fmu_fine": _both((Jf["Phi"], Jf["Gamma"]), (J1["Phi"], J1["Gamma"])),
            "along_vs_fmu": _both(along, (J1["Phi"], J1["Gamma"])),
            "segments": segments, "comm_steps": comm_steps}


def fmu_check_along_run(plant_params, fmu_dir, rows, X, UA, ts, u_max, fmu_points, say) -> dict:
    """:func:`fmu_linearization_check` at rest and at a few unsaturated analysis points of the run."""
    path = Path(fmu_dir) / f"fjedr_plant_{plant_params.name}.fmu"
    base = {"fmu": str(path), "criterion": None, "tolerance": FMU_CHECK_RTOL, "floor": FMU_CHECK_FLOOR}
    if not path.is_file():
        return {**base, "skipped": f"no plant FMU {path.name} in {fmu_dir} (build it with build_fmu.py --out DIR)"}
    n = plant_params.n
    t0 = _time.perf_counter()
    with PlantFmu(path) as fm:
        mismatch = fmu_params_mismatch(plant_params, fm.params)
        if mismatch:
            return {**base, "skipped": "the FMU's parameters differ from the analysed plant's: " + "; ".join(mismatch)}
        if abs(fm.ts - ts) > 1e-12 * ts:
            say(f"note: the FMU's Ts is {fm.ts} s, the analysis' {ts} s; checking steps of {ts} s")
        ok = [i for i, p in enumerate(rows)
              if np.all(np.abs(UA[p["k"]]) < 0.99 * u_max) and not p["saturated"]]
        pick = [ok[int(j)] for j in np.unique(np.round(np.linspace(0, len(ok) - 1, fmu_points)).astype(int))] \
            if ok and fmu_points > 0 else []
        say(f"FMU cross-check of the plant linearisation on {path.name}: at rest and at {len(pick)} points")
        note_pts = (None if pick else "no analysis point with the command inside +-u_max: checked at rest only "
                    "(the step is not differentiable in u at the voltage limit)")
        checks = [{"where": "rest", **fmu_linearization_check(plant_params, fm, np.zeros(5 * n), np.zeros(n),
                                                              t=0.0, dt=ts, frozen_only=True)}]
        for i in pick:
            k = rows[i]["k"]
            checks.append({"where": "run", **fmu_linearization_check(plant_params, fm, X[k], UA[k], t=k * ts, dt=ts)})
    frozen = [max(c["frozen_vs_fmu"]["Phi"]["max"], c["frozen_vs_fmu"]["Gamma"]["max"]) for c in checks]
    return {**base, "criterion": checks[-1]["criterion"], "checks": checks,
            "max_rel": max(c["max_rel"] for c in checks), "passes": all(c["passes"] for c in checks),
            "frozen_point_max_rel": max(frozen), "time_s": _time.perf_counter() - t0, "points_note": note_pts,
            "note": ("max_rel: the python-control linearisation vs the FMU's step Jacobian (the check); "
                     "frozen_point_max_rel: the ZOH at the sample's state (the analysis's sampled plant) vs one FMU "
                     "doStep, which also contains the change of the linearisation along the step")}
