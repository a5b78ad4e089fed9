"""The W_g learning law as a linear internal model (docs/derivation.md section 10)."""
import numpy as np
import pytest

from fjedr.analysis.learning import learning_poles, slowest_learning_decay
from fjedr.core.basis import fourier_basis
from fjedr.core.fat_laws import update_rates
from fjedr.core.fat_params import load_controller


def test_a_sin_cos_pair_of_the_law_is_a_convolution_with_cos():
    """Euler steps of dW_g = -(1/q_k) z S from zero: g_hat = -Ts sum_i S_i [1/q_0 + sum_k cos(k w (t - t_i)) / q_k]."""
    beta, omega, ts, p = 5, 1.3, 0.01, 2.0
    params = load_controller({"Q_g": 3.0, "beta": beta, "omega": omega, "Q_g_order_power": p}, 1, r=1.0, u_max=10.0)
    rng = np.random.default_rng(3)
    S = rng.standard_normal(300)
    W_g = np.zeros((1, beta))
    zero = np.zeros((1, 1, beta))
    for i, s in enumerate(S):
        z = fourier_basis(i * ts, beta, omega)
        W_g = W_g + ts * update_rates(z, [s], [0.0], [0.0], [0.0], zero, zero, W_g, np.zeros((1, beta)), params)[2]
    t = len(S) * ts
    g_hat = float(W_g[0] @ fourier_basis(t, beta, omega))
    lag = t - np.arange(len(S)) * ts
    kernel = 1.0 / 3.0 + sum(np.cos(k * omega * lag) * k ** p / 3.0 for k in (1, 2))
    assert g_hat == pytest.approx(-ts * float(S @ kernel), rel=1e-12, abs=1e-14)


def test_constant_term_only_gives_the_cubic_by_hand():
    """C = c/s: D_i s^3 + K_D s^2 + (K_D Lambda + k_g + c) s + c Lambda = 0."""
    c, D_i, K_D, lam, kg = 0.4, 0.005, 0.2, 7.0, 0.1
    want = np.sort_complex(np.roots([D_i, K_D, K_D * lam + kg + c, c * lam]))
    assert np.allclose(np.sort_complex(learning_poles([c], 1.0, D_i, K_D, lam, kg)), want)


def test_high_gain_on_the_constant_term_alone_leaves_a_lightly_damped_mode_near_omega():
    """The zeros of C interlace its poles on the imaginary axis: large c_0 puts one just below omega."""
    a = dict(omega=0.4 * np.pi, D_i=0.0053, K_D=0.19, Lambda=7.55, k_g=0.14)
    q = 1 / 5.79
    equal, const6 = slowest_learning_decay([q, q, q], **a), slowest_learning_decay([6 * q, q, q], **a)
    assert const6 < 0.2 * equal
    slow = max(learning_poles([6 * q, q, q], **a), key=lambda s: s.real)
    assert 0.8 * a["omega"] < abs(slow.imag) < a["omega"]
    assert slowest_learning_decay([1 / 9.09, 1 / 9.09, 4 / 9.09], **a) > 2 * equal  # Q_g / k^2


def test_bad_gains_are_refused():
    with pytest.raises(ValueError, match="gains"):
        learning_poles([-1.0], 1.0, 0.005, 0.2, 7.0)
