import math

import numpy as np
import pytest

from fjedr.core.basis import DEFAULT_BETA, DEFAULT_OMEGA, fourier_basis, fourier_basis_dot


def test_defaults_are_the_paper_values():
    assert DEFAULT_BETA == 5
    assert DEFAULT_OMEGA == pytest.approx(0.4 * math.pi)


def test_values_at_known_times():
    w = 0.4 * math.pi
    # t = 0: sines vanish, cosines are 1
    np.testing.assert_allclose(fourier_basis(0.0), [1.0, 0.0, 1.0, 0.0, 1.0], atol=1e-15)
    # quarter period of the fundamental: w t = pi/2, 2 w t = pi
    t = (math.pi / 2) / w
    np.testing.assert_allclose(fourier_basis(t), [1.0, 1.0, 0.0, 0.0, -1.0], atol=1e-15)
    # generic time, written out
    t, beta, om = 0.37, 7, 1.9
    expected = [1.0, math.sin(om * t), math.cos(om * t), math.sin(2 * om * t), math.cos(2 * om * t),
                math.sin(3 * om * t), math.cos(3 * om * t)]
    np.testing.assert_allclose(fourier_basis(t, beta, om), expected, rtol=0, atol=1e-15)  # cos is evaluated as sin(x + pi/2)
    assert fourier_basis(t, 1, om).tolist() == [1.0]
    assert fourier_basis(t, 2, om).shape == (2,)


def test_constant_term_is_exactly_one():
    for t in (0.0, 1e-3, 12.345, 1e4):
        assert fourier_basis(t)[0] == 1.0


def test_derivative_matches_central_difference():
    for beta, om in ((5, 0.4 * math.pi), (6, 3.0)):
        for t in (0.0, 0.8, 4.1):
            h = 1e-6
            fd = (fourier_basis(t + h, beta, om) - fourier_basis(t - h, beta, om)) / (2 * h)
            np.testing.assert_allclose(fourier_basis_dot(t, beta, om), fd, atol=1e-8)
    assert fourier_basis_dot(1.0)[0] == 0.0


def test_invalid_arguments():
    with pytest.raises(ValueError):
        fourier_basis(0.0, 0)
    with pytest.raises(ValueError):
        fourier_basis(0.0, 5, -1.0)
