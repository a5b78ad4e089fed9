"""The filtered backward difference y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + Ts)."""
import numpy as np
import pytest

from fjedr.core.differentiator import filtered_derivative

TS = 0.01


def test_tau_zero_is_the_backward_difference():
    assert filtered_derivative(0.31, 0.30, 123.0, 0.0, TS) == pytest.approx(1.0, rel=1e-12)


def test_one_step_by_hand():
    # tau = 0.02: y = (0.02 * 2.0 + 0.05) / 0.03 = 3.0
    assert filtered_derivative(1.05, 1.0, 2.0, 0.02, TS) == pytest.approx(3.0, rel=1e-12)


def test_ramp_converges_to_its_slope_with_the_filter_time_constant():
    tau, slope = 0.05, 2.0
    y, x_prev = 0.0, 0.0
    ys = []
    for k in range(1, 200):
        x = slope * k * TS
        y = filtered_derivative(x, x_prev, y, tau, TS)
        x_prev = x
        ys.append(y)
    assert ys[-1] == pytest.approx(slope, rel=1e-9)
    # backward Euler of s/(tau s + 1): the error shrinks by tau/(tau + Ts) per sample
    err = slope - np.array(ys[:40])                    # while the error is far above rounding
    np.testing.assert_allclose(err[1:] / err[:-1], tau / (tau + TS), rtol=1e-6)


def test_vectors_per_joint():
    y = filtered_derivative(np.array([1.0, 2.0]), np.array([0.0, 1.0]), np.zeros(2), 0.0, TS)
    np.testing.assert_allclose(y, [100.0, 100.0])
