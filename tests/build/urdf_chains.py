"""URDF serial chains written in a test's tmp_path: links, joints and arm3's plant table around them.

Shared by the native URDF tests (tests/build/test_native_urdf.py, tests/build/test_native_engine.py).
"""
from __future__ import annotations

import dataclasses

from fjedr.core.params import UrdfParams, load_plant

__all__ = ["link_xml", "joint_xml", "chain_plant"]


def link_xml(name: str, z: float = -0.3) -> str:
    """A URDF link with a rotated, offset inertial and a full inertia tensor (centre of mass at z)."""
    return (f'<link name="{name}"><inertial><origin xyz="0.01 0.02 {z}" rpy="0.1 -0.2 0.3"/><mass value="0.7"/>'
            '<inertia ixx="0.004" ixy="0.0003" ixz="-0.0002" iyy="0.005" iyz="0.0001" izz="0.002"/></inertial></link>')


def joint_xml(name: str, parent: str, child: str, kind: str = "revolute", axis: str = "0 1 0",
              xyz: str = "0.05 0 -0.3", rpy: str = "0.2 0.1 -0.4") -> str:
    """A URDF joint ``parent`` -> ``child`` of type ``kind`` with a rotated placement."""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            '<limit lower="-3" upper="3" effort="10" velocity="5"/></joint>')


def chain_plant(tmp_path, body: str, n: int, name: str = "chain.urdf"):
    """arm3's plant table with the rigid body of the URDF ``body`` (n joints), the file written in ``tmp_path``."""
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?><robot name="t"><link name="base"/>{body}</robot>')
    arm3 = load_plant("arm3")
    pick = [0, 1, 2, 2, 1, 0][:n]
    joint = dataclasses.replace(arm3.joint, **{k: tuple(getattr(arm3.joint, k)[i] for i in pick)
                                               for k in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra", "u_max")})
    return dataclasses.replace(arm3, n=n, rigid=UrdfParams(str(path), 9.81), joint=joint)
