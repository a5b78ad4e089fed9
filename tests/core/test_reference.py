"""Reference trajectories: the paper's sinusoid and the quintic move, values and derivatives."""
import math

import numpy as np
import pytest

from fjedr.core.params import ParamError
from fjedr.core.reference import paper_sinusoid, quintic


def _fd(ref, t, h=1e-6):
    """Central differences of theta_d and dtheta_d."""
    (a, da, _), (b, db, _) = ref(t - h), ref(t + h)
    return (b - a) / (2 * h), (db - da) / (2 * h)


def test_paper_sinusoid_values_and_derivatives():
    ref = paper_sinusoid(1.0, 0.5, 0.2)
    th, dth, ddth = ref(0.0)
    assert th == pytest.approx(1.0) and dth == pytest.approx(-0.5 * 0.4 * math.pi) and ddth == pytest.approx(0.0)
    assert ref(1.25)[0] == pytest.approx(0.5)          # 1 - 0.5 sin(0.4 pi * 1.25) = 0.5
    for t in (0.3, 2.0, 7.7):
        d1, d2 = _fd(ref, t)
        assert ref(t)[1] == pytest.approx(d1, rel=1e-6) and ref(t)[2] == pytest.approx(d2, rel=1e-5, abs=1e-7)


def test_paper_sinusoid_broadcasts_per_joint():
    ref = paper_sinusoid([0.8, 0.6], 0.4, 0.2, n=2)
    th, dth, ddth = ref(0.0)
    assert th.shape == dth.shape == ddth.shape == (2,)
    np.testing.assert_allclose(th, [0.8, 0.6])


def test_quintic_rest_to_rest():
    ref = quintic([0.0, 1.0], [1.0, -1.0], 1.0, 3.0, n=2)
    for t, q in ((0.0, [0.0, 1.0]), (1.0, [0.0, 1.0]), (2.0, [0.5, 0.0]), (3.0, [1.0, -1.0]), (9.0, [1.0, -1.0])):
        np.testing.assert_allclose(ref(t)[0], q, atol=1e-12)
    for t in (1.0, 3.0):
        np.testing.assert_allclose(ref(t)[1], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref(t)[2], 0.0, atol=1e-12)
    d1, d2 = _fd(ref, 1.7)
    np.testing.assert_allclose(ref(1.7)[1], d1, rtol=1e-6)
    np.testing.assert_allclose(ref(1.7)[2], d2, rtol=1e-5)


def test_quintic_needs_positive_duration():
    with pytest.raises(ParamError, match="reference.t1"):
        quintic(0.0, 1.0, 2.0, 2.0)
