"""The C plant of a URDF serial chain (kind urdf in plant.c): D, C, g against Pinocchio, refusals, the plant, the loop."""
from __future__ import annotations

import numpy as np
import pytest

from fjedr.build.native.plant_lib import NativePlant
from fjedr.build.native.urdf import chain_tables
from fjedr.core.integrate import Integrator
from fjedr.core.params import ParamError, load_plant
from fjedr.core.plant import Plant
from fjedr.core.presets import make_controller
from fjedr.core.rigid import UrdfArm
from fjedr.sim.loop import simulate
from loops import fat_loop, loop_cases
from test_native_plant import TOL_THETA, native_loop, presets
from urdf_chains import chain_plant, joint_xml, link_xml

TOL = 1e-12  # relative to max(1, |value|)


def _skewed_chain(tmp_path, n: int = 5):
    """n revolute joints with rotated placements, unaligned and negative axes, full inertia tensors, a fixed tool."""
    axes = ["0 0 1", "0 1 0", "1 0 0", "0.6 0 0.8", "0 -1 0", "0 0 1"]
    body = "".join(joint_xml(f"j{i}", f"l{i}" if i else "base", f"l{i + 1}", axis=axes[i]) + link_xml(f"l{i + 1}")
                   for i in range(n))
    body += joint_xml("tool", f"l{n}", "tool", kind="fixed", xyz="0 0 -0.1") + link_xml("tool", z=-0.05)
    return chain_plant(tmp_path, body, n)


def _worst(p, states: int = 1000, seed: int = 7):
    arm, nat = UrdfArm(p.rigid), NativePlant(p, python_plan=False)
    rng = np.random.default_rng(seed)
    worst = {"D": 0.0, "C": 0.0, "g": 0.0}
    for _ in range(states):
        q, v = rng.uniform(-np.pi, np.pi, p.n), rng.normal(0.0, 5.0, p.n)
        got = dict(zip("DCg", nat.rigid_terms(q, v)))
        ref = {"D": arm.D(q), "C": arm.C(q, v), "g": arm.g(q)}
        for k in worst:
            worst[k] = max(worst[k], float(np.max(np.abs(got[k] - ref[k]) / np.maximum(1.0, np.abs(ref[k])))))
    return worst


def test_arm3_terms_equal_pinocchio_at_1000_random_states():
    worst = _worst(load_plant("arm3"))
    assert max(worst.values()) <= TOL, worst


def test_skewed_five_joint_chain_terms_equal_pinocchio(tmp_path):
    """Rotated joint placements, an unaligned and a negative axis, full inertia tensors, a fixed joint merged."""
    p = _skewed_chain(tmp_path)
    t = chain_tables(p)
    assert t.n == 5 and not np.allclose(t.R[0], np.eye(3)) and np.count_nonzero(t.axis[3]) == 2
    worst = _worst(p, states=300)
    assert max(worst.values()) <= TOL, worst


def test_tables_are_pinocchios_model():
    p = load_plant("arm3")
    t, model = chain_tables(p), UrdfArm(p.rigid).model
    assert t.names == ("base_yaw", "shoulder_pitch", "elbow_pitch")
    for i in range(3):
        assert np.array_equal(t.p[i], model.jointPlacements[i + 1].translation)
        assert np.array_equal(t.inertia[i], model.inertias[i + 1].inertia)
        assert t.mass[i] == model.inertias[i + 1].mass
    assert np.array_equal(t.axis, [[0, 0, 1], [0, 1, 0], [0, 1, 0]])


@pytest.mark.parametrize("case,message", [
    ("prismatic", r"rigid\.urdf = .*joint 'j1' is prismatic: the native plant handles serial chains of at most 6 "
                  r"revolute joints only"),
    ("continuous", r"joint 'j1' is continuous \(unbounded revolute\)"),
    ("tree", r"joint 'j2' hangs from 'universe', not from the joint before it \('j1'\): the file is a tree"),
    ("seven", r"has 7 moving joints: the native plant handles serial chains of at most 6 revolute joints only"),
])
def test_other_joints_and_trees_are_refused_with_one_message(tmp_path, case, message):
    if case == "seven":
        body = "".join(joint_xml(f"j{i}", f"l{i}" if i else "base", f"l{i + 1}") + link_xml(f"l{i + 1}") for i in range(7))
        n = 6
    else:
        second = {"prismatic": joint_xml("j1", "l1", "l2", kind="prismatic"),
                  "continuous": joint_xml("j1", "l1", "l2", kind="continuous"),
                  "tree": joint_xml("j1", "l1", "l2") + link_xml("l3") + joint_xml("j2", "base", "l3")}[case]
        body = joint_xml("j0", "base", "l1") + link_xml("l1") + second + link_xml("l2")
        n = 2
    p = chain_plant(tmp_path, body, n)
    with pytest.raises(ParamError, match=message) as err:
        NativePlant(p)
    assert len(str(err.value).splitlines()) == 1


# ---------------------------------------------------------------------- the plant step (ETDRK4 interval)
def test_linear_part_and_substeps_match():
    """A by the same central differences of the C terms: equal to their rounding amplified by 1 / (2 eps) = 5e5
    (measured: 1.1e-11 in an entry of 5238 1/s^2; g built from relative levers, not world positions, keeps the
    small lever of a slightly turned link accurate: from world positions the entries differed by 3.1e-9)."""
    p = load_plant("arm3")
    integ, nat = Integrator(Plant(p)), NativePlant(p)
    info = nat.info()
    assert np.max(np.abs(info["A"] - integ.A)) <= 1e-15 * np.max(np.abs(integ.A))
    assert info["omega_max"] == pytest.approx(integ.omega_max, rel=1e-12)
    for dt in (1e-4, 1e-3, 0.01, 0.02, 0.1):
        assert nat.substeps(dt) == integ.substeps(dt)


def test_one_interval_matches_from_random_states():
    p = load_plant("arm3")
    integ, nat = Integrator(Plant(p)), NativePlant(p)
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = rng.normal(0.0, 1.0, 15)
        u, phi = rng.normal(0.0, 8.0, 3), rng.normal(0.0, 1.0, 3)
        for dt in (0.001, 0.01):
            a, b = integ.step(x, dt, u, phi), nat.step(x, dt, u, phi)
            assert np.max(np.abs(a - b)) <= 1e-13 * max(1.0, np.max(np.abs(a)))


def test_open_loop_20s_matches_python_plant():
    """Sinusoidal voltages on the three joints (the arm swings to 2.8 rad): theta within 1e-12 rad over 20 s."""
    p = load_plant("arm3")
    integ, nat = Integrator(Plant(p)), NativePlant(p)
    x_py = x_c = np.zeros(15)
    worst = 0.0
    for k in range(2000):
        u = 6.0 * np.sin(np.array([0.7, 1.3, 2.1]) * k * 0.01)
        x_py, x_c = integ.step(x_py, 0.01, u), nat.step(x_c, 0.01, u)
        worst = max(worst, float(np.max(np.abs(x_py[:3] - x_c[:3]))))
    assert np.max(np.abs(x_py[:3])) > 1.0 and worst <= TOL_THETA, worst


@pytest.mark.parametrize("model,stop_time", loop_cases(["arm3"]))
def test_closed_loop_20s_matches_python_plant(model, stop_time):
    """Every shipped FAT preset of arm3 with its Python controller, 20 s at Ts = 10 ms (5 s in the fast suite):
    theta within 1e-12 rad."""
    p = load_plant(model)
    for spec in presets(model):
        ref = fat_loop(model, stop_time) if spec == "fat" else \
            simulate(p, make_controller(spec, p, 0.01)[0], stop_time=stop_time, ts=0.01)
        rows = native_loop(p, make_controller(spec, p, 0.01)[0], stop_time)
        assert np.max(np.abs(rows[:, :3] - ref.joint("theta", 3))) <= TOL_THETA, spec
        assert np.max(np.abs(rows[:, 15:] - ref.joint("u", 3))) <= 1e-10, spec


@pytest.mark.parametrize("model,stop_time", loop_cases(["arm3"]))
def test_closed_loop_with_the_plan_computed_in_c(model, stop_time):
    """The C code's own linear part and stage matrices: within 1e-10 rad of the Python plant over 20 s (5 s in the
    fast suite)."""
    p = load_plant(model)
    ref = fat_loop(model, stop_time)
    rows = native_loop(p, make_controller("fat", p, 0.01)[0], stop_time, python_plan=False)
    assert np.max(np.abs(rows[:, :3] - ref.joint("theta", 3))) <= 1e-10


def test_energy_matches():
    p = load_plant("arm3")
    plant, nat = Plant(p), NativePlant(p)
    rng = np.random.default_rng(5)
    for _ in range(200):
        x = rng.normal(0.0, 2.0, 15)
        assert nat.energy(x) == pytest.approx(plant.energy(x), rel=1e-13, abs=1e-13)
