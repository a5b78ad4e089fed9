"""Model-based peer: a discrete LQG designed from the nominal plant model (``--controller lqg``).

What an engineer who has the model of eqs. (1)-(3) builds (derivation: docs/lqg.md):

* **flat feedforward**: from the reference theta_d(t) and the nominal model, the state
  x_d(t) = [theta_d, dtheta_d, theta_md, dtheta_md, i_ad] and the voltage u_ff(t) that
  make the nominal plant follow theta_d exactly (:func:`feedforward`);
* **linearisation** of eqs. (1)-(3) about rest at the reference's mean angle theta_0
  (gravity slope dg/dtheta at theta_0, C = 0 at rest), discretised with a zero-order
  hold at the sample time Ts (:func:`linearize`, ``control.c2d``);
* **LQR** (``control.dlqr``) on the error dx = x - x_d, augmented with the integral of
  the link error and, with ``delay = 1``, the command held for one sample
  (:func:`augment`, :func:`design_lqr`);
* a **steady-state Kalman filter** (``control.dlqe``) on dx and a random-walk voltage
  disturbance phi_hat (the phi of eq. 3), from the quantised angles theta, theta_m; the
  estimate is subtracted from the command; optionally (``q_tau > 0``) a random-walk
  link torque tau_d (an unmodelled load, e.g. a payload's gravity), compensated by its
  static target (:func:`disturbance_targets`); the filter is fed the applied (clipped)
  voltage (:func:`design_kalman`);
* saturation by clipping to +-u_max, with conditional integration (anti-windup).

Every gain comes from the nominal plant file named by the preset's ``model`` key,
never from the plant being controlled; only the clipping level u_max (the amplifier
the controller is configured for) and the transmission ratio r come from the plant
it is built for, as for the FAT and baseline controllers.
"""
from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from .params import ParamError, PlantParams, from_mapping, joint_vector, load_plant, param, table
from .plant import Plant
from .reference import ReferenceParams

__all__ = ["LqgParams", "LqgDesign", "load_lqg", "operating_angle", "linearize", "augment",
           "lqr_weights", "design_lqr", "design_kalman", "disturbance_targets", "design", "scheduled_designs", "schedule_points",
           "schedule_variable", "plant_model", "closed_loop_matrix", "disturbance_gain"]

# --------------------------------------------------------------------------- parameters
@dataclasses.dataclass(frozen=True)
class LqgParams:
    """Design parameters of the LQG controller; per-joint scales broadcast from scalars.

    The LQR weights follow Bryson's rule: each state or input is weighted by one over
    the square of the largest value that is acceptable for it.
    """

    model: str = param("-", "nominal plant file the design uses: a shipped model name or a TOML path "
                       "relative to the preset", rule="path")
    e_max: tuple = param("rad", "LQR scale of the link error theta - theta_d", rule="positive",
                         vector="broadcast", default=0.01)
    de_max: tuple = param("rad/s", "LQR scale of the link velocity error", rule="positive", vector="broadcast",
                          default=0.5)
    twist_max: tuple = param("rad", "LQR scale of the spring-twist error r theta_m - theta (link side)",
                             rule="positive", vector="broadcast", default=0.1)
    dtheta_m_max: tuple = param("rad/s", "LQR scale of the motor velocity error (motor side of r)",
                                rule="positive", vector="broadcast", default=5.0)
    z_max: tuple = param("rad*s", "LQR scale of the integral of the link error", rule="positive",
                         vector="broadcast", default=0.01)
    u_scale: tuple = param("V", "LQR scale of the feedback voltage", rule="positive", vector="broadcast",
                           default=12.0)
    sigma_theta: tuple = param("rad", "Kalman: standard deviation of the link angle measurement",
                               rule="positive", vector="broadcast", default=4.2e-4)
    sigma_theta_m: tuple = param("rad", "Kalman: standard deviation of the motor angle measurement "
                                 "(motor side of r)", rule="positive", vector="broadcast", default=4.2e-4)
    w_tau: tuple = param("N*m", "Kalman: standard deviation of an unmodelled link torque, held over a sample",
                         rule="nonnegative", vector="broadcast", default=0.05)
    w_tau_m: tuple = param("N*m", "Kalman: standard deviation of an unmodelled motor torque (motor side), "
                           "held over a sample", rule="nonnegative", vector="broadcast", default=0.0)
    q_phi: tuple = param("V/s^0.5", "Kalman: random-walk intensity of the voltage disturbance phi "
                         "(variance q_phi^2 Ts per sample)", rule="positive", vector="broadcast", default=20.0)
    q_tau: tuple = param("N*m/s^0.5", "Kalman: random-walk intensity of a link-torque disturbance tau_d "
                         "(variance q_tau^2 Ts per sample); 0 = no such state", rule="nonnegative",
                         vector="broadcast", default=0.0)
    schedule: int = param("", "design points along the reference's range, gains interpolated linearly in "
                          "between (1 = one design at the mean angle)", rule="int>=1", default=1)
    delay: float = param("", "samples between a command and its application the design models: 0, or 1 for a "
                         "Jacobi co-simulation master (a state holding the last command)", rule="nonnegative",
                         default=0.0)
    anti_windup: bool = param("-", "freeze the integral of the link error while the clipped command would "
                              "push it further", rule="bool", default=True)
    name: str = param("-", "preset name", rule="text", default="lqg")
    description: str = param("-", "free text", rule="text", default="")
    reference: ReferenceParams = table(ReferenceParams, "built-in reference trajectory ([reference] table)")

    def validate(self, file=None, n: int | None = None) -> "LqgParams":
        """Check what single-key rules cannot: the delay is 0 or 1, vector lengths, a non-external reference."""
        if self.delay not in (0.0, 1.0):
            raise ParamError(file, "delay", self.delay, "must be 0 or 1 (samples of loop delay the design models)")
        for f in dataclasses.fields(self):
            val = getattr(self, f.name)
            if f.metadata.get("vector") and n is not None and isinstance(val, tuple) and len(val) not in (1, n):
                raise ParamError(file, f.name, val, f"must have length n = {n} (one entry per joint)")
        if self.reference.kind == "external":
            raise ParamError(file, "reference.kind", "external", "the LQG's flat feedforward needs theta_d and its "
                             "derivatives in advance: use a built-in reference (sinusoid or quintic)")
        return self


def load_lqg(data, n: int, file=None) -> LqgParams:
    """Validate an LQG table (``reference`` may be a sub-table); ``file`` names it in errors."""
    return from_mapping(LqgParams, data, file=file, n=n).validate(file=file, n=n)


def nominal_plant(p: LqgParams, n: int, file=None) -> PlantParams:
    """The nominal plant of the design: ``p.model`` relative to the preset's folder, else a shipped name."""
    cand = Path(file).parent / p.model if file else None
    try:
        plant = load_plant(cand if cand is not None and cand.is_file() else p.model)
    except ParamError as exc:
        raise ParamError(file, "model", p.model, f"the nominal plant file cannot be loaded ({exc})") from None
    if plant.n != n:
        raise ParamError(file, "model", p.model, f"has n = {plant.n} joints; the plant to control has {n}")
    return plant


# --------------------------------------------------------------------------- design (pure functions)
def operating_angle(ref: ReferenceParams, n: int) -> np.ndarray:
    """theta_0 (rad, (n,)): the mean angle of the reference, where the model is linearised.

    Sinusoid: its offset; quintic: the mid-point (q0 + q1) / 2.
    """
    if ref.kind == "quintic":
        return 0.5 * (joint_vector(ref.q0, n) + joint_vector(ref.q1, n))
    return joint_vector(ref.offset, n)


def schedule_points(ref: ReferenceParams, n: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Design angles along the reference: theta_0 + sigma a for sigma in linspace(-1, 1, count).

    a (rad, (n,)) is the reference's half range (sinusoid: its amplitude; quintic:
    (q1 - q0) / 2).  Returns (sigma (count,), angles (count, n)); count = 1: sigma = 0.
    """
    th0 = operating_angle(ref, n)
    a = 0.5 * (joint_vector(ref.q1, n) - joint_vector(ref.q0, n)) if ref.kind == "quintic" else joint_vector(ref.amplitude, n)
    sigma = np.zeros(1) if count == 1 else np.linspace(-1.0, 1.0, count)
    return sigma, th0 + sigma[:, None] * a


def schedule_variable(ref: ReferenceParams, n: int, theta_d) -> float:
    """sigma in [-1, 1] of theta_d: its least-squares position theta_0 + sigma a on the scheduling line."""
    th0 = operating_angle(ref, n)
    a = 0.5 * (joint_vector(ref.q1, n) - joint_vector(ref.q0, n)) if ref.kind == "quintic" else joint_vector(ref.amplitude, n)
    aa = float(a @ a)
    return 0.0 if aa == 0.0 else float(np.clip(a @ (np.asarray(theta_d, float) - th0) / aa, -1.0, 1.0))


def gravity_slope(rigid, theta0, h: float = 1e-6) -> np.ndarray:
    """G_0 = dg/dtheta at theta0 (N*m/rad, (n, n)), by central differences of g."""
    n = theta0.size
    G = np.empty((n, n))
    for j in range(n):
        dq = np.zeros(n)
        dq[j] = h
        G[:, j] = (np.asarray(rigid.g(theta0 + dq)) - np.asarray(rigid.g(theta0 - dq))) / (2 * h)
    return G


def linearize(plant: Plant, theta0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous linearisation of eqs. (1)-(3) about rest at link angle theta0.

    State dx = [theta, dtheta, theta_m, dtheta_m, i_a] - x_0 (5n), input du (V)::

        D_0 ddtheta   = K (r theta_m - theta) - G_0 theta + tau
        J ddtheta_m   = Km i_a - B dtheta_m - r K (r theta_m - theta) + tau_m
        La di_a       = u - phi - Ra i_a - Kb dtheta_m

    with D_0 = D(theta0), G_0 = dg/dtheta(theta0) (C(theta, dtheta) dtheta has zero slope
    at rest).  Returns (A (5n, 5n), B (5n, n) for u, E (5n, 2n) for the torques
    [tau (link, N*m), tau_m (motor side, N*m)]).
    """
    n = plant.n
    th0 = joint_vector(theta0, n)
    Dinv = np.linalg.inv(np.asarray(plant.rigid.D(th0), float))
    G0 = gravity_slope(plant.rigid, th0)
    K, J, B, r, Km, Kb, La, Ra = (np.diag(getattr(plant, k)) for k in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra"))
    I, Z = np.eye(n), np.zeros((n, n))
    Jinv, Lainv = np.linalg.inv(J), np.linalg.inv(La)
    A = np.block([
        [Z, I, Z, Z, Z],
        [-Dinv @ (K + G0), Z, Dinv @ K @ r, Z, Z],
        [Z, Z, Z, I, Z],
        [Jinv @ r @ K, Z, -Jinv @ r @ r @ K, -Jinv @ B, Jinv @ Km],
        [Z, Z, Z, -Lainv @ Kb, -Lainv @ Ra],
    ])
    Bu = np.vstack([Z, Z, Z, Z, Lainv])
    E = np.vstack([np.hstack([Z, Z]), np.hstack([Dinv, Z]), np.hstack([Z, Z]), np.hstack([Z, Jinv]),
                   np.hstack([Z, Z])])
    return A, Bu, E


def discretize(A, B, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation at ts (s) with ``control.c2d``: (Ad, Bd)."""
    import control as ct

    sysd = ct.c2d(ct.ss(A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], B.shape[1]))), ts, method="zoh")
    return np.asarray(sysd.A), np.asarray(sysd.B)


def augment(Ad, Bd, ts: float, n: int, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """The LQR model: dx (5n), the link-error integral z (n, rad*s), and with delay = 1 the held command q (n, V).

    z_{k+1} = z_k + Ts (theta_k - theta_d,k); delay 0: dx_{k+1} = Ad dx_k + Bd du_k;
    delay 1: dx_{k+1} = Ad dx_k + Bd q_k, q_{k+1} = du_k.  Returns (Aa, Ba).
    """
    nx = Ad.shape[0]
    Ct = np.hstack([np.eye(n), np.zeros((n, nx - n))])
    Aa = np.block([[Ad, np.zeros((nx, n))], [ts * Ct, np.eye(n)]])
    Ba = np.vstack([Bd, np.zeros((n, n))])
    if delay:
        m = Aa.shape[0]
        Aa = np.block([[Aa, Ba], [np.zeros((n, m)), np.zeros((n, n))]])
        Ba = np.vstack([np.zeros((m, n)), np.eye(n)])
    return Aa, Ba


def lqr_weights(p: LqgParams, n: int, r, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Bryson weights (Q, R) of the augmented LQR model of :func:`augment`.

    x^T Q x = sum_j e_j^2/e_max^2 + de_j^2/de_max^2 + (r theta_m - theta)_j^2/twist_max^2
    + dtheta_m,j^2/dtheta_m_max^2 + z_j^2/z_max^2; u^T R u = sum_j du_j^2/u_scale^2.
    """
    I, Z = np.eye(n), np.zeros((n, n))
    r = np.diag(joint_vector(r, n))
    rows = [np.hstack([I, Z, Z, Z, Z, Z]),                      # theta
            np.hstack([Z, I, Z, Z, Z, Z]),                      # dtheta
            np.hstack([-I, Z, r, Z, Z, Z]),                     # twist r theta_m - theta
            np.hstack([Z, Z, Z, I, Z, Z]),                      # dtheta_m
            np.hstack([Z, Z, Z, Z, Z, I])]                      # z
    scales = [p.e_max, p.de_max, p.twist_max, p.dtheta_m_max, p.z_max]
    Q = sum(M.T @ np.diag(1.0 / joint_vector(s, n) ** 2) @ M for M, s in zip(rows, scales))
    if delay:
        Q = np.block([[Q, np.zeros((6 * n, n))], [np.zeros((n, 6 * n)), np.zeros((n, n))]])
    R = np.diag(1.0 / joint_vector(p.u_scale, n) ** 2)
    return Q, R


def design_lqr(Aa, Ba, Q, R) -> np.ndarray:
    """State-feedback gain K_lqr (n, m) of ``control.dlqr``: du = -K_lqr xi."""
    import control as ct

    K, _, _ = ct.dlqr(Aa, Ba, Q, R)
    return np.asarray(K)


def design_kalman(Ad, Bd, Ed_tau, p: LqgParams, n: int, ts: float):
    """Steady-state Kalman filter on chi = [dx (5n), d] from y = [theta, theta_m].

    d = [phi (n)] or, with ``q_tau > 0``, [phi (n), tau_d (n)].  Model::

        dx_k+1  = Ad dx_k + Bd (v_k - phi_k) + E_link tau_d,k + Ed_tau w_tau,k
        d_k+1   = d_k + w_d,k
        y_k     = [theta_k, theta_m,k] + noise

    v_k the applied voltage minus u_ff; E_link the link-torque column block of Ed_tau.
    Covariances: w_tau diag(w_tau^2, w_tau_m^2); w_d diag(q_phi^2, q_tau^2) Ts; noise
    diag(sigma_theta^2, sigma_theta_m^2).  Gains from ``control.dlqe``'s a-priori
    covariance P: the filtered (current) estimator gain L = P C^T (C P C^T + R)^-1.
    Returns (A_chi, B_chi, C_chi, L).
    """
    import control as ct

    nx = Ad.shape[0]
    torque = bool(np.any(joint_vector(p.q_tau, n) > 0))
    Bdist = np.hstack([-Bd, Ed_tau[:, :n]]) if torque else -Bd
    nd = Bdist.shape[1]
    Ach = np.block([[Ad, Bdist], [np.zeros((nd, nx)), np.eye(nd)]])
    Bch = np.vstack([Bd, np.zeros((nd, n))])
    Cch = np.zeros((2 * n, nx + nd))
    Cch[:n, :n] = np.eye(n)
    Cch[n:, 2 * n:3 * n] = np.eye(n)
    G = np.block([[Ed_tau, np.zeros((nx, nd))], [np.zeros((nd, 2 * n)), np.eye(nd)]])
    qd = [joint_vector(p.q_phi, n) ** 2 * ts] + ([joint_vector(p.q_tau, n) ** 2 * ts] if torque else [])
    QN = np.diag(np.concatenate([joint_vector(p.w_tau, n) ** 2, joint_vector(p.w_tau_m, n) ** 2, *qd]))
    RN = np.diag(np.concatenate([joint_vector(p.sigma_theta, n) ** 2, joint_vector(p.sigma_theta_m, n) ** 2]))
    _, P, _ = ct.dlqe(Ach, G, Cch, QN, RN)
    P = np.asarray(P)
    L = P @ Cch.T @ np.linalg.inv(Cch @ P @ Cch.T + RN)
    return Ach, Bch, Cch, L


def disturbance_targets(plant: Plant, nd: int) -> tuple[np.ndarray, np.ndarray]:
    """Static compensation (N_x (5n, nd), N_u (n, nd)) of the disturbance estimates d = [phi (, tau_d)].

    A voltage phi is cancelled at the input: N_u = I, N_x = 0.  A constant link torque
    tau_d is held by the spring with theta unchanged: K r dtheta_m = -tau_d, the motor
    holds the extra spring torque, Km di_a = -r tau_d, and the voltage drives that
    current, du = Ra di_a: dtheta_m = -tau_d / (r K), di_a = -r tau_d / Km,
    du = -Ra r tau_d / Km.  The command is u = u_ff + N_u d - K_x (dx - N_x d) - ...
    """
    n = plant.n
    Nx, Nu = np.zeros((5 * n, nd)), np.zeros((n, nd))
    Nu[:, :n] = np.eye(n)
    if nd == 2 * n:
        Nx[2 * n:3 * n, n:] = np.diag(-1.0 / (plant.r * plant.K))
        Nx[4 * n:, n:] = np.diag(-plant.r / plant.Km)
        Nu[:, n:] = np.diag(-plant.Ra * plant.r / plant.Km)
    return Nx, Nu


@dataclasses.dataclass(frozen=True)
class LqgDesign:
    """The matrices of one LQG design (nominal plant, Ts, delay); see :func:`design`."""

    n: int
    ts: float
    delay: int
    theta0: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    K_lqr: np.ndarray
    A_chi: np.ndarray
    B_chi: np.ndarray
    C_chi: np.ndarray
    L: np.ndarray
    Aa: np.ndarray
    Ba: np.ndarray
    Nx: np.ndarray
    Nu: np.ndarray


@functools.lru_cache(maxsize=256)
def _design_cached(p: LqgParams, plant: PlantParams, ts: float, delay: int, th0_key: tuple | None = None) -> LqgDesign:
    nominal = Plant(plant)
    n = plant.n
    th0 = operating_angle(p.reference, n) if th0_key is None else np.array(th0_key, float)
    A, Bu, E = linearize(nominal, th0)
    Ad, BE = discretize(A, np.hstack([Bu, E]), ts)
    Bd, Ed = BE[:, :n], BE[:, n:]
    Aa, Ba = augment(Ad, Bd, ts, n, delay)
    Q, R = lqr_weights(p, n, nominal.r, delay)
    K_lqr = design_lqr(Aa, Ba, Q, R)
    A_chi, B_chi, C_chi, L = design_kalman(Ad, Bd, Ed, p, n, ts)
    Nx, Nu = disturbance_targets(nominal, A_chi.shape[0] - 5 * n)
    mats = dict(theta0=th0, Ad=Ad, Bd=Bd, K_lqr=K_lqr, A_chi=A_chi, B_chi=B_chi, C_chi=C_chi, L=L, Aa=Aa, Ba=Ba,
                Nx=Nx, Nu=Nu)
    for m in mats.values():
        m.setflags(write=False)
    return LqgDesign(n=n, ts=float(ts), delay=int(delay), **mats)


def plant_model(plant: PlantParams, theta0, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH model (Ad, Bd) at ts (s) of ``plant`` linearised at rest at theta0 (rad): :func:`linearize`."""
    A, Bu, _ = linearize(Plant(plant), theta0)
    return discretize(A, Bu, ts)


def design(p: LqgParams, nominal: PlantParams, ts: float, delay: int | None = None, theta0=None) -> LqgDesign:
    """LQR and Kalman gains for the nominal plant at sample time ts (s); ``delay`` overrides ``p.delay``.

    ``theta0`` (rad): the linearisation angle (default: :func:`operating_angle` of the reference).
    """
    key = None if theta0 is None else tuple(float(x) for x in joint_vector(theta0, nominal.n))
    return _design_cached(p, nominal, float(ts), int(p.delay if delay is None else delay), key)


def scheduled_designs(p: LqgParams, nominal: PlantParams, ts: float, delay: int | None = None):
    """(sigma (count,), [LqgDesign at each point of :func:`schedule_points`]), count = ``p.schedule``."""
    sigma, angles = schedule_points(p.reference, nominal.n, p.schedule)
    if p.schedule == 1:
        return sigma, [design(p, nominal, ts, delay)]
    return sigma, [design(p, nominal, ts, delay, th) for th in angles]


def closed_loop_matrix(d: LqgDesign, plant: tuple | None = None) -> np.ndarray:
    """Transition matrix of the linear loop without saturation and without disturbance.

    ``plant``: (Ad, Bd) of the plant in the loop (default: the design's nominal model);
    another plant's ZOH model (:func:`plant_model`) gives the loop of the nominal
    controller on that plant.

    State [dx (5n), chi_hat (the filter's posterior), z (n)] and with delay = 1 the
    applied deviation w (n) held over the coming interval.  With
    M = -K_x (E_x - N_x E_d) + N_u E_d (command deviation per posterior, the disturbance
    compensation included; E_x, E_d pick dx_hat, d_hat out of chi)::

        delay 0:  v_k = M chi_k - K_z z_k
        delay 1:  v_k = w_k,  w_k+1 = (M + K_q N_u E_d) chi_k - K_z z_k - K_q w_k
        dx_k+1   = Ad dx_k + Bd v_k
        chi_k+1  = (I - L C)(A_chi chi_k + B_chi v_k) + L C_y dx_k+1
        z_k+1    = z_k + Ts E_theta chi_k

    By the separation principle its eigenvalues are those of Aa - Ba K_lqr (regulator)
    and (I - L C) A_chi (filter).
    """
    n, nx, nc = d.n, d.Ad.shape[0], d.A_chi.shape[0]
    Kx, Kz = d.K_lqr[:, :nx], d.K_lqr[:, nx:nx + n]
    nd = nc - nx
    Ex = np.hstack([np.eye(nx), np.zeros((nx, nd))])
    Ed = np.hstack([np.zeros((nd, nx)), np.eye(nd)])
    Eth = np.hstack([np.eye(n), np.zeros((n, nc - n))])
    Cy = d.C_chi[:, :nx]
    IL = np.eye(nc) - d.L @ d.C_chi
    M = -Kx @ (Ex - d.Nx @ Ed) + d.Nu @ Ed
    nw = n if d.delay else 0
    m = nx + nc + n + nw
    ix, ic, iz, iw = slice(0, nx), slice(nx, nx + nc), slice(nx + nc, nx + nc + n), slice(nx + nc + n, m)
    V = np.zeros((n, m))              # v_k as a row block over the loop state
    if d.delay:
        V[:, iw] = np.eye(n)
    else:
        V[:, ic], V[:, iz] = M, -Kz
    Ap, Bp = (d.Ad, d.Bd) if plant is None else plant
    T = np.zeros((m, m))
    T[ix, ix] = Ap
    T[ix] += Bp @ V
    T[ic, ic] = IL @ d.A_chi
    T[ic] += IL @ d.B_chi @ V + d.L @ Cy @ T[ix]
    T[iz, iz] = np.eye(n)
    T[iz, ic] = d.ts * Eth
    if d.delay:
        Kq = d.K_lqr[:, nx + n:]
        T[iw, ic], T[iw, iz], T[iw, iw] = M + Kq @ d.Nu @ Ed, -Kz, -Kq
    return T


def disturbance_gain(d: LqgDesign, frequency: float, plant: tuple | None = None) -> np.ndarray:
    """|theta / phi| (rad/V, (n,) per joint of a phi on every joint) of the linear loop at ``frequency`` (Hz).

    phi enters eq. (3) as -phi at the motor: -Bd phi in the plant rows of
    :func:`closed_loop_matrix` and, through the next measurement, -L C_y Bd phi in the
    filter's.  ``plant`` as in :func:`closed_loop_matrix`.  A sinusoid of amplitude a (V)
    at that frequency adds a gain * a / sqrt(2) rad rms to the link error.
    """
    T = closed_loop_matrix(d, plant)
    Bp = d.Bd if plant is None else plant[1]
    nx, nc = Bp.shape[0], d.A_chi.shape[0]
    b = np.zeros((T.shape[0], d.n))
    b[:nx] = -Bp
    b[nx:nx + nc] = d.L @ d.C_chi[:, :nx] @ (-Bp)
    z = np.exp(2j * np.pi * frequency * d.ts)
    resp = np.linalg.solve(z * np.eye(T.shape[0]) - T, b)[:d.n]
    return np.abs(resp @ np.ones(d.n))
