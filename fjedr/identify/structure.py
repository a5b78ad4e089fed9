"""Which parameter combinations a log of (u, theta, theta_m) determines, per model kind.

Without the armature current, and with the electrical time constant La/Ra small
against the sample time, eq. (3) gives i_a = (u - Kb dtheta_m) / Ra, and eqs. (1)-(2)
become, divided by K and by Km/Ra (per joint i)::

    (D(theta) ddtheta + C dtheta + g(theta)) / K = r theta_m - theta                        (1')
    (J Ra/Km) ddtheta_m + (B Ra/Km + Kb) dtheta_m + (K Ra/Km) r (r theta_m - theta) = u      (2')

Every coefficient of (1')-(2') is fixed by the input-output behaviour, nothing else is:
a common factor c on all torques (D, C, g, K, J, B and Km/Ra) leaves (1')-(2') unchanged,
and B Ra/Km and Kb only enter as their sum.  So per joint the identifiable set is

* single link (D = I + m lc^2, g = m g0 lc sin theta):
  ``D/K``, ``m g0 lc/K``, ``J Ra/Km``, ``B Ra/Km + Kb``, ``K Ra/Km``  (5);
* planar two-link (D, C, g linear in a, b, d, g1, g2 of :class:`fjedr.rigid.Planar2Link`):
  ``a/K[1]``, ``b/K[1]``, ``d/K[1]``, ``g1/K[1]``, ``g2/K[1]`` and ``K[2]/K[1]`` (row 2 of
  (1') shares d, b, g2 with row 1, which fixes the ratio of the two stiffnesses), plus
  the three motor combinations of (2') per joint (12 in all).

The rest is fixed by a stated convention (:data:`FIXED`): Ra and Km of joint 1 (and Ra of
the others: their Km/Ra then follows from K[i] Ra[i]/Km[i] and K[i]/K[1]), Kb of every
joint (B follows from B Ra/Km + Kb), La (the simulation keeps the fixed La, so the
electrical lag is modelled, not neglected), the gear ratio r, u_max, g0 and the link
masses (the lengths and inertias then follow; see :func:`rigid_from_base`).  The fixed
values come from a nominal plant file, or the user's own (``--fix Ra=2.5,Km=0.23``).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..core.params import ParamError, PlantParams

__all__ = ["Structure", "structure_for", "structure_of", "has_gravity", "check_gravity", "FIXED", "NOT_IDENTIFIABLE", "rigid_from_base", "base_of"]

FIXED = ("Ra", "Km", "Kb", "La", "r", "u_max", "g0", "masses")
"""What the convention fixes (never estimated): see the module docstring."""

NOT_IDENTIFIABLE = (
    "the common scale of the torques (K, D, m g0 lc, J, B all scale with Km/Ra): fixed by Ra and Km of joint 1",
    "the split of B Ra/Km + Kb into friction and back-EMF: fixed by Kb",
    "La (the electrical pole is far faster than the sample rate): kept at the fixed value",
    "the split of the link's D and m g0 lc into m, lc, I: fixed by the link mass",
)
"""Parameters the signals do not determine without the current (said in every report)."""


def base_of(p: PlantParams) -> np.ndarray:
    """Base rigid-body parameters: single link (D, m g0 lc); two-link (a, b, d, g1, g2) (SI)."""
    rg = p.rigid
    if p.kind == "single_link":
        return np.array([rg.I + rg.m * rg.lc ** 2, rg.m * rg.g0 * rg.lc])
    a = rg.I1 + rg.I2 + rg.m1 * rg.lc1 ** 2 + rg.m2 * (rg.l1 ** 2 + rg.lc2 ** 2)
    return np.array([a, rg.m2 * rg.l1 * rg.lc2, rg.I2 + rg.m2 * rg.lc2 ** 2,
                     rg.g0 * (rg.m1 * rg.lc1 + rg.m2 * rg.l1), rg.g0 * rg.m2 * rg.lc2])


def rigid_from_base(nominal, kind: str, base, physical: bool = True):
    """Rigid parameters with the base parameters ``base`` (see :func:`base_of`), masses and g0 of ``nominal``.

    Single link: lc = m g0 lc / (m g0), I = D - m lc^2.  Two-link: l1 = b g0 / g2,
    lc2 = g2 / (g0 m2), I2 = d - m2 lc2^2, lc1 = (g1/g0 - m2 l1)/m1, I1 = a - I2 - m1 lc1^2 -
    m2 (l1^2 + lc2^2).  With ``physical`` a mass too small for a non-negative inertia
    is raised to the smallest that gives one (single link: I = 0, a point mass; two-link:
    twice the smallest mass for I > 0); without, the inertia may come out negative
    (fine inside a fit, where only the base parameters matter).
    """
    base = [float(v) for v in base]
    g0 = nominal.g0
    if kind == "single_link":
        D, mgl = base
        m = nominal.m
        if mgl == 0.0 or g0 == 0.0:      # no gravity torque: lc and m as given, I makes up D
            lc = nominal.lc if not physical or D - m * nominal.lc ** 2 >= 0 else 0.0
            return dataclasses.replace(nominal, lc=lc, I=D - m * lc ** 2)
        if physical and m * D < (mgl / g0) ** 2:
            m = (mgl / g0) ** 2 / D
        lc = mgl / (g0 * m)
        return dataclasses.replace(nominal, m=m, lc=lc, I=max(D - m * lc ** 2, 0.0) if physical else D - m * lc ** 2)
    a, b, d, g1, g2 = base
    m1, m2 = nominal.m1, nominal.m2
    l1 = b * g0 / g2
    if physical and m2 * d <= (g2 / g0) ** 2:
        m2 = 2.0 * (g2 / g0) ** 2 / d
    lc2 = g2 / (g0 * m2)
    I2 = d - m2 * lc2 ** 2
    c1 = g1 / g0 - m2 * l1               # m1 lc1
    rest = a - I2 - m2 * (l1 ** 2 + lc2 ** 2)
    if physical and m1 * rest <= c1 ** 2:
        m1 = 2.0 * c1 ** 2 / rest if rest > 0 else m1
    lc1 = c1 / m1
    I1 = rest - m1 * lc1 ** 2
    return dataclasses.replace(nominal, m1=m1, m2=m2, l1=l1, lc1=lc1, lc2=lc2, I1=I1, I2=I2)


@dataclasses.dataclass(frozen=True)
class Structure:
    """The identifiable combinations of one model kind and the map back to a plant.

    ``names``: the combinations (ASCII, paper symbols), ``units`` their SI units.
    """

    kind: str
    n: int
    names: tuple
    units: tuple
    gravity: bool = True
    """False for a link in a horizontal plane (g0 = 0): the gravity combination is absent."""

    def combinations(self, p: PlantParams) -> np.ndarray:
        """The identifiable combinations of plant ``p`` (the truth, for a plant file), in :attr:`names` order."""
        j = {k: p.vec(k) for k in ("K", "J", "B", "Km", "Kb", "Ra")}
        base = base_of(p)
        motor = np.concatenate([[j["J"][i] * j["Ra"][i] / j["Km"][i],
                                 j["B"][i] * j["Ra"][i] / j["Km"][i] + j["Kb"][i],
                                 j["K"][i] * j["Ra"][i] / j["Km"][i]] for i in range(self.n)])
        if self.kind == "single_link":
            return np.concatenate([base[:1 + self.gravity] / j["K"][0], motor])
        return np.concatenate([base / j["K"][0], [j["K"][1] / j["K"][0]], motor])

    def plant(self, c, nominal: PlantParams, fixed: dict | None = None, physical: bool = True,
              name: str | None = None) -> PlantParams:
        """The plant with combinations ``c`` and the fixed values of ``nominal`` (overridden by ``fixed``).

        ``fixed``: per-joint arrays for ``Ra``, ``Km`` (joint 1 only is used), ``Kb``, ``La``.
        With ``physical``, a negative friction B is set to 0 and masses are adjusted as
        :func:`rigid_from_base` says (the written plant must load); without, the values
        are exact images of ``c`` (used inside the fit).
        """
        c = np.asarray(c, float)
        n = self.n
        fx = {k: np.asarray((fixed or {}).get(k, nominal.vec(k)), float) * np.ones(n) for k in ("Ra", "Km", "Kb", "La")}
        nb = (1 + self.gravity) if self.kind == "single_link" else 5
        base_K = c[:nb] if self.gravity else np.array([c[0], 0.0])
        motor = c[-3 * n:].reshape(n, 3)
        K1 = motor[0, 2] * fx["Km"][0] / fx["Ra"][0]
        K = np.array([K1] if n == 1 else [K1, c[nb] * K1])
        km_ra = K / motor[:, 2]                        # Km/Ra per joint (joint 1: the fixed one)
        Ra = fx["Ra"]
        Km = km_ra * Ra
        J = motor[:, 0] * km_ra
        B = (motor[:, 1] - fx["Kb"]) * km_ra
        if physical:
            B = np.maximum(B, 0.0)
        base = base_K * K1
        rigid = rigid_from_base(nominal.rigid, self.kind, base, physical)
        tup = lambda v: tuple(float(x) for x in v)  # noqa: E731
        joint = dataclasses.replace(nominal.joint, K=tup(K), J=tup(J), B=tup(B), Km=tup(Km), Ra=tup(Ra),
                                    Kb=tup(fx["Kb"]), La=tup(fx["La"]))
        return dataclasses.replace(nominal, rigid=rigid, joint=joint, name=name or nominal.name,
                                   disturbance=type(nominal.disturbance)(), source="")


def structure_for(kind: str, gravity: bool = True) -> Structure:
    """The :class:`Structure` of ``kind`` (single_link or planar_2link); urdf is refused with the reason.

    ``gravity``: False for a single link in a horizontal plane (g0 = 0 or lc = 0): no m g0 lc/K.
    """
    motor = lambda i: (f"J Ra/Km[{i}]", f"B Ra/Km + Kb[{i}]", f"K Ra/Km[{i}]")  # noqa: E731
    motor_units = ("V*s^2/rad", "V*s/rad", "V/rad")
    if kind == "single_link":
        if not gravity:
            return Structure(kind, 1, ("D/K",) + motor(1), ("s^2",) + motor_units, gravity=False)
        return Structure(kind, 1, ("D/K", "m g0 lc/K") + motor(1), ("s^2", "rad") + motor_units)
    if kind == "planar_2link":
        return Structure(kind, 2, ("a/K[1]", "b/K[1]", "d/K[1]", "g1/K[1]", "g2/K[1]", "K[2]/K[1]") + motor(1)
                         + motor(2), ("s^2",) * 3 + ("rad",) * 2 + ("",) + motor_units * 2)
    if kind == "urdf":
        raise ParamError("--kind", "--kind", kind, "identification of URDF arms is not implemented (their rigid "
                         "part has no closed-form base parameters here); use single_link or planar_2link")
    raise ParamError("--kind", "--kind", kind, "must be single_link or planar_2link")


def has_gravity(p: PlantParams) -> bool:
    """Whether gravity acts on the links of ``p`` (g0 > 0, and for a single link lc > 0)."""
    return p.rigid.g0 > 0 and (p.kind != "single_link" or p.rigid.lc > 0)


def structure_of(p: PlantParams) -> Structure:
    """The :class:`Structure` of the kind of plant ``p``, with or without the gravity combination."""
    check_gravity(p)
    return structure_for(p.kind, has_gravity(p))


def check_gravity(p: PlantParams) -> None:
    """Refuse a two-link nominal plant without gravity: l1 would follow from b/g2, which is then undefined."""
    if p.kind == "planar_2link" and not p.rigid.g0 > 0:
        raise ParamError(p.source or p.name, "rigid.g0", p.rigid.g0, "identifying a two-link arm needs gravity "
                         "(g0 > 0): without it g1/K, g2/K are not in eqs. (1)-(3) and l1 is not identifiable")
