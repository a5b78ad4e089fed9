"""The LQG controller of :mod:`fjedr.core.lqg` running in the loop: flat feedforward and the observer-feedback step.

The design (parameters, linearisation, LQR, Kalman filter, gain schedule) is :mod:`fjedr.core.lqg`;
here the flat feedforward x_d(t), u_ff(t) of the nominal model along the reference
(:func:`feedforward`) and :class:`LqgController`, which applies the design each sample:
the Kalman update from the quantised angles, the command u = u_ff - K dx - phi_hat clipped to
+-u_max, conditional integration (anti-windup). Derivation: docs/lqg.md.
"""
from __future__ import annotations

import numpy as np

from .lqg import LqgDesign, LqgParams, design, scheduled_designs, schedule_variable
from .params import PlantParams, joint_vector
from .plant import Plant
from .reference import make_reference

__all__ = ["LqgController", "feedforward", "FD_STEP"]

FD_STEP = 2e-3
"""Time step h (s) of the central differences of the inverse dynamics along the reference (:func:`feedforward`)."""


def _inverse_dynamics(rigid, theta, dtheta, ddtheta) -> np.ndarray:
    """tau_s = D(theta) ddtheta + C(theta, dtheta) dtheta + g(theta), eq. (1), N*m."""
    return (np.asarray(rigid.D(theta)) @ ddtheta + np.asarray(rigid.C(theta, dtheta)) @ dtheta
            + np.asarray(rigid.g(theta)))


def feedforward(plant: Plant, ref, t: float, h: float = FD_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Flat feedforward of the nominal model along theta_d(t): (x_d (5n,), u_ff (n,) in V).

    From eq. (1) the spring torque tau_s,d = D theta_d'' + C theta_d' + g(theta_d); then
    theta_md = (theta_d + K^-1 tau_s,d) / r, from eq. (2)
    i_ad = (J theta_md'' + B theta_md' + r tau_s,d) / Km, from eq. (3)
    u_ff = La i_ad' + Ra i_ad + Kb theta_md'.  theta_d, theta_d', theta_d'' are the reference's
    own (analytic); the derivatives of tau_s,d and theta_d''' are 5-point central
    differences with step h (s) along the analytic reference (truncation O(h^4) for the
    first two, O(h^2) for the third).
    """
    n = plant.n
    taus, dd = [], []
    for s in (-2, -1, 0, 1, 2):
        th, dth, ddth = (joint_vector(a, n) for a in ref(t + s * h))
        taus.append(_inverse_dynamics(plant.rigid, th, dth, ddth))
        dd.append(ddth)
        if s == 0:
            th_d, dth_d, ddth_d = th, dth, ddth
    f = np.array(taus)
    tau = f[2]
    dtau = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * h)
    ddtau = (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * h * h)
    dddtau = (-f[0] + 2 * f[1] - 2 * f[3] + f[4]) / (2 * h ** 3)
    a = np.array(dd)
    dddth_d = (a[0] - 8 * a[1] + 8 * a[3] - a[4]) / (12 * h)
    Kinv, r = 1.0 / plant.K, plant.r
    thm = (th_d + Kinv * tau) / r
    dthm = (dth_d + Kinv * dtau) / r
    ddthm = (ddth_d + Kinv * ddtau) / r
    dddthm = (dddth_d + Kinv * dddtau) / r
    ia = (plant.J * ddthm + plant.B * dthm + r * tau) / plant.Km
    dia = (plant.J * dddthm + plant.B * ddthm + r * dtau) / plant.Km
    u_ff = plant.La * dia + plant.Ra * ia + plant.Kb * dthm
    return np.concatenate([th_d, dth_d, thm, dthm, ia]), u_ff


# --------------------------------------------------------------------------- controller
_INPUTS = ("theta", "theta_m")


class LqgController:
    """Discrete LQG with flat feedforward; same interface as :class:`fjedr.baseline.BaselineController`.

    Parameters
    ----------
    params : LqgParams
    n : int
        Number of joints.
    ts : float
        Sample time, s.
    r, u_max : float or sequence
        Transmission ratio and the clipping level of the command (V) of the plant the
        controller is configured for.
    nominal : PlantParams
        The nominal plant the design uses (:func:`nominal_plant`).
    delay : int, optional
        Overrides ``params.delay``: the loop delay the design models (0 or 1 sample).

    At sample k (docs/lqg.md): predict chi_k|k-1 = A_chi chi_k-1|k-1 + B_chi v_k-1, correct
    with y_k = (theta, theta_m) - (theta_d, theta_md), command
    u_k = u_ff + phi_hat - K_lqr [dx_hat, z (, q)] clipped to +-u_max, then
    z += Ts (theta_hat - theta_d) unless the clipped command would push it further.
    """

    def __init__(self, params: LqgParams, n: int, ts: float, r, u_max, nominal: PlantParams,
                 delay: int | None = None):
        self.params, self.n, self.ts = params, n, float(ts)
        self.u_max = joint_vector(u_max, n)
        self.r = joint_vector(r, n)
        self.nominal = nominal
        self._model = Plant(nominal)
        self.design = design(params, nominal, ts, delay)
        self.delay = self.design.delay
        self.reference = make_reference(params.reference, n)
        self._sigma, self.designs = scheduled_designs(params, nominal, ts, delay)
        self._mats = [self._matrices(d) for d in self.designs]
        self.reset()

    @staticmethod
    def _matrices(d: LqgDesign) -> dict:
        nx, n = d.Ad.shape[0], d.n
        return {"A_chi": d.A_chi, "B_chi": d.B_chi, "C_chi": d.C_chi, "L": d.L, "Nx": d.Nx, "Nu": d.Nu,
                "Kx": d.K_lqr[:, :nx], "Kz": d.K_lqr[:, nx:nx + n], "Kq": d.K_lqr[:, nx + n:]}

    def _scheduled(self, theta_d) -> dict:
        """The design matrices at theta_d: linear interpolation between the two nearest design points."""
        if len(self._mats) == 1:
            return self._mats[0]
        s = schedule_variable(self.params.reference, self.n, theta_d)
        j = min(int(np.searchsorted(self._sigma, s, side="right")) - 1, len(self._sigma) - 2)
        w = (s - self._sigma[j]) / (self._sigma[j + 1] - self._sigma[j])
        a, b = self._mats[j], self._mats[j + 1]
        return {k: (1.0 - w) * a[k] + w * b[k] for k in a}

    def reset(self) -> None:
        """Before the first sample: no estimate yet, integral 0, no command held."""
        n = self.n
        self._k = 0
        self._chi = np.zeros(self.design.A_chi.shape[0])   # posterior [dx_hat, phi_hat (, tau_hat)], last sample
        self._v = np.zeros(n)             # applied voltage minus u_ff over the last interval, V
        self._z = np.zeros(n)             # integral of the link error, rad*s
        self._cmd_prev = np.zeros(n)      # delay 1: the command applied over the coming interval, V
        self._diag: dict = {}

    def _check(self, name: str, val) -> np.ndarray:
        a = np.asarray(val, float).reshape(-1)
        if a.size != self.n:
            raise ValueError(f"step: input {name!r} must have {self.n} entries, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"step: input {name!r} is not finite: {a.tolist()!r}")
        return a

    def step(self, t, theta, theta_m, dtheta=None, theta_d=None, dtheta_d=None, ddtheta_d=None):
        """One sample: the clipped command u (n,) in V for the measured angles (rad) at t (s).

        ``dtheta`` is ignored (the filter estimates the velocities).  The feedforward
        needs the built-in reference: a given ``theta_d`` must match it (it is used for
        the error only).  A non-finite input raises ValueError naming it; the state is
        then unchanged.
        """
        theta, theta_m = self._check("theta", theta), self._check("theta_m", theta_m)
        n, ts = self.n, self.ts
        x_d, _ = feedforward(self._model, self.reference, t)
        d = self._scheduled(x_d[:n])
        th_d = x_d[:n] if theta_d is None else self._check("theta_d", theta_d)
        _, u_ff_now = feedforward(self._model, self.reference, t + 0.5 * ts)       # held over [t_k, t_k+1]
        u_ff_cmd = u_ff_now if not self.delay else feedforward(self._model, self.reference, t + 1.5 * ts)[1]
        y = np.concatenate([theta - x_d[:n], theta_m - x_d[2 * n:3 * n]])
        if self._k == 0:   # first sample: the measured angles, at rest, no disturbance
            prior = np.zeros(self._chi.size)
            prior[:n], prior[2 * n:3 * n] = y[:n], y[n:]
            prior[n:2 * n], prior[3 * n:5 * n] = -x_d[n:2 * n], -x_d[3 * n:5 * n]
        else:
            prior = d["A_chi"] @ self._chi + d["B_chi"] @ self._v
        chi = prior + d["L"] @ (y - d["C_chi"] @ prior)
        dx_hat, d_hat = chi[:5 * n], chi[5 * n:]
        phi_hat, u_d = d_hat[:n], d["Nu"] @ d_hat
        du = -d["Kx"] @ (dx_hat - d["Nx"] @ d_hat) - d["Kz"] @ self._z
        if self.delay:   # q: what the held command applies over [t_k, t_k+1], net of the compensation
            du = du - d["Kq"] @ (self._cmd_prev - u_ff_now - u_d)
        u_unsat = u_ff_cmd + du + u_d
        if not np.all(np.isfinite(u_unsat)):
            raise ValueError("step: the command u is not finite although every input is (numeric overflow)")
        cmd = np.minimum(np.maximum(u_unsat, -self.u_max), self.u_max)
        dz = ts * dx_hat[:n]
        if self.params.anti_windup:
            excess = u_unsat - cmd
            push = -d["Kz"] @ dz
            if np.any((excess != 0) & (push * excess > 0)):
                dz = np.zeros(n)
        applied = cmd if not self.delay else self._cmd_prev
        self._v = applied - u_ff_now
        self._chi = chi
        self._z = self._z + dz
        if self.delay:
            self._cmd_prev = cmd
        self._k += 1
        self._diag = {"theta_d": th_d, "e": theta - th_d, "theta_md": x_d[2 * n:3 * n], "u_ff": u_ff_cmd,
                      "phi_hat": phi_hat, "e_int": self._z.copy(), "u_unsat": u_unsat}
        if d_hat.size > n:
            self._diag["tau_hat"] = d_hat[n:]
        return cmd

    def diagnostics(self) -> dict:
        """Signals of the last step: theta_d, e, theta_md, u_ff, phi_hat (V), e_int (rad*s), u_unsat,
        and tau_hat (N*m, the link-torque estimate) when the design has one."""
        return self._diag

    def get_state(self) -> dict:
        """The whole internal state as JSON-safe plain data."""
        return {"kind": "fjedr.LqgController", "version": 1, "n": self.n, "ts": self.ts, "delay": self.delay,
                "k": self._k, "chi": self._chi.tolist(), "v": self._v.tolist(), "z": self._z.tolist(),
                "cmd_prev": self._cmd_prev.tolist(),
                "diag": {k: np.asarray(v).tolist() for k, v in self._diag.items()}}

    def set_state(self, s: dict) -> None:
        """Restore a state from :meth:`get_state` (continuation is bit-identical)."""
        try:
            if s.get("kind") != "fjedr.LqgController" or s.get("version") != 1:
                raise ValueError("not an LqgController state (version 1)")
            if s["n"] != self.n or float(s["ts"]) != self.ts or s["delay"] != self.delay:
                raise ValueError(f"state is for n={s['n']}, ts={s['ts']}, delay={s['delay']}; controller has "
                                 f"n={self.n}, ts={self.ts}, delay={self.delay}")
            vals = {k: np.array(s[k], float) for k in ("chi", "v", "z", "cmd_prev")}
            shapes = {"chi": self._chi.shape, "v": (self.n,), "z": (self.n,), "cmd_prev": (self.n,)}
            for k, shape in shapes.items():
                if vals[k].shape != shape:
                    raise ValueError(f"{k} has shape {vals[k].shape}, expected {shape}")
            k_ = int(s["k"])
            diag = {k: np.array(v, float) for k, v in s["diag"].items()}
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"invalid LqgController state: {exc!r}") from None
        self._chi, self._v, self._z, self._cmd_prev = (vals[k] for k in ("chi", "v", "z", "cmd_prev"))
        self._k, self._diag = k_, diag
