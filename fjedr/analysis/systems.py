"""An analysis as python-control objects: the linearised plant, controller and loops at any analysed time.

:func:`analysis_of` runs :func:`fjedr.analysis.analyze` and keeps what it needs to
linearise again at each analysed sample.  The :class:`Analysis` it returns is the
JSON data of ``analyze`` (a read-only mapping) plus ``control.StateSpace`` systems:

============================  ============================================================
``plant(t)``                  eqs. (1)-(3) at the run's state; in ``u[i], phi[i]``
``controller(t)``             the continuous controller model; in ``theta[i], theta_m[i]``
``loop(t)``                   the closed loop: in ``phi[i], d_u[i], r[i]`` (break point ``u``)
``loop_transfer(t)``          L = -K P, the loop cut at ``u`` (``control.stability_margins``)
``sampled_loop(t)``           ZOH plant with the discrete step map, dt = Ts; in ``d_u[i]``
``sampled_loop_transfer(t)``  L of the sampled loop, dt = Ts
============================  ============================================================

Times are those of ``times`` (the analysed samples); a time within half a sample of
one selects it.  With ``weights="adaptive"`` the systems keep the FAT weight states
(the decoupled weight modes are not removed, unlike the JSON's eigenvalues and margins).
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .models import basis_at, closed_loop, controller_nlsys, controller_op, open_loop, signal_names
from .run import RunContext, analyze_with_run
from .sampled import sampled_loop

__all__ = ["Analysis", "analysis_of"]


def analysis_of(plant, controller="fat", **kwargs) -> "Analysis":
    """:func:`fjedr.analysis.analyze` with its python-control systems; keyword arguments as there."""
    data, result, context = analyze_with_run(plant, controller, **kwargs)
    return Analysis(data, result, context)


class Analysis(Mapping):
    """The result of an analysis: its JSON data as a mapping, the run, and python-control systems.

    Attributes
    ----------
    data : dict
        What :func:`fjedr.analysis.analyze` returns (``analysis["verdict"]`` is ``analysis.data["verdict"]``).
    result : fjedr.sim.loop.Result
        The analysed in-process run.
    times : ndarray
        The analysed times, s.
    ts : float
        Sample time, s.
    """

    def __init__(self, data: dict, result, context: RunContext):
        self.data, self.result, self._c = data, result, context
        self.times = np.array([p["t"] for p in data["points"]], float)
        self.ts = float(context.ts)
        self._ref_ctrl_sys = None

    # ---------------------------------------------------------------- mapping of the JSON data
    def __getitem__(self, key):
        return self.data[key]

    def __iter__(self):
        return iter(self.data)

    def __len__(self):
        return len(self.data)

    def __repr__(self):
        return (f"<Analysis of {self.data['controller']} on {self.data['plant']}: {len(self.times)} points, "
                f"{self.data['verdict']}>")

    # ---------------------------------------------------------------- one analysed sample
    def _sample(self, t: float):
        """The analysed sample nearest to t: (k, record); ValueError if t is not an analysed time."""
        i = int(np.argmin(np.abs(self.times - t)))
        if abs(self.times[i] - t) > 0.5 * self.ts:
            raise ValueError(f"t = {t} s is not an analysed time (analysed: {self.times.size} times from "
                             f"{self.times[0]:g} to {self.times[-1]:g} s, see Analysis.times)")
        k = int(self.data["points"][i]["k"])
        return k, self._c.records[k]

    def _weights(self) -> str:
        return self._c.models.weights if self.data["controller_kind"] == "fat" else "frozen"

    def _controller_point(self, rec):
        """(x_ctrl, params, u_ctrl_in) of the continuous controller matching the discrete one at rec."""
        ctrl, sys = self._c.ctrl, self._c.models.ctrl_sys
        xc, params = controller_op(ctrl, rec["state"], rec["diag"], rec["theta"], self._weights())
        uc = [rec["theta"], rec["theta_m"]] + ([rec["dtheta"]] if "dtheta[1]" in sys.input_labels else [])
        return xc, params, np.concatenate(uc)

    def _linearize(self, sys, x, u, t, params=None, name=None):
        import control as ct

        return ct.linearize(sys, x, u, t=t, params=params or {}, copy_names=True, name=name or sys.name)

    # ---------------------------------------------------------------- continuous-time systems
    def plant(self, t: float):
        """The plant linearised at the run's state at t: ``StateSpace``, inputs ``u[i], phi[i]``."""
        k, rec = self._sample(t)
        c = self._c
        return self._linearize(c.models.plant_sys, c.X[k], np.concatenate((c.UA[k], c.phi(rec["t"]))), rec["t"])

    def controller(self, t: float):
        """The continuous controller model linearised at t: ``StateSpace``, output ``u[i]`` (V)."""
        _, rec = self._sample(t)
        xc, params, uc = self._controller_point(rec)
        return self._linearize(self._c.models.ctrl_sys, xc, uc, rec["t"], params)

    def loop(self, t: float):
        """The closed loop linearised at t (:func:`fjedr.analysis.closed_loop`): inputs ``phi, d_u, r``."""
        k, rec = self._sample(t)
        c = self._c
        if self._ref_ctrl_sys is None:
            self._ref_ctrl_sys = controller_nlsys(c.ctrl, weights=self._weights(), reference_input=True)
        sys = closed_loop(c.models.plant_sys, self._ref_ctrl_sys)
        xc, params, _ = self._controller_point(rec)
        n = c.plant_params.n
        u = np.concatenate((c.phi(rec["t"]), np.zeros(2 * n)))
        return self._linearize(sys, np.concatenate((c.X[k], xc)), u, rec["t"], params)

    def loop_transfer(self, t: float):
        """L = -K P at t, the loop cut at the plant voltage ``u``; closed loop 1 + L (python-control's convention)."""
        import control as ct

        k, rec = self._sample(t)
        c = self._c
        n = c.plant_params.n
        xc, params, _ = self._controller_point(rec)
        ol = self._linearize(open_loop(c.models.plant_sys, c.models.ctrl_sys), np.concatenate((c.X[k], xc)),
                             np.concatenate((c.UA[k], c.phi(rec["t"]))), rec["t"], params)
        i_u = [ol.input_labels.index(s) for s in signal_names("u", n)]
        o_u = [ol.output_labels.index(s) for s in signal_names("u_ctrl", n)]
        A, B, C, D = (np.asarray(m, float) for m in (ol.A, ol.B, ol.C, ol.D))
        return ct.ss(A, B[:, i_u], -C[o_u], -D[np.ix_(o_u, i_u)], inputs=signal_names("u", n),
                     outputs=signal_names("u_ret", n), states=ol.state_labels, name="L")

    # ---------------------------------------------------------------- sampled-data systems
    def _sampled(self, t: float) -> dict:
        k, rec = self._sample(t)
        P = self.plant(t)
        n = self._c.plant_params.n
        ny = self._c.models.ctrl_sys.ninputs
        z = basis_at(self._c.ctrl, rec["t"]) if self._weights() == "adaptive" else None
        sd = sampled_loop(self._c.ctrl, rec, np.asarray(P.A, float), np.asarray(P.B, float)[:, :n],
                          np.asarray(P.C, float)[:ny], self.ts, self._weights(), z, reduce=False)
        sd["Cy"], sd["y_names"] = np.asarray(P.C, float)[:ny], list(P.output_labels[:ny])
        return sd

    def sampled_loop(self, t: float):
        """The sampled closed loop at t, ``StateSpace`` with dt = Ts: input ``d_u[i]`` (V, held over the sample).

        States [plant; controller step map]; A is the loop matrix M of
        :func:`fjedr.analysis.sampled_loop` (its spectral radius is the JSON's).  Outputs the
        controller's inputs and ``u[i]`` = u_ctrl + d_u (V).
        """
        import control as ct

        sd = self._sampled(t)
        n = self._c.plant_params.n
        Cy, Hc, Hy = sd["Cy"], sd["H_c"], sd["H_y"]
        nc = sd["F_c"].shape[0]
        B = np.vstack([sd["Gamma"], np.zeros((nc, n))])
        C = np.vstack([np.hstack([Cy, np.zeros((Cy.shape[0], nc))]), np.hstack([Hy @ Cy, Hc])])
        D = np.vstack([np.zeros((Cy.shape[0], n)), np.eye(n)])
        return ct.ss(sd["M"], B, C, D, self.ts, inputs=signal_names("d_u", n), outputs=sd["y_names"] +
                     signal_names("u", n), name="sampled_loop")

    def sampled_loop_transfer(self, t: float):
        """L of the sampled loop at t, cut at the held voltage: ``StateSpace`` with dt = Ts, closed loop 1 + L."""
        import control as ct

        sd = self._sampled(t)
        n = self._c.plant_params.n
        Cy, Phi, Fc, Fy = sd["Cy"], sd["Phi"], sd["F_c"], sd["F_y"]
        A = np.block([[Phi, np.zeros((Phi.shape[0], Fc.shape[0]))], [Fy @ Cy, Fc]])
        B = np.vstack([sd["Gamma"], np.zeros((Fc.shape[0], n))])
        C = -np.hstack([sd["H_y"] @ Cy, sd["H_c"]])
        return ct.ss(A, B, C, np.zeros((n, n)), self.ts, inputs=signal_names("u", n),
                     outputs=signal_names("u_ret", n), name="L_sampled")
