"""Rigid-body terms D, C, g of eq. (1): closed forms against Pinocchio, physical invariants."""
from __future__ import annotations

import functools

import numpy as np
import pytest

from fjedr.core.params import UrdfParams, load_plant
from fjedr.core.plant import Plant
from fjedr.core.rigid import Planar2Link, UrdfArm, make_rigid


@functools.lru_cache(maxsize=None)
def rigid_of(model_name):
    return make_rigid(load_plant(model_name))


def random_states(n, count=20, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-np.pi, np.pi, n), rng.uniform(-5.0, 5.0, n)


# ------------------------------------------------------------ URDF == closed form
@pytest.fixture(scope="module")
def planar_pair(data_dir):
    closed = Planar2Link(load_plant("two_link_planar").rigid)
    urdf = UrdfArm(UrdfParams(urdf=str(data_dir / "planar_2link.urdf"), g0=closed.p.g0))
    return closed, urdf


def test_planar_urdf_matches_closed_form(planar_pair):
    closed, urdf = planar_pair
    assert urdf.n == 2
    for theta, dtheta in random_states(2, count=50):
        np.testing.assert_allclose(urdf.D(theta), closed.D(theta), rtol=0, atol=1e-9)
        np.testing.assert_allclose(urdf.C(theta, dtheta), closed.C(theta, dtheta), rtol=0, atol=1e-9)
        np.testing.assert_allclose(urdf.g(theta), closed.g(theta), rtol=0, atol=1e-9)
        assert urdf.potential(theta) == pytest.approx(closed.potential(theta), abs=1e-9)


def test_planar_urdf_plant_matches_closed_form_plant(data_dir):
    closed = Plant(load_plant("two_link_planar"))
    urdf = Plant(load_plant(data_dir / "planar_2link_urdf.toml"))
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.concatenate((rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2),
                            rng.uniform(-100, 100, 2), rng.uniform(-200, 200, 2), rng.uniform(-5, 5, 2)))
        u = rng.uniform(-24, 24, 2)
        np.testing.assert_allclose(urdf.rhs(x, u), closed.rhs(x, u), rtol=1e-9, atol=1e-9)
        assert urdf.energy(x) == pytest.approx(closed.energy(x), rel=1e-12)


# ------------------------------------------------------------ invariants, every model
def test_D_symmetric_positive_definite(model_name):
    rg = rigid_of(model_name)
    for theta, _ in random_states(rg.n, count=50, seed=1):
        D = rg.D(theta)
        assert D.shape == (rg.n, rg.n)
        np.testing.assert_allclose(D, D.T, rtol=0, atol=1e-14)
        assert np.linalg.eigvalsh(D).min() > 0.0


def dD_dt(rg, theta, dtheta, eps=1e-6):
    """dD/dt = sum_k dD/dtheta_k dtheta_k by a central difference along dtheta."""
    return (rg.D(theta + eps * dtheta) - rg.D(theta - eps * dtheta)) / (2 * eps)


def test_Ddot_minus_2C_skew_symmetric(model_name):
    rg = rigid_of(model_name)
    for theta, dtheta in random_states(rg.n, seed=2):
        N = dD_dt(rg, theta, dtheta) - 2 * rg.C(theta, dtheta)
        scale = np.abs(rg.D(theta)).max() * np.abs(dtheta).max()
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7 * scale)


def test_C_dtheta_is_lagrangian_coriolis_vector(model_name):
    # d/dt(D dtheta) - d/dtheta(dtheta' D dtheta / 2) = C dtheta: C is not only skew-consistent
    # but gives the right Coriolis/centrifugal torques.
    rg = rigid_of(model_name)
    eps = 1e-6
    for theta, dtheta in random_states(rg.n, seed=4):
        grad = np.array([(dtheta @ rg.D(theta + eps * e) @ dtheta - dtheta @ rg.D(theta - eps * e) @ dtheta)
                         / (4 * eps) for e in np.eye(rg.n)])
        expected = dD_dt(rg, theta, dtheta) @ dtheta - grad
        scale = np.abs(rg.D(theta)).max() * np.abs(dtheta).max() ** 2
        np.testing.assert_allclose(rg.C(theta, dtheta) @ dtheta, expected, atol=1e-7 * scale)


def test_g_is_gradient_of_potential(model_name):
    rg = rigid_of(model_name)
    eps = 1e-6
    for theta, _ in random_states(rg.n, seed=5):
        grad = np.array([(rg.potential(theta + eps * e) - rg.potential(theta - eps * e)) / (2 * eps)
                         for e in np.eye(rg.n)])
        np.testing.assert_allclose(rg.g(theta), grad, atol=1e-6 * max(1.0, np.abs(grad).max()))


def test_zero_configuration_is_rest_with_zero_potential(model_name):
    rg = rigid_of(model_name)
    zero = np.zeros(rg.n)
    np.testing.assert_allclose(rg.g(zero), 0.0, atol=1e-12)
    assert rg.potential(zero) == pytest.approx(0.0, abs=1e-12)
    # Hanging down is the minimum of the potential: a stable (or neutral) equilibrium.
    for theta, _ in random_states(rg.n, seed=6):
        assert rg.potential(theta) >= -1e-12


# ------------------------------------------------------------ arm3 specifics
def test_arm3_inertia_well_conditioned():
    rg = rigid_of("arm3")
    assert rg.n == 3
    rng = np.random.default_rng(7)
    eig = np.array([np.linalg.eigvalsh(rg.D(rng.uniform(-np.pi, np.pi, 3))) for _ in range(500)])
    assert eig[:, 0].min() > 5e-3          # kg*m^2; global minimum is 6.7e-3 at theta = 0
    assert eig[:, -1].max() < 0.35
    # The shoulder offset keeps the yaw inertia away from zero at every configuration.
    d11 = [rg.D(rng.uniform(-np.pi, np.pi, 3))[0, 0] for _ in range(500)]
    assert min(d11) > 9e-3
    # The yaw axis is vertical: no gravity torque on it anywhere.
    for _ in range(20):
        assert abs(rg.g(rng.uniform(-np.pi, np.pi, 3))[0]) < 1e-12
