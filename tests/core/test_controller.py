"""Tests of the FAT controller: hand-computed steps, the Lyapunov derivation on an ideal plant,
state round trips, parameter validation."""
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from fjedr.core.basis import fourier_basis
from fjedr.core.controller import FatController
from fjedr.core.fat_laws import (estimates, fictitious_control, lyapunov, p_matrix, pack_weights, regressor_signals,
                                 unpack_weights, update_rates, voltage_control, weight_rates)
from fjedr.core.fat_params import FatGains, FatParams, check_condition_28, load_controller
from fjedr.core.params import MODELS_DIR, ParamError
from fjedr.core.reference import paper_sinusoid


# --------------------------------------------------------------------------- hand-computed steps
HAND = dict(K_D=2.0, Kb_hat=0.5, alpha=4.0, Lambda=3.0, Q_D=2.0, Q_C=4.0, Q_g=0.5, Q_eta=1.0,
            sigma_D=0.1, sigma_C=0.2, sigma_g=0.3, sigma_eta=0.4, beta=3, omega=2.0, velocity="measured",
            D_hat0=0.05, g_hat0=0.1, eta_hat0=0.2)


def test_two_steps_against_hand_arithmetic():
    p = load_controller(HAND, 1, r=2.0, u_max=1.4)
    ts = 0.01
    c = FatController(p, 1, ts)

    # ---- step 1 at t = 0.25 (first sample: dtheta_md = 0)
    u1 = c.step(0.25, [0.3], [0.5], dtheta=[0.1], theta_d=[0.4], dtheta_d=[0.2], ddtheta_d=[-0.5])
    z1 = [1.0, math.sin(0.5), math.cos(0.5)]          # w t = 2 * 0.25
    # e = 0.3-0.4 = -0.1; v = 0.2 - 3(-0.1) = 0.5; dv = -0.5 - 3(0.1-0.2) = -0.2; S = 0.1-0.5 = -0.4
    # D_hat = 0.05, C_hat = 0, g_hat = 0.1, eta_hat = 0.2 (initial constant-term weights)
    # theta_md = 0.05(-0.2) + 0(0.5) + 0.1 + 0.3/2 - 2(-0.4) = -0.01 + 0.1 + 0.15 + 0.8 = 1.04
    # e_theta = 0.5 - 1.04 = -0.54; u = 0.5 (0 - 4(-0.54)) + 0.2 = 1.28
    d = c.diagnostics()
    assert d["e"][0] == pytest.approx(-0.1, abs=1e-15)
    assert d["S"][0] == pytest.approx(-0.4, abs=1e-15)
    assert d["theta_md"][0] == pytest.approx(1.04, abs=1e-14)
    assert d["dtheta_md"][0] == 0.0
    assert d["e_theta"][0] == pytest.approx(-0.54, abs=1e-14)
    assert u1[0] == pytest.approx(1.28, abs=1e-14)
    assert d["u_unsat"][0] == pytest.approx(1.28, abs=1e-14)
    # Euler update, W_{1} = W_0 + Ts * dW(t_0):
    # dW_D = -(1/2)(z dv S + 0.1 W_D) = -(1/2)(0.08 z + [0.005, 0, 0])
    WD1 = [0.05 - 0.01 * 0.5 * (0.08 * z1[0] + 0.005), -0.01 * 0.5 * 0.08 * z1[1], -0.01 * 0.5 * 0.08 * z1[2]]
    # dW_C = -(1/4)(z v S) = -(1/4)(0.5)(-0.4) z = 0.05 z
    WC1 = [0.01 * 0.05 * zi for zi in z1]
    # dW_g = -(1/0.5)(z S + 0.3 W_g) = -2(-0.4 z + [0.03, 0, 0])
    Wg1 = [0.1 - 0.02 * (-0.4 * z1[0] + 0.03), -0.02 * (-0.4 * z1[1]), -0.02 * (-0.4 * z1[2])]
    # dW_eta = -(1/1)(z e_theta + 0.4 W_eta) = -(-0.54 z + [0.08, 0, 0])
    We1 = [0.2 - 0.01 * (-0.54 * z1[0] + 0.08), -0.01 * (-0.54 * z1[1]), -0.01 * (-0.54 * z1[2])]
    W_D, W_C, W_g, W_eta = c.weights()
    np.testing.assert_allclose(W_D[0, 0], WD1, rtol=0, atol=1e-16)
    np.testing.assert_allclose(W_C[0, 0], WC1, rtol=0, atol=1e-16)
    np.testing.assert_allclose(W_g[0], Wg1, rtol=0, atol=1e-16)
    np.testing.assert_allclose(W_eta[0], We1, rtol=0, atol=1e-16)

    # ---- step 2 at t = 0.26 with the updated weights
    u2 = c.step(0.26, [0.31], [0.52], dtheta=[0.12], theta_d=[0.41], dtheta_d=[0.21], ddtheta_d=[-0.4])
    z2 = [1.0, math.sin(0.52), math.cos(0.52)]
    dot = lambda a, b: sum(x * y for x, y in zip(a, b))  # noqa: E731
    D2, C2, g2, eta2 = dot(WD1, z2), dot(WC1, z2), dot(Wg1, z2), dot(We1, z2)
    e2 = 0.31 - 0.41
    v2 = 0.21 - 3 * e2
    dv2 = -0.4 - 3 * (0.12 - 0.21)
    S2 = 0.12 - v2
    theta_md2 = D2 * dv2 + C2 * v2 + g2 + 0.31 / 2 - 2 * S2
    dtheta_md2 = (theta_md2 - 1.04) / 0.01               # backward difference, tau_md = 0
    e_theta2 = 0.52 - theta_md2
    u2_unsat = 0.5 * (dtheta_md2 - 4 * e_theta2) + eta2
    d = c.diagnostics()
    assert d["theta_md"][0] == pytest.approx(theta_md2, abs=1e-13)
    assert d["dtheta_md"][0] == pytest.approx(dtheta_md2, abs=1e-10)
    assert d["u_unsat"][0] == pytest.approx(u2_unsat, abs=1e-10)
    assert d["D_hat"].shape == (1, 1) and d["D_hat"][0, 0] == pytest.approx(D2, abs=1e-15)
    assert abs(u2_unsat) > 1.4                             # this sample saturates
    assert u2[0] == math.copysign(1.4, u2_unsat)


def test_estimated_velocity_and_filters_follow_the_stated_formula():
    p = load_controller(dict(HAND, velocity="estimated", tau_v=0.05, tau_md=0.02), 1, r=2.0, u_max=5.0)
    ts = 0.01
    c = FatController(p, 1, ts)
    th = [0.30, 0.31, 0.33, 0.32]
    y, md_prev, ymd = 0.0, None, 0.0
    for k, x in enumerate(th):
        c.step(0.1 * k, [x], [0.0], theta_d=[0.0])
        d = c.diagnostics()
        if k == 0:
            assert d["dtheta"][0] == 0.0 and d["dtheta_md"][0] == 0.0
        else:
            y = (0.05 * y + (x - th[k - 1])) / (0.05 + ts)     # backward Euler of s/(tau s + 1)
            ymd = (0.02 * ymd + (d["theta_md"][0] - md_prev)) / (0.02 + ts)
            assert d["dtheta"][0] == y
            assert d["dtheta_md"][0] == pytest.approx(ymd, rel=1e-12)
        md_prev = d["theta_md"][0]


def test_built_in_reference_is_used_when_none_given():
    p = load_controller({"velocity": "measured"}, 1, r=1.0, u_max=12.0)
    c = FatController(p, 1, 0.01)
    c.step(0.3, [0.0], [0.0], dtheta=[0.0])
    ref = paper_sinusoid(1.0, 0.5, 0.2)
    assert c.diagnostics()["theta_d"][0] == pytest.approx(float(ref(0.3)[0]), abs=1e-15)
    pe = load_controller({"reference": {"kind": "external"}}, 1, r=1.0, u_max=12.0)
    with pytest.raises(ValueError, match="external"):
        FatController(pe, 1, 0.01).step(0.0, [0.0], [0.0])


def test_update_rates_matches_packed_rates_and_signs():
    rng = np.random.default_rng(3)
    n, beta = 2, 5
    p = load_controller({"sigma_D": 0.3, "sigma_eta": 0.2}, n, r=1.0, u_max=12.0)
    g = FatGains.from_params(p, n)
    W_D, W_C = rng.normal(size=(n, n, beta)), rng.normal(size=(n, n, beta))
    W_g, W_eta = rng.normal(size=(n, beta)), rng.normal(size=(n, beta))
    z, S, v, dv, eth = fourier_basis(0.7), rng.normal(size=n), rng.normal(size=n), rng.normal(size=n), \
        rng.normal(size=n)
    dD, dC, dg, de = update_rates(z, S, v, dv, eth, W_D, W_C, W_g, W_eta, p)
    for j in range(n):
        for k in range(n):
            np.testing.assert_allclose(dD[j, k], -(z * dv[k] * S[j] + 0.3 * W_D[j, k]) / 10.0, rtol=1e-14)
            np.testing.assert_allclose(dC[j, k], -(z * v[k] * S[j]) / 10.0, rtol=1e-14)
        np.testing.assert_allclose(dg[j], -(z * S[j]) / 1.0, rtol=1e-14)
        np.testing.assert_allclose(de[j], -(z * eth[j] + 0.2 * W_eta[j]) / 10.0, rtol=1e-14)
    packed = weight_rates(z, S, v, dv, eth, pack_weights(W_D, W_C, W_g, W_eta), g.inv_q, g.sigma)
    for a, b in zip(unpack_weights(packed), (dD, dC, dg, de)):
        np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------- ideal plant, Lyapunov
class IdealPlant:
    """The paper's design model with every assumption exactly true.

    D_i theta_dd = theta_m - r^-1 theta  (constant D_i = (rK)^-1 D, C_i = 0, g_i = 0),
    Kb theta_m_dot = u                   (La = Ra = 0, Kb_hat = Kb, no saturation, phi = 0),
    so eta = 0 and the true weights are W_D[j,k] = [D_i[j,k], 0, ...], all others 0.
    Closed loop in continuous time; dtheta_md is the exact time derivative of theta_md along
    the flow (theta_md depends on t, theta, dtheta, W_D, W_C, W_g but not on theta_m or W_eta,
    so it is evaluated by a central difference along the closed-loop vector field, error O(h^2)).
    """

    def __init__(self, p: FatParams, D, rK, r, Kb, sign=1.0):
        self.p, self.n = p, len(r)
        self.g = FatGains.from_params(p, self.n)
        self.D = np.asarray(D, float)
        self.rK = np.asarray(rK, float)
        self.D_i = self.D / self.rK[:, None]
        self.D_i_inv = np.linalg.inv(self.D_i)
        self.r_inv, self.Kb, self.sign = 1.0 / np.asarray(r, float), float(Kb), sign
        self.ref = paper_sinusoid(p.reference.offset, p.reference.amplitude, p.reference.frequency)
        self.shape = (self.n, 2 * self.n + 2, self.g.beta)
        self.W_true = np.zeros(self.shape)
        self.W_true[:, :self.n, 0] = self.D_i

    def split(self, x):
        n = self.n
        return x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:].reshape(self.shape)

    def md(self, t, th, dth, W):
        z = fourier_basis(t, self.g.beta, self.p.omega)
        D_hat, C_hat, g_hat, eta_hat = estimates(W, z)
        thd, dthd, ddthd = self.ref(t)
        return fictitious_control(th, dth, thd, dthd, ddthd, D_hat, C_hat, g_hat, self.g.K_D, self.g.Lambda,
                                  self.g.r_inv), z, eta_hat

    def rhs(self, t, x, h=1e-6):
        g = self.g
        th, dth, thm, W = self.split(x)
        (thmd, e, S, v, dv), z, eta_hat = self.md(t, th, dth, W)
        ddth = self.D_i_inv @ (thm - self.r_inv * th)
        dW = self.sign * weight_rates(z, S, v, dv, thm - thmd, W, g.inv_q, g.sigma)
        a = self.md(t + h, th + h * dth, dth + h * ddth, W + h * dW)[0][0]
        b = self.md(t - h, th - h * dth, dth - h * ddth, W - h * dW)[0][0]
        u, _ = voltage_control(thm, thmd, (a - b) / (2 * h), eta_hat, g.Kb_hat, g.alpha)
        return np.concatenate([dth, ddth, u / self.Kb, dW.ravel()])

    def V(self, t, x, weighted=True):
        th, dth, thm, W = self.split(x)
        (thmd, e, S, v, dv), _, _ = self.md(t, th, dth, W)
        Wt = unpack_weights(self.W_true - W)
        V = lyapunov(S, thm - thmd, self.D_i, self.g.Kb_hat, *Wt, self.p, rK=self.rK if weighted else None)
        return V, S, thm - thmd

    def x0(self):
        return np.zeros(3 * self.n + int(np.prod(self.shape)))


IDEAL = dict(K_D=1.0, Kb_hat=0.26, alpha=10.0, Lambda=5.0)   # K_D Kb_hat alpha = 2.6 > 0.25
IDEAL_SISO = dict(D=[[0.01]], rK=[1.0], r=[2.0], Kb=0.26)    # D_i = 0.01 s^2


def _run(plant, T, n_eval, events=None):
    sol = solve_ivp(plant.rhs, (0.0, T), plant.x0(), method="DOP853", rtol=1e-10, atol=1e-12,
                    dense_output=True, events=events)
    ts = np.linspace(0.0, sol.t[-1], n_eval)
    return sol, ts, np.array([plant.V(t, sol.sol(t))[0] for t in ts])


def test_V_dot_equals_minus_xPx_on_the_ideal_plant():
    """The derivation itself: along (14) and (20) with the corrected laws, dV/dt = -x^T P x (29)."""
    p = load_controller(IDEAL, 1, r=2.0, u_max=1e9)
    plant = IdealPlant(p, **IDEAL_SISO)
    sol, _, _ = _run(plant, 2.0, 3)
    P = p_matrix(p.K_D, p.Kb_hat, p.alpha)
    h = 1e-6
    for t in (0.05, 0.5, 1.9):
        x = sol.sol(t)
        dx = plant.rhs(t, x)
        V_dot = (plant.V(t + h, x + h * dx)[0] - plant.V(t - h, x - h * dx)[0]) / (2 * h)
        _, S, e_theta = plant.V(t, x)
        xs = np.r_[S, e_theta]
        assert V_dot == pytest.approx(-xs @ P @ xs, rel=1e-6, abs=1e-10)


def test_V_decreases_on_the_ideal_plant_and_increases_with_the_printed_signs():
    p = load_controller(IDEAL, 1, r=2.0, u_max=1e9)
    plant = IdealPlant(p, **IDEAL_SISO)
    sol, ts, V = _run(plant, 5.0, 1001)
    assert sol.status == 0
    V0 = V[0]
    # non-increasing up to the integration tolerance (1e-9 of V0), and decreasing substantially
    assert np.max(np.diff(V)) <= 1e-9 * V0
    assert V[-1] < 0.05 * V0
    e = sol.sol(ts)[0] - plant.ref(ts)[0]
    assert np.max(np.abs(e[ts > 4.0])) < 1e-2     # from |e(0)| = 1 rad

    # Paper as printed: dW~/dt = -Q^-1 (Z dv S^T + ...) with W~ = W - W_hat means dW_hat/dt = +Q^-1 Z dv S^T,
    # i.e. the opposite sign of every rate (sigma = 0 here).  V then grows without bound.
    wrong = IdealPlant(p, **IDEAL_SISO, sign=-1.0)

    def blown(t, x):
        return wrong.V(t, x)[0] - 10.0 * V0
    blown.terminal = True
    sol_w, ts_w, V_w = _run(wrong, 5.0, 401, events=blown)
    assert np.max(np.diff(V_w)) > 1e-3 * V0
    assert V_w.max() > 5.0 * V0


def test_row_weighting_makes_V_valid_for_n2_with_asymmetric_D_i():
    """For n = 2 with rK not a multiple of I, D_i = (rK)^-1 D is not symmetric.  V of (21) weighted
    row-wise by rK (i.e. 1/2 S^T D S + ...) satisfies dV/dt = -sum_j rK_j x_j^T P_j x_j with the same
    update laws; the unweighted V of (21) does not."""
    p = load_controller(dict(IDEAL, Lambda=5.0), 2, r=[2.0, 1.0], u_max=1e9)
    D = np.array([[0.03, 0.01], [0.01, 0.02]])
    rK = np.array([2.0, 5.0])
    plant = IdealPlant(p, D=D, rK=rK, r=[2.0, 1.0], Kb=0.26)
    assert not np.allclose(plant.D_i, plant.D_i.T)
    sol, ts, V = _run(plant, 3.0, 301)
    assert sol.status == 0
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.1 * V[0]
    P = p_matrix(p.K_D, p.Kb_hat, p.alpha)
    Mbar = np.diag(np.r_[rK, rK])
    h, t, n = 1e-6, 0.3, 2
    rng = np.random.default_rng(1)
    unweighted_rates = []
    for _ in range(40):                          # random states, e_theta = 0, large weight errors
        x = plant.x0()
        x[:2 * n] = 3.0 * rng.normal(size=2 * n)
        x[3 * n:] = rng.normal(size=x[3 * n:].size)
        th, dth, _, W = plant.split(x)
        x[2 * n:3 * n] = plant.md(t, th, dth, W)[0][0]
        dx = plant.rhs(t, x)
        _, S, e_theta = plant.V(t, x)
        xs = np.r_[S, e_theta]
        Vd = (plant.V(t + h, x + h * dx)[0] - plant.V(t - h, x - h * dx)[0]) / (2 * h)
        assert Vd == pytest.approx(-xs @ Mbar @ P @ xs, rel=1e-4)   # central-difference error ~1e-6
        unweighted_rates.append((plant.V(t + h, x + h * dx, weighted=False)[0]
                                 - plant.V(t - h, x - h * dx, weighted=False)[0]) / (2 * h))
    assert max(unweighted_rates) > 1.0               # (21) as printed is not a Lyapunov function here
    # the weighted P is congruent to P: same definiteness
    assert np.all(np.linalg.eigvalsh(Mbar @ P) > 0) and np.all(np.linalg.eigvalsh(P) > 0)


def test_discrete_controller_on_the_ideal_plant_decreases_V():
    """The FatController class itself at Ts = 1e-4 on the ideal plant, discretised exactly (ZOH)."""
    D_I, r, Kb, ts = 0.01, 2.0, 0.26, 1e-4
    p = load_controller(dict(IDEAL, velocity="measured"), 1, r=r, u_max=1e9)
    c = FatController(p, 1, ts)
    A = np.array([[0.0, 1.0, 0.0], [-1.0 / (r * D_I), 0.0, 1.0 / D_I], [0.0, 0.0, 0.0]])
    M = np.zeros((4, 4))
    M[:3, :3], M[2, 3] = A, 1.0 / Kb
    E = expm(M * ts)
    Ad, Bd = E[:3, :3], E[:3, 3]
    W_true = np.zeros((1, 4, 5))
    W_true[0, 0, 0] = D_I
    x = np.zeros(3)
    N, every = 30000, 10
    V = []
    for k in range(N):
        W = c.W if k % every == 0 else None          # W_k, used by step k
        u = c.step(k * ts, x[0:1], x[2:3], dtheta=x[1:2])
        if W is not None:
            d = c.diagnostics()
            V.append(lyapunov(d["S"], d["e_theta"], D_I, Kb, *unpack_weights(W_true - W), p))
        x = Ad @ x + Bd * u[0]
    V = np.array(V)
    # the first sample has dtheta_md = 0 by definition; from the second on V must not grow
    assert np.max(np.diff(V[1:])) <= 1e-9 * V[0]
    assert V[-1] < 0.05 * V[0]


# --------------------------------------------------------------------------- state, shapes, errors
def _busy_params(n):
    return load_controller(dict(sigma_D=0.01, sigma_g=0.02, tau_v=0.03, tau_md=0.005, Q_g=[1.0, 2.0][:n]
                                if n == 2 else 1.0), n, r=[1.5, 2.0][:n], u_max=12.0)


@pytest.mark.parametrize("n", [1, 2])
def test_state_json_round_trip_is_bit_identical(n):
    p = _busy_params(n)
    ts = 0.01
    a = FatController(p, n, ts)
    rng = np.random.default_rng(0)
    meas = [(k * ts, np.sin(k * ts + np.arange(n)) + 1e-3 * rng.normal(size=n),
             1.2 * np.sin(k * ts + np.arange(n))) for k in range(150)]
    for t, th, thm in meas[:50]:
        a.step(t, th, thm)
    state = json.loads(json.dumps(a.get_state()))
    b = FatController(p, n, ts)
    b.set_state(state)
    ua = [a.step(t, th, thm) for t, th, thm in meas[50:]]
    ub = [b.step(t, th, thm) for t, th, thm in meas[50:]]
    assert np.array_equal(np.array(ua), np.array(ub))
    assert json.dumps(a.get_state()) == json.dumps(b.get_state())
    da, db = a.diagnostics(), b.diagnostics()
    assert all(np.array_equal(da[k], db[k]) for k in da)
    # reset gives the initial behaviour back
    fresh = FatController(p, n, ts)
    a.reset()
    assert np.array_equal(a.step(*meas[0]), fresh.step(*meas[0]))


def test_state_is_plain_json_data():
    c = FatController(_busy_params(2), 2, 0.01)
    c.step(0.0, [0.1, 0.2], [0.0, 0.0])

    def plain(x):
        if isinstance(x, dict):
            return all(isinstance(k, str) and plain(v) for k, v in x.items())
        if isinstance(x, list):
            return all(plain(v) for v in x)
        return type(x) in (int, float, str, bool) or x is None
    assert plain(c.get_state())
    with pytest.raises(ValueError):
        FatController(_busy_params(1), 1, 0.01).set_state(c.get_state())


def test_n2_shapes():
    n = 2
    p = load_controller({"Q_D": [10.0, 5.0]}, n, r=[1.0, 2.0], u_max=[12.0, 6.0])
    c = FatController(p, n, 0.01)
    for k in range(5):
        u = c.step(0.01 * k, [0.1, -0.2], [0.0, 0.1])
    assert u.shape == (2,)
    assert np.all(np.abs(u) <= [12.0, 6.0])
    d = c.diagnostics()
    for key in ("e", "S", "e_theta", "theta_md", "dtheta_md", "theta_d", "u_unsat", "eta_hat", "g_hat"):
        assert d[key].shape == (2,), key
    assert d["D_hat"].shape == (2, 2) and d["C_hat"].shape == (2, 2)
    for key in ("norm_W_D", "norm_W_C", "norm_W_g", "norm_W_eta"):
        assert np.ndim(d[key]) == 0 and d[key] > 0
    W_D, W_C, W_g, W_eta = c.weights()
    assert W_D.shape == (2, 2, 5) and W_C.shape == (2, 2, 5) and W_g.shape == (2, 5) and W_eta.shape == (2, 5)
    assert d["norm_W_D"] == pytest.approx(np.linalg.norm(W_D))


@pytest.mark.parametrize("bad", ["theta", "theta_m", "dtheta", "theta_d", "ddtheta_d"])
def test_nan_input_raises_value_error_naming_it_and_keeps_state(bad):
    p = load_controller({"velocity": "measured"}, 2, r=1.0, u_max=12.0)
    c = FatController(p, 2, 0.01)
    c.step(0.0, [0.1, 0.2], [0.0, 0.0], dtheta=[0.0, 0.0])
    before = json.dumps(c.get_state())
    args = dict(theta=[0.1, 0.2], theta_m=[0.0, 0.0], dtheta=[0.0, 0.0], theta_d=[0.0, 0.0],
                dtheta_d=[0.0, 0.0], ddtheta_d=[0.0, 0.0])
    args[bad] = [0.0, float("nan") if bad != "theta_d" else float("inf")]
    with pytest.raises(ValueError, match=repr(bad)):
        c.step(0.01, **args)
    assert json.dumps(c.get_state()) == before
    with pytest.raises(ValueError, match="'t'"):
        c.step(float("nan"), [0.1, 0.2], [0.0, 0.0], dtheta=[0.0, 0.0])
    with pytest.raises(ValueError, match="entries"):
        c.step(0.01, [0.1, 0.2, 0.3], [0.0, 0.0], dtheta=[0.0, 0.0])
    with pytest.raises(ValueError, match="dtheta"):
        c.step(0.01, [0.1, 0.2], [0.0, 0.0])


# --------------------------------------------------------------------------- parameters
def test_condition_28_is_enforced_with_the_product_in_the_message():
    with pytest.raises(ParamError) as exc:
        load_controller({"K_D": 1.0, "Kb_hat": 0.26, "alpha": 0.5}, 1, r=1.0, u_max=12.0, file="gains.toml")
    msg = str(exc.value)
    assert "condition (28) of the paper" in msg and "gains.toml" in msg
    assert "0.13" in msg and "K_D*Kb_hat*alpha" in msg
    # per joint: joint 2 violates
    with pytest.raises(ParamError, match=r"joint 2 .*product = 0\.2\b"):
        load_controller({"K_D": [200.0, 0.2], "Kb_hat": 0.26, "alpha": [10.0, 1 / 0.26]}, 2, r=1.0, u_max=12.0)
    assert check_condition_28(200.0, 0.26, 10.0, n=1)[0] == pytest.approx(520.0)
    with pytest.raises(ParamError, match="condition \\(28\\)"):
        FatController(FatParams(r=1.0, u_max=12.0, alpha=0.001), 1, 0.01)


def test_invalid_keys_and_values_name_file_and_key(tmp_path):
    with pytest.raises(ParamError) as exc:
        load_controller({"K_d": 1.0}, 1, r=1.0, u_max=12.0, file="c.toml")
    assert exc.value.file == "c.toml" and exc.value.key == "K_d" and "unknown key" in str(exc.value)
    f = tmp_path / "bad.toml"
    f.write_text("K_D = 200.0\nalpha = nan\n")
    with pytest.raises(ParamError) as exc:
        load_controller(f, 1, r=1.0, u_max=12.0)
    assert exc.value.key == "alpha" and str(f) in str(exc.value)
    with pytest.raises(ParamError) as exc:
        load_controller({"reference": {"offset": [1.0]}}, 2, r=1.0, u_max=12.0, file="c.toml")
    assert exc.value.key == "reference.offset"
    with pytest.raises(ParamError, match="sigma_D"):
        load_controller({"sigma_D": -1.0}, 1, r=1.0, u_max=12.0)
    with pytest.raises(ParamError, match="velocity"):
        load_controller({"velocity": "tacho"}, 1, r=1.0, u_max=12.0)


def test_r_and_u_max_come_from_the_plant_unless_overridden():
    p = load_controller({}, 2, r=[3.0, 4.0], u_max=12.0)
    assert p.r == (3.0, 4.0) and p.u_max == (12.0, 12.0)
    p = load_controller({"u_max": 6.0}, 2, r=[3.0, 4.0], u_max=12.0)
    assert p.u_max == (6.0, 6.0)


def test_paper_preset():
    p = load_controller(MODELS_DIR / "fat_paper.toml", 1, r=1.0, u_max=12.0)
    assert load_controller("fat_paper", 1, r=1.0, u_max=12.0) == p
    assert (p.K_D, p.Kb_hat, p.alpha, p.Lambda) == ((200.0,), (0.26,), (10.0,), (10.0,))
    assert (p.Q_D, p.Q_C, p.Q_g, p.Q_eta) == ((10.0,), (10.0,), (1.0,), (10.0,))
    assert p.sigma_D == p.sigma_C == p.sigma_g == p.sigma_eta == (0.0,)
    assert p.beta == 5 and p.omega == pytest.approx(0.4 * math.pi)
    assert p.D_hat0 == p.C_hat0 == p.g_hat0 == p.eta_hat0 == (0.0,)
    assert p.reference.kind == "sinusoid" and p.reference.offset == (1.0,)
    assert p.reference.amplitude == (0.5,) and p.reference.frequency == (0.2,)
    c = FatController(p, 1, 0.01)
    assert np.all(c.W == 0.0)


# --------------------------------------------------------------------------- options of docs/derivation.md section 8
def test_regressor_signals_and_desired_theta_md():
    """regressor = "desired": D_hat and C_hat multiply ddtheta_d and dtheta_d, not dv and v."""
    v, dv, dthd, ddthd = (np.array([x]) for x in (0.5, -0.2, 0.2, -0.5))
    assert regressor_signals(v, dv, dthd, ddthd) == (dv, v)
    assert regressor_signals(v, dv, dthd, ddthd, "desired") == (ddthd, dthd)
    args = ([0.3], [0.1], [0.4], [0.2], [-0.5], np.array([[0.05]]), np.array([[0.02]]), [0.1], 2.0, 3.0, 0.5)
    md_m, e, S, v, dv = fictitious_control(*(np.asarray(a, float) for a in args))
    md_d = fictitious_control(*(np.asarray(a, float) for a in args), regressor="desired")[0]
    # same e, S, v, dv as the hand step above; theta_md differs by D_hat (ddtheta_d - dv) + C_hat (dtheta_d - v)
    assert md_m[0] == pytest.approx(0.05 * -0.2 + 0.02 * 0.5 + 0.1 + 0.15 + 0.8, abs=1e-15)
    assert md_d[0] - md_m[0] == pytest.approx(0.05 * (-0.5 + 0.2) + 0.02 * (0.2 - 0.5), abs=1e-15)


def test_desired_regressor_drives_the_D_C_laws_with_the_reference():
    p = load_controller(dict(HAND, regressor="desired"), 1, r=2.0, u_max=1e3)
    c = FatController(p, 1, 0.01)
    c.step(0.25, [0.3], [0.5], dtheta=[0.1], theta_d=[0.4], dtheta_d=[0.2], ddtheta_d=[-0.5])
    z = np.array([1.0, math.sin(0.5), math.cos(0.5)])
    S = c.diagnostics()["S"][0]
    W_D, W_C, _, _ = c.weights()
    # dW_D = -(1/q_D)(z ddtheta_d S + sigma_D W_D), dW_C = -(1/q_C)(z dtheta_d S)
    np.testing.assert_allclose(W_D[0, 0], [0.05, 0, 0] - 0.01 / 2.0 * (z * -0.5 * S + 0.1 * np.r_[0.05, 0, 0]),
                               rtol=0, atol=1e-16)
    np.testing.assert_allclose(W_C[0, 0], -0.01 / 4.0 * (z * 0.2 * S + 0.2 * 0.0), rtol=0, atol=1e-16)


def test_hold_saturated_freezes_only_the_clipped_joint():
    """hold_saturated = true: a joint whose command is clipped keeps its weights for that sample."""
    base = dict(K_D=1.0, Kb_hat=0.5, alpha=4.0, velocity="measured")
    args = (0.1, [0.3, 0.3], [0.5, 2.0], [0.1, 0.1], [0.4, 0.4], [0.2, 0.2], [-0.5, -0.5])
    ref = FatController(load_controller(base, 2, r=2.0, u_max=[5.0, 0.1]), 2, 0.01)
    held = FatController(load_controller(dict(base, hold_saturated=True), 2, r=2.0, u_max=[5.0, 0.1]), 2, 0.01)
    u_ref, u_held = ref.step(*args), held.step(*args)
    d = held.diagnostics()
    assert abs(d["u_unsat"][0]) < 5.0 and abs(d["u_unsat"][1]) > 0.1       # joint 2 clipped, joint 1 not
    np.testing.assert_array_equal(u_ref, u_held)                          # the command itself is unchanged
    np.testing.assert_array_equal(held.W[0], ref.W[0])                     # joint 1 learns as without the option
    np.testing.assert_array_equal(held.W[1], np.zeros_like(held.W[1]))     # joint 2 held at its start
    assert np.any(ref.W[1] != 0)


class DesiredIdealPlant(IdealPlant):
    """The ideal plant with regressor = "desired" in theta_md and in the D/C laws."""

    def md(self, t, th, dth, W):
        z = fourier_basis(t, self.g.beta, self.p.omega)
        D_hat, C_hat, g_hat, eta_hat = estimates(W, z)
        thd, dthd, ddthd = self.ref(t)
        return fictitious_control(th, dth, thd, dthd, ddthd, D_hat, C_hat, g_hat, self.g.K_D, self.g.Lambda,
                                  self.g.r_inv, "desired"), z, eta_hat

    def rhs(self, t, x, h=1e-6):
        g = self.g
        th, dth, thm, W = self.split(x)
        (thmd, e, S, v, dv), z, eta_hat = self.md(t, th, dth, W)
        ddth = self.D_i_inv @ (thm - self.r_inv * th)
        _, dthd, ddthd = self.ref(t)
        dW = weight_rates(z, S, np.atleast_1d(dthd), np.atleast_1d(ddthd), thm - thmd, W, g.inv_q, g.sigma)
        a = self.md(t + h, th + h * dth, dth + h * ddth, W + h * dW)[0][0]
        b = self.md(t - h, th - h * dth, dth - h * ddth, W - h * dW)[0][0]
        u, _ = voltage_control(thm, thmd, (a - b) / (2 * h), eta_hat, g.Kb_hat, g.alpha)
        return np.concatenate([dth, ddth, u / self.Kb, dW.ravel()])


def test_desired_regressor_V_dot_of_section_8():
    """Section 8 of docs/derivation.md, n = 1, C = 0: with V' = V + 1/2 Lambda^2 D_i e^2,
    dV'/dt = -(K_D - Lambda D_i) S^2 + S e_theta - Kb_hat alpha e_theta^2 - Lambda^3 D_i e^2."""
    p = load_controller(dict(IDEAL, regressor="desired"), 1, r=2.0, u_max=1e9)
    plant = DesiredIdealPlant(p, **IDEAL_SISO)
    lam, D_i = float(p.Lambda[0]), 0.01

    def V1(t, x):
        V, S, e_theta = plant.V(t, x)
        e = float(np.ravel(x[0] - plant.ref(t)[0])[0])
        return V + 0.5 * lam ** 2 * D_i * e ** 2, S[0], e_theta[0], e

    sol, ts, _ = _run(plant, 5.0, 3)
    h = 1e-6
    for t in (0.05, 0.5, 1.9, 4.5):
        x = sol.sol(t)
        dx = plant.rhs(t, x)
        Vd = (V1(t + h, x + h * dx)[0] - V1(t - h, x - h * dx)[0]) / (2 * h)
        _, S, eth, e = V1(t, x)
        expected = (-(p.K_D[0] - lam * D_i) * S ** 2 + S * eth - p.Kb_hat[0] * p.alpha[0] * eth ** 2
                    - lam ** 3 * D_i * e ** 2)
        assert Vd == pytest.approx(expected, rel=1e-5, abs=1e-10)
    V = np.array([V1(t, sol.sol(t))[0] for t in np.linspace(0, 5.0, 501)])
    assert np.max(np.diff(V)) <= 1e-9 * V[0] and V[-1] < 0.05 * V[0]


def test_default_options_are_the_papers_form():
    p = FatParams(r=(2.0,), u_max=(12.0,))
    assert p.regressor == "measured" and p.hold_saturated is False


def test_Q_g_order_power_divides_the_weight_of_harmonic_order_k_by_k_to_the_p():
    """Q_g_order_power = p: the W_g term of harmonic order k >= 1 learns with Q_g / k^p (docs/derivation.md 10)."""
    n, beta, p = 1, 7, 1.5
    base = load_controller({**HAND, "beta": beta}, n, r=1.0, u_max=10.0)
    fast = load_controller({**HAND, "beta": beta, "Q_g_order_power": p}, n, r=1.0, u_max=10.0)
    assert FatGains.from_params(base, n).inv_q.shape == (n, 2 * n + 2, 1)  # p = 0: one weight per row, the paper
    order = np.array([0, 1, 1, 2, 2, 3, 3], float)
    z, S = fourier_basis(0.37, beta, HAND["omega"]), np.array([0.2])
    args = (z, S, np.array([0.1]), np.array([0.3]), np.array([0.05]),
            np.zeros((n, n, beta)), np.zeros((n, n, beta)), np.zeros((n, beta)), np.zeros((n, beta)))
    g0, g1 = update_rates(*args, base)[2], update_rates(*args, fast)[2]
    want = -(np.maximum(order, 1.0) ** p / HAND["Q_g"]) * z * S[0]
    assert np.allclose(g1[0], want, rtol=1e-14, atol=0) and np.allclose(g0[0], -z * S[0] / HAND["Q_g"], rtol=1e-14)
    # the other columns are not touched
    assert np.array_equal(update_rates(*args, base)[3], update_rates(*args, fast)[3])
    with pytest.raises(ParamError, match="Q_g_order_power"):
        load_controller({"Q_g_order_power": -1.0}, n, r=1.0, u_max=10.0)
