"""The tables of a URDF arm for the C plant: Pinocchio's model of the file, joint by joint.

The C plant (``plant.c``, kind ``urdf``) computes D(theta), C(theta, dtheta) and g(theta) of a
serial chain of revolute joints from, per joint i (0-based, in chain order):

* ``R[i]``, ``p[i]``: the joint's placement in the frame of joint i - 1 (the world for i = 0) at
  zero angle (rotation, translation in m): Pinocchio's ``model.jointPlacements``;
* ``axis[i]``: the unit rotation axis in the joint's own frame;
* ``mass[i]`` (kg), ``com[i]`` (m), ``inertia[i]`` (kg*m^2 about the centre of mass): the link the
  joint moves, in the joint's frame: Pinocchio's ``model.inertias`` (fixed joints of the URDF
  already merged into their parent link, as Pinocchio does).

The numbers are read from the Pinocchio model that :class:`fjedr.core.rigid.UrdfArm` builds, so
they are exactly those the in-process plant uses.  Anything else than a serial chain of revolute
joints (a prismatic, continuous, floating or planar joint, a tree, more than :data:`CHAIN_NMAX`
joints) is refused with one :class:`~fjedr.core.params.ParamError` naming the joint.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ...core.params import ParamError
from ...core.rigid import UrdfArm

__all__ = ["ChainTables", "chain_tables", "CHAIN_NMAX"]

CHAIN_NMAX = 6
"""Most joints of a URDF chain in the C plant (``PLANT_NMAX`` of the engine library)."""

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
_KINDS = {"Planar": "planar", "P": "prismatic", "RUB": "continuous (unbounded revolute)", "FreeFlyer": "floating", "Spherical": "spherical", "Translation": "translation", "Composite": "composite",
          "Mimic": "mimic", "Helical": "helical", "Universal": "universal"}


@dataclasses.dataclass(frozen=True)
class ChainTables:
    """Per-joint tables of a serial revolute chain (arrays with n rows, see the module docstring)."""

    names: tuple
    R: np.ndarray        # (n, 3, 3)
    p: np.ndarray        # (n, 3)
    axis: np.ndarray     # (n, 3)
    mass: np.ndarray     # (n,)
    com: np.ndarray      # (n, 3)
    inertia: np.ndarray  # (n, 3, 3)

    @property
    def n(self) -> int:
        return len(self.names)


def _kind_of(shortname: str) -> str:
    core = shortname.removeprefix("JointModel")
    for prefix, kind in _KINDS.items():
        if core.startswith(prefix):
            return kind
    return core


def chain_tables(params, nmax: int = CHAIN_NMAX) -> ChainTables:
    """The :class:`ChainTables` of a validated :class:`~fjedr.core.params.PlantParams` of kind ``urdf``.

    Raises
    ------
    ParamError
        (key ``rigid.urdf``) if the file is not a serial chain of at most ``nmax`` revolute joints.
    """
    where = params.source or params.name
    urdf = params.rigid.urdf
    rule = f"the native plant handles serial chains of at most {nmax} revolute joints only"
    model = UrdfArm(params.rigid).model
    names = tuple(model.names[i] for i in range(1, model.njoints))
    R, p, axis, mass, com, inertia = [], [], [], [], [], []
    for i in range(1, model.njoints):
        joint, name = model.joints[i], model.names[i]
        short = joint.shortname()
        if short in _AXES:
            a = np.array(_AXES[short])
        elif short == "JointModelRevoluteUnaligned":
            a = np.array(joint.extract().axis, float)
        else:
            raise ParamError(where, "rigid.urdf", urdf, f"joint {name!r} is {_kind_of(short)}: {rule}")
        parent = int(model.parents[i])
        if parent != i - 1:
            raise ParamError(where, "rigid.urdf", urdf, f"joint {name!r} hangs from {model.names[parent]!r}, not from "
                             f"the joint before it ({model.names[i - 1]!r}): the file is a tree; {rule}")
        placement, link = model.jointPlacements[i], model.inertias[i]
        R.append(np.array(placement.rotation, float))
        p.append(np.array(placement.translation, float))
        axis.append(a)
        mass.append(float(link.mass))
        com.append(np.array(link.lever, float))
        inertia.append(np.array(link.inertia, float))
    if not 1 <= len(names) <= nmax:
        raise ParamError(where, "rigid.urdf", urdf, f"has {len(names)} moving joints: {rule}")
    return ChainTables(names, np.array(R), np.array(p), np.array(axis), np.array(mass), np.array(com),
                       np.array(inertia))
