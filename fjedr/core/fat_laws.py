"""The laws of the FAT robust adaptive controller of the paper, eqs. (7), (13), (15), (19) and corrected (25), as pure functions.

Symbols (ASCII, as in the paper; units SI, motor side = before the transmission r):

===========  ==========  =====================================================
theta        rad         measured link angles (n,)
theta_m      rad         measured motor angles, motor side (n,)
theta_d      rad         desired link angles and derivatives (n,)
e            rad         link error theta - theta_d
v            rad/s       reference velocity dtheta_d - Lambda e
S            rad/s       filtered error dtheta - v, eq. (7)
theta_md     rad         desired motor angle (fictitious control), eq. (13)
e_theta      rad         motor error theta_m - theta_md
u            V           voltage command, eq. (15), clipped to +-u_max
z            -           Fourier basis z(t), :mod:`fjedr.core.basis`
W_D, W_C     (n, n, beta) D_hat[j, k] = W_D[j, k, :] @ z, same for C_hat
W_g, W_eta   (n, beta)    g_hat[j] = W_g[j, :] @ z, eta_hat[j] = W_eta[j, :] @ z
===========  ==========  =====================================================

The update laws implemented are the ones that follow from the Lyapunov function
(21) (see ``docs/derivation.md``); the signs printed in (24)/(25) of the paper do
not cancel the cross terms.  Per joint j and entry k (q, sigma per joint)::

    dW_D[j,k,:]  = -(1/q_D[j])   (z dv[k] S[j]  + sigma_D[j]   W_D[j,k,:])
    dW_C[j,k,:]  = -(1/q_C[j])   (z  v[k] S[j]  + sigma_C[j]   W_C[j,k,:])
    dW_g[j,:]    = -(1/q_g[j])   (z       S[j]  + sigma_g[j]   W_g[j,:])
    dW_eta[j,:]  = -(1/q_eta[j]) (z e_theta[j]  + sigma_eta[j] W_eta[j,:])

Two options change the D/C learning (``docs/derivation.md`` section 8; defaults are the
paper's form above, bit-identical): ``regressor = "desired"`` puts ddtheta_d, dtheta_d
in place of dv, v, both in theta_md (13) and in the D/C laws; ``hold_saturated = true``
sets every rate of joint j to zero at a sample where u_j is clipped.

Discrete time (sample time Ts, one call of :meth:`FatController.step` per sample
t_k): u_k is computed from W_k, then W_{k+1} = W_k + Ts * dW(t_k) (explicit Euler).
Derivatives of measured/computed signals use the backward-Euler discretisation of
s/(tau s + 1)::

    y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + Ts),   y_0 = 0

(tau = 0 gives the plain backward difference).

Internally the four weight arrays are packed into one array ``W`` of shape
(n, 2n+2, beta): ``W[:, :n] = W_D``, ``W[:, n:2n] = W_C``, ``W[:, 2n] = W_g``,
``W[:, 2n+1] = W_eta`` (see :func:`pack_weights`), so that one matrix product
gives every estimate and one expression every rate.
"""
from __future__ import annotations

import numpy as np

from .differentiator import filtered_derivative
from .fat_params import FatGains, FatParams, g_term_weights
from .params import joint_vector

__all__ = ["error_signals", "p_matrix", "pack_weights", "unpack_weights", "estimates", "fictitious_control",
           "regressor_signals", "voltage_control", "weight_rates", "eta_observer", "motor_lead", "update_rates", "lyapunov",
           "filtered_derivative_response"]


# --------------------------------------------------------------------------- pure laws
def pack_weights(W_D, W_C, W_g, W_eta) -> np.ndarray:
    """Pack W_D (n,n,beta), W_C (n,n,beta), W_g (n,beta), W_eta (n,beta) into W (n, 2n+2, beta)."""
    W_D = np.asarray(W_D, float)
    n, _, beta = W_D.shape
    W = np.empty((n, 2 * n + 2, beta))
    W[:, :n] = W_D
    W[:, n:2 * n] = W_C
    W[:, 2 * n] = W_g
    W[:, 2 * n + 1] = W_eta
    return W


def unpack_weights(W: np.ndarray):
    """Views (W_D, W_C, W_g, W_eta) into a packed weight array (see :func:`pack_weights`)."""
    n = W.shape[-3]  # a leading batch axis (B, n, 2n+2, beta) is kept
    return W[..., :n, :], W[..., n:2 * n, :], W[..., 2 * n, :], W[..., 2 * n + 1, :]


def estimates(W: np.ndarray, z: np.ndarray):
    """Estimates of eqs. (12) and (19) from packed weights: (D_hat, C_hat, g_hat, eta_hat).

    D_hat[j, k] = W_D[j, k, :] @ z (s^2), C_hat[j, k] = W_C[j, k, :] @ z (s),
    g_hat[j] = W_g[j, :] @ z (rad), eta_hat[j] = W_eta[j, :] @ z (V).
    A leading batch axis of W (B, n, 2n+2, beta) gives estimates with that axis first.
    """
    est = W @ z
    n = W.shape[-3]
    return est[..., :n], est[..., n:2 * n], est[..., 2 * n], est[..., 2 * n + 1]


def regressor_signals(v, dv, dtheta_d, ddtheta_d, regressor: str = "measured"):
    """The signals (a, w) that multiply D_hat and C_hat, in eq. (13) and in their update laws.

    ``"measured"`` (the paper): a = dv (rad/s^2), w = v (rad/s) of eq. (7), which
    contain the estimated link velocity.  ``"desired"``: a = ddtheta_d, w = dtheta_d,
    the reference alone (docs/derivation.md section 8).
    """
    if regressor == "desired":
        return ddtheta_d, dtheta_d
    return dv, v


def error_signals(theta, dtheta, theta_d, dtheta_d, ddtheta_d, Lambda):
    """The error signals of eq. (7): (e in rad, v in rad/s, dv in rad/s^2, S in rad/s).

    e = theta - theta_d, v = dtheta_d - Lambda e, dv = ddtheta_d - Lambda (dtheta - dtheta_d),
    S = dtheta - v.  Element-wise: a sample (n,), a batch (B, n) or a run (T, n) alike.
    """
    e = theta - theta_d
    v = dtheta_d - Lambda * e
    dv = ddtheta_d - Lambda * (dtheta - dtheta_d)
    return e, v, dv, dtheta - v


def fictitious_control(theta, dtheta, theta_d, dtheta_d, ddtheta_d, D_hat, C_hat, g_hat, K_D, Lambda, r_inv,
                       regressor: str = "measured"):
    """Desired motor angle theta_md of eq. (13) and the error signals of eq. (7).

    theta_md = D_hat a + C_hat w + g_hat + r^-1 theta - K_D S, with
    e = theta - theta_d, v = dtheta_d - Lambda e, dv = ddtheta_d - Lambda (dtheta - dtheta_d),
    S = dtheta - v, and (a, w) = (dv, v) as in (13) or the reference's (ddtheta_d,
    dtheta_d), see :func:`regressor_signals`.  (Eq. (9) prints ``D_hat v``;
    substituting it into (8) does not give the error equation (10), ``D_hat dv`` of
    (13) does.)

    Returns
    -------
    theta_md (rad), e (rad), S (rad/s), v (rad/s), dv (rad/s^2), all shape (n,).
    """
    e, v, dv, S = error_signals(theta, dtheta, theta_d, dtheta_d, ddtheta_d, Lambda)
    a, w = regressor_signals(v, dv, dtheta_d, ddtheta_d, regressor)
    if D_hat.ndim == 2:
        theta_md = np.dot(D_hat, a) + np.dot(C_hat, w) + g_hat + r_inv * theta - K_D * S  # np.dot: @, faster
    else:  # a leading batch axis (fjedr.sim.batch): (B, n, n) times (B, n) per member
        theta_md = (np.matmul(D_hat, a[..., None])[..., 0] + np.matmul(C_hat, w[..., None])[..., 0] + g_hat
                    + r_inv * theta - K_D * S)
    return theta_md, e, S, v, dv


def voltage_control(theta_m, theta_md, dtheta_md, eta_hat, Kb_hat, alpha):
    """Voltage law of eq. (15) before saturation: (u_unsat in V, e_theta in rad).

    u = Kb_hat (dtheta_md - alpha e_theta) + eta_hat, e_theta = theta_m - theta_md.
    """
    e_theta = theta_m - theta_md
    return Kb_hat * (dtheta_md - alpha * e_theta) + eta_hat, e_theta


def eta_observer(u_prev, dtheta_m, ddtheta_m_f, eta_hat_prev, lowpass_prev, Kb_hat, Tm_hat, tau_eta, ts):
    """Observer of the motor-loop residual eta - eta_hat, from eq. (17) measured directly (V).

    The motor subsystem of (17) is u = Kb dtheta_m + eta (eta lumps Ra i_a, La di_a/dt
    and the disturbance phi of eq. 3), so over the last sample interval the voltage the
    motor took beyond its back-EMF, ``u_prev - Kb_hat dtheta_m``, *is* eta, up to
    the back-EMF estimate.  Most of it is the motor's own inertia, Kb Tm ddtheta_m
    (Tm = J Ra / (Km Kb), the mechanical time constant): with ``Tm_hat`` that part is
    taken out as a nominal model, and the observer estimates the rest.  What the basis
    estimate eta_hat_prev = W_eta z did not hold of it is low-passed with the
    backward-Euler first-order filter Q = 1/(tau_eta s + 1)::

        eps_k      = u_{k-1} - Kb_hat dtheta_m,k - eta_hat_{k-1}
        lowpass_k  = (tau_eta lowpass_{k-1} + Ts eps_k) / (tau_eta + Ts)        (Q eps)
        eta_obs_k  = lowpass_k - Kb_hat Tm_hat ddtheta_m_f,k                    (- Kb_hat Tm_hat Q s dtheta_m)

    u_{k-1} is the command the controller applied (clipped to +-u_max: saturation
    does not wind the observer up), dtheta_m,k the (filtered) backward difference of
    the measured motor angle, the mean motor velocity over the same interval, and
    ddtheta_m_f,k its derivative filtered with the same tau_eta (Q s, one
    :func:`fjedr.differentiator.filtered_derivative`).  Returns (eta_obs_k, lowpass_k).
    The voltage law (15) then uses eta_hat + eta_obs (docs/derivation.md section 9).
    """
    eps = u_prev - Kb_hat * dtheta_m - eta_hat_prev
    lowpass = (tau_eta * lowpass_prev + ts * eps) / (tau_eta + ts)
    return lowpass - Kb_hat * Tm_hat * ddtheta_m_f, lowpass


def motor_lead(u, dtheta_md, e_theta, v_m_prev, dv_m_prev, Kb_hat, alpha, Tm_hat, tau_lead, ts, first: bool):
    """The lead of the voltage law for the nominal motor u = Kb (dtheta_m + Tm ddtheta_m) (V).

    With v_m = dtheta_md - alpha e_theta the motor velocity that (15) commands, the
    law for a motor with its own time constant Tm is Kb_hat (v_m + Tm_hat dv_m/dt) + eta_hat:
    (15) plus ``Kb_hat Tm_hat dv_m/dt``, dv_m/dt the filtered backward difference
    (time constant ``tau_lead``, 0 at the first sample).  Then the motor velocity error
    s_m = dtheta_m - v_m = de_theta/dt + alpha e_theta obeys Kb Tm ds_m/dt + Kb s_m =
    eta_hat - eta (docs/derivation.md section 9).  Returns (u + lead, v_m, dv_m).
    """
    v_m = dtheta_md - alpha * e_theta
    dv_m = np.zeros_like(v_m) if first else filtered_derivative(v_m, v_m_prev, dv_m_prev, tau_lead, ts)
    return u + Kb_hat * Tm_hat * dv_m, v_m, dv_m


def weight_rates(z, S, v, dv, e_theta, W, inv_q, sigma, out=None) -> np.ndarray:
    """Rates dW/dt of the packed weights: the update laws derived from V of (21).

    S, v, dv, e_theta (B, n), W (B, n, 2n+2, beta) and inv_q, sigma (B, n, 2n+2, 1) step B
    controllers at once (:mod:`fjedr.sim.batch`).  Row j of every block is driven by joint j's error (S[j] for D, C, g;
    e_theta[j] for eta)::

        dW[j, c, :] = -inv_q[j, c] * (phi[j, c] * z + sigma[j, c] * W[j, c, :])
        phi[j, :] = [S[j] dv[0..n-1], S[j] v[0..n-1], S[j], e_theta[j]]

    This is the continuous-time form; the discrete controller integrates it with
    one explicit Euler step per sample.

    Parameters
    ----------
    z : (beta,) basis at time t.  S, v, dv, e_theta : (n,) signals of eqs. (7), (13), (15).
    W : (n, 2n+2, beta) packed weights.  inv_q, sigma : (n, 2n+2, 1), see :class:`FatGains`;
    ``sigma=None`` means no leakage (as zeros, up to the sign of zero entries of the result).
    out : optional array like W to write the result into.
    """
    n = S.shape[-1]
    if S.ndim == 1:
        regress = np.concatenate((dv, v, _ONE_ZERO))
    else:  # a leading batch axis (fjedr.sim.batch); dv, v may be the reference's, shared by the members
        regress = np.concatenate((np.broadcast_to(dv, S.shape), np.broadcast_to(v, S.shape),
                                  np.broadcast_to(_ONE_ZERO, S.shape[:-1] + (2,))), axis=-1)
    phi = S[..., None] * regress[..., None, :]  # [S dv, S v, S, -]; S * 1 is exact
    phi[..., 2 * n + 1] = e_theta
    out = np.multiply(phi[..., None], z, out=out)
    if sigma is not None:
        out += sigma * W
    out *= inv_q
    np.negative(out, out=out)
    return out


_ONE_ZERO = np.array([1.0, 0.0])


def update_rates(z, S, v, dv, e_theta, W_D, W_C, W_g, W_eta, params: FatParams):
    """Unpacked convenience form of :func:`weight_rates`: (dW_D, dW_C, dW_g, dW_eta)."""
    S = np.atleast_1d(np.asarray(S, float))
    g = FatGains.from_params(params, S.shape[0])
    W = pack_weights(W_D, W_C, W_g, W_eta)
    rates = weight_rates(np.asarray(z, float), S, np.atleast_1d(v), np.atleast_1d(dv),
                         np.atleast_1d(e_theta), W, g.inv_q, g.sigma)
    return tuple(np.array(x) for x in unpack_weights(rates))


def p_matrix(K_D, Kb_hat, alpha, gamma: float = 1.0) -> np.ndarray:
    """P of eq. (27), shape (2n, 2n): [[K_D, -I/2], [-I/2, gamma Kb_hat alpha]] (paper: gamma = 1).

    dV/dt = -[S; e_theta]^T P [S; e_theta] in the ideal case (29).  ``gamma`` is the
    optional weight on the motor part of V (see ``docs/derivation.md``).
    """
    kd = np.atleast_1d(np.asarray(K_D, float))
    n = kd.size
    kb, al = joint_vector(Kb_hat, n), joint_vector(alpha, n)
    P = np.zeros((2 * n, 2 * n))
    P[:n, :n] = np.diag(kd)
    P[n:, n:] = np.diag(gamma * kb * al)
    P[:n, n:] = P[n:, :n] = -0.5 * np.eye(n)
    return P


def lyapunov(S, e_theta, D_i, Kb_hat, W_tilde_D, W_tilde_C, W_tilde_g, W_tilde_eta, params: FatParams,
             *, rK=None, gamma: float = 1.0) -> float:
    """Lyapunov function V of eq. (21), with the row weighting that makes it valid for n > 1.

    V = 1/2 S^T M D_i S + gamma/2 e_theta^T M Kb_hat e_theta
        + 1/2 sum_j m_j [ q_D[j] |W~_D[j]|^2 + q_C[j] |W~_C[j]|^2 + q_g[j] |W~_g[j]|^2
                          + gamma q_eta[j] |W~_eta[j]|^2 ]

    with M = diag(m) = diag(rK) when ``rK`` (the per-joint product r_j K_j of the
    true plant) is given, else M = I, which is (21) as printed (valid when rK is a
    multiple of I, in particular for n = 1).  W~ = W - W_hat (true minus estimate).
    With M = rK, M D_i = D is symmetric and M C_i = C, so dD/dt - 2C skew-symmetric
    cancels the Coriolis term.  gamma = 1 is the paper's choice.

    Parameters
    ----------
    S, e_theta : (n,)   D_i : (n, n) true r^-1 K^-1 D   Kb_hat : (n,) or scalar
    W_tilde_D, W_tilde_C : (n, n, beta)   W_tilde_g, W_tilde_eta : (n, beta)
    """
    S = np.atleast_1d(np.asarray(S, float))
    e_theta = np.atleast_1d(np.asarray(e_theta, float))
    n = S.shape[0]
    m = np.ones(n) if rK is None else joint_vector(rK, n)
    D_i = np.asarray(D_i, float).reshape(n, n)
    kb = joint_vector(Kb_hat, n)
    qD, qC, qe = (joint_vector(x, n) for x in (params.Q_D, params.Q_C, params.Q_eta))
    def sq(W):  # squared norm of each row j
        return np.sum(np.asarray(W, float).reshape((n, -1)) ** 2, axis=1)

    V = 0.5 * S @ (m[:, None] * D_i) @ S + 0.5 * gamma * np.sum(m * kb * e_theta ** 2)
    qg_terms = g_term_weights(params, n)  # (n, beta): Q_g / k^p per term (Q_g for p = 0)
    g_part = np.sum(qg_terms * np.asarray(W_tilde_g, float).reshape((n, -1)) ** 2, axis=1)
    V += 0.5 * np.sum(m * (qD * sq(W_tilde_D) + qC * sq(W_tilde_C) + g_part
                           + gamma * qe * sq(W_tilde_eta)))
    return float(V)


def filtered_derivative_response(tau: float, ts: float, omega: float) -> complex:
    """Frequency response of the discrete filtered derivative relative to the exact derivative j omega.

    The controller's y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + Ts) is
    H(z) = (1 - z^-1) / (tau + Ts - tau z^-1); returned is H(e^{j omega Ts}) / (j omega):
    1 for an exact derivative, about exp(-j omega Ts/2) for tau = 0 (the half-sample
    lag), about 1 / (1 + j omega tau) for tau >> Ts.  ``abs()`` is the gain, ``-angle``
    the phase lag (rad) at ``omega`` (rad/s).
    """
    zi = np.exp(-1j * omega * ts)
    return complex((1.0 - zi) / (tau + ts - tau * zi) / (1j * omega))
