"""Rigid-body terms D(theta), C(theta, dtheta), g(theta) of eq. (1).

Three sources, one interface (``n``, ``D``, ``C``, ``g``, ``potential``):

* :class:`SingleLink`: one link on a horizontal axis, closed form;
* :class:`Planar2Link`: two links in a vertical plane, closed form;
* :class:`UrdfArm`: any serial arm of revolute joints from a URDF file, by Pinocchio.

Angles are link-side, in rad; theta = 0 hangs straight down (gravity along -z), so
the arm at rest with theta = 0 is an equilibrium. C is the Christoffel-symbol
Coriolis matrix, for which dD/dt - 2C is skew-symmetric.
"""
from __future__ import annotations

import numpy as np

from .params import Planar2LinkParams, PlantParams, SingleLinkParams, UrdfParams
from .extras import require

__all__ = ["SingleLink", "Planar2Link", "UrdfArm", "make_rigid"]


class SingleLink:
    """D = I + m lc^2, C = 0, g = m g0 lc sin(theta).

    Also offers the closed-form :meth:`link_acceleration`, which
    :class:`fjedr.core.plant.Plant` uses instead of assembling and solving eq. (1), and
    its part that is nonlinear at rest, :meth:`nonlinear_acceleration`.
    """

    n = 1

    def __init__(self, p: SingleLinkParams):
        self.p = p
        self._D = np.array([[p.I + p.m * p.lc**2]])
        self._mgl = p.m * p.g0 * p.lc
        self._C = np.zeros((1, 1))
        # (1,) arrays: numpy multiplies array by array faster than by a Python float
        self._D_1, self._mgl_1 = self._D[0], np.array([self._mgl])
        # m g0 lc / D: the coefficient of nonlinear_acceleration (a batch stacks it, fjedr.sim.batch)
        self.nonlinear_gain = self._mgl_1 / self._D_1

    def D(self, theta):
        return self._D

    def C(self, theta, dtheta):
        return self._C

    def g(self, theta):
        return np.array([self._mgl * np.sin(theta[0])])

    def link_acceleration(self, theta, dtheta, tau_s):
        """ddtheta of eq. (1) in closed form: (tau_s - m g0 lc sin(theta)) / D (C = 0)."""
        return (tau_s - self._mgl_1 * np.sin(theta)) / self._D_1

    def nonlinear_acceleration(self, theta, out=None):
        """The part of :meth:`link_acceleration` that is not linear in the state:
        m g0 lc (theta - sin theta) / D, zero with its slope at theta = 0 (into ``out`` if given)."""
        return np.multiply(self.nonlinear_gain, theta - np.sin(theta), out=out)

    def potential(self, theta):
        """Gravity potential energy in J, zero hanging down."""
        return self._mgl * (1.0 - np.cos(theta[0]))


class Planar2Link:
    """Two-link arm in a vertical plane (joint 2 angle relative to link 1).

    With a = I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2), b = m2 l1 lc2, d = I2 + m2 lc2^2:
    D = [[a + 2b cos q2, d + b cos q2], [d + b cos q2, d]],
    C = b sin q2 [[-dq2, -(dq1 + dq2)], [dq1, 0]],
    g = g0 [(m1 lc1 + m2 l1) sin q1 + m2 lc2 sin(q1 + q2), m2 lc2 sin(q1 + q2)].
    """

    n = 2

    def __init__(self, p: Planar2LinkParams):
        self.p = p
        self.a = p.I1 + p.I2 + p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2)
        self.b = p.m2 * p.l1 * p.lc2
        self.d = p.I2 + p.m2 * p.lc2**2
        self.g1 = p.g0 * (p.m1 * p.lc1 + p.m2 * p.l1)
        self.g2 = p.g0 * p.m2 * p.lc2

    def D(self, theta):
        c2 = self.b * np.cos(theta[1])
        return np.array([[self.a + 2 * c2, self.d + c2], [self.d + c2, self.d]])

    def C(self, theta, dtheta):
        h = self.b * np.sin(theta[1])
        return h * np.array([[-dtheta[1], -(dtheta[0] + dtheta[1])], [dtheta[0], 0.0]])

    def g(self, theta):
        s12 = np.sin(theta[0] + theta[1])
        return np.array([self.g1 * np.sin(theta[0]) + self.g2 * s12, self.g2 * s12])

    def potential(self, theta):
        return self.g1 * (1 - np.cos(theta[0])) + self.g2 * (1 - np.cos(theta[0] + theta[1]))


class UrdfArm:
    """A serial arm of revolute joints from URDF; D by CRBA, C and g by Pinocchio."""

    def __init__(self, p: UrdfParams):
        pin = require("pinocchio")  # optional heavy dependency (fjedr[urdf]), only for URDF arms

        self.p = p
        self._pin = pin
        self.model = pin.buildModelFromUrdf(p.urdf)
        self.model.gravity.linear = np.array([0.0, 0.0, -p.g0])
        self.data = self.model.createData()
        self.n = self.model.nv
        self._U0 = pin.computePotentialEnergy(self.model, self.data, np.zeros(self.model.nq))

    def D(self, theta):
        M = self._pin.crba(self.model, self.data, np.asarray(theta, float))
        return np.triu(M) + np.triu(M, 1).T

    def C(self, theta, dtheta):
        return self._pin.computeCoriolisMatrix(self.model, self.data, np.asarray(theta, float),
                                               np.asarray(dtheta, float)).copy()

    def g(self, theta):
        return self._pin.computeGeneralizedGravity(self.model, self.data, np.asarray(theta, float)).copy()

    def potential(self, theta):
        return self._pin.computePotentialEnergy(self.model, self.data, np.asarray(theta, float)) - self._U0


def make_rigid(p: PlantParams):
    """The rigid-body model of a plant parameter set."""
    return {"single_link": SingleLink, "planar_2link": Planar2Link, "urdf": UrdfArm}[p.kind](p.rigid)
