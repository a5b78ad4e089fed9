"""Plant parameter files: every class of invalid file gives one ParamError naming file, key, value, rule."""
from __future__ import annotations

import copy
import math
import shutil

import pytest

from fjedr.core.params import ParamError, load_plant

SINGLE = {
    "name": "bad_rig",
    "n": 1,
    "rigid": {"kind": "single_link", "m": 0.353, "lc": 0.15, "I": 2.65e-3},
    "joint": {"K": [2.0], "J": [2.0e-3], "B": [5.0e-3], "r": [1.0], "Km": [0.234], "Kb": [0.26],
              "La": [2.5e-3], "Ra": [2.5], "u_max": [12.0]},
}

PLANAR = {
    "name": "bad_planar",
    "n": 2,
    "rigid": {"kind": "planar_2link", "m1": 1.0, "m2": 0.6, "l1": 0.3, "lc1": 0.15, "lc2": 0.125,
              "I1": 7.5e-3, "I2": 3.125e-3},
    "joint": {"K": [20.0, 20.0], "J": [8e-6, 8e-6], "B": [8e-6, 8e-6], "r": [0.02, 0.02],
              "Km": [0.0144, 0.0144], "Kb": [0.016, 0.016], "La": [2e-3, 2e-3], "Ra": [2.0, 2.0],
              "u_max": [24.0, 24.0]},
}


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def toml_text(data):
    """A small TOML writer: top-level scalars first, then one [table] per dict."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def write_plant(tmp_path, data, name="plant.toml"):
    path = tmp_path / name
    path.write_text(toml_text(data))
    return path


def expect_error(path, key, value_text, rule_text):
    """load_plant(path) raises one ParamError naming file, key, value and rule."""
    with pytest.raises(ParamError) as info:
        load_plant(path)
    err = info.value
    msg = str(err)
    assert err.file == str(path) and msg.startswith(f"{path}: "), msg
    assert err.key == key, msg
    assert f"{key} = {value_text}: " in msg, msg
    assert rule_text in msg, msg
    assert err.rule and err.rule in msg
    assert "\n" not in msg                      # one line, as the CLI prints it


def mutated(base, edit):
    data = copy.deepcopy(base)
    edit(data)
    return data


# ------------------------------------------------------------ the templates are valid
@pytest.mark.parametrize("base", [SINGLE, PLANAR], ids=["single", "planar"])
def test_template_is_valid(tmp_path, base):
    p = load_plant(write_plant(tmp_path, base))
    assert p.n == base["n"] and p.joint.K == tuple(base["joint"]["K"])


def test_shipped_models_load(model_name):
    p = load_plant(model_name)
    assert p.name == model_name
    assert all(len(getattr(p.joint, k)) == p.n for k in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra", "u_max"))


# ------------------------------------------------------------ unknown / missing keys
@pytest.mark.parametrize("edit, key, value", [
    (lambda d: d.update(colour="red"), "colour", "'red'"),
    (lambda d: d["joint"].update(Kt=[0.2]), "joint.Kt", "[0.2]"),
    (lambda d: d["rigid"].update(length=0.3), "rigid.length", "0.3"),
    (lambda d: d.update(measurement={"bits": 12}), "measurement.bits", "12"),
    (lambda d: d.update(disturbance={"kind": "constant", "amp": 1.0}), "disturbance.amp", "1.0"),
], ids=["top", "joint", "rigid", "measurement", "disturbance"])
def test_unknown_key(tmp_path, edit, key, value):
    expect_error(write_plant(tmp_path, mutated(SINGLE, edit)), key, value, "unknown key")


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.pop("n"), "n"),
    (lambda d: d.pop("name"), "name"),
    (lambda d: d.pop("joint"), "joint"),
    (lambda d: d["joint"].pop("Ra"), "joint.Ra"),
    (lambda d: d["joint"].pop("u_max"), "joint.u_max"),
    (lambda d: d["rigid"].pop("m"), "rigid.m"),
], ids=["n", "name", "joint-table", "Ra", "u_max", "rigid.m"])
def test_missing_key(tmp_path, edit, key):
    expect_error(write_plant(tmp_path, mutated(SINGLE, edit)), key, "None", "missing required key")


# ------------------------------------------------------------ vector length for n
@pytest.mark.parametrize("base, key, value", [
    (PLANAR, "K", [20.0]),
    (PLANAR, "Ra", [2.0, 2.0, 2.0]),
    (SINGLE, "u_max", [12.0, 12.0]),
    (SINGLE, "J", []),
])
def test_wrong_vector_length(tmp_path, base, key, value):
    path = write_plant(tmp_path, mutated(base, lambda d: d["joint"].update({key: value})))
    expect_error(path, f"joint.{key}", repr(value), f"must have length n = {base['n']}")


# ------------------------------------------------------------ rule violations
@pytest.mark.parametrize("key, what", [
    ("K", "stiffness"), ("J", "inertia"), ("r", "transmission"), ("Km", "torque constant"),
    ("Kb", "back-EMF"), ("La", "inductance"), ("Ra", "resistance"), ("u_max", "voltage limit"),
])
@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_non_positive_joint_parameter(tmp_path, key, what, bad):
    value = [20.0, bad]
    path = write_plant(tmp_path, mutated(PLANAR, lambda d: d["joint"].update({key: value})))
    expect_error(path, f"joint.{key}", repr(value), "must be > 0")
    with pytest.raises(ParamError, match=what):
        load_plant(path)


def test_negative_damping(tmp_path):
    path = write_plant(tmp_path, mutated(SINGLE, lambda d: d["joint"].update(B=[-1e-3])))
    expect_error(path, "joint.B", "[-0.001]", "must be >= 0")


@pytest.mark.parametrize("base, key, bad", [
    (PLANAR, "I1", 0.0), (PLANAR, "I2", -3e-3), (PLANAR, "m2", 0.0), (PLANAR, "l1", -0.3),
    (SINGLE, "m", -0.1),
])
def test_non_positive_link_parameter(tmp_path, base, key, bad):
    path = write_plant(tmp_path, mutated(base, lambda d: d["rigid"].update({key: bad})))
    expect_error(path, f"rigid.{key}", repr(bad), "must be > 0")


def test_negative_link_inertia_single_link(tmp_path):
    path = write_plant(tmp_path, mutated(SINGLE, lambda d: d["rigid"].update(I=-1e-3)))
    expect_error(path, "rigid.I", "-0.001", "must be >= 0")


@pytest.mark.parametrize("edit, key, value", [
    (lambda d: d["joint"].update(K=[math.nan]), "joint.K", "[nan]"),
    (lambda d: d["joint"].update(B=[math.nan]), "joint.B", "[nan]"),
    (lambda d: d["joint"].update(Ra=[math.inf]), "joint.Ra", "[inf]"),
    (lambda d: d["rigid"].update(lc=math.nan), "rigid.lc", "nan"),
    (lambda d: d["rigid"].update(g0=math.nan), "rigid.g0", "nan"),
    (lambda d: d.update(disturbance={"kind": "constant", "amplitude": math.nan}), "disturbance.amplitude", "nan"),
    (lambda d: d.update(measurement={"quantum": math.nan}), "measurement.quantum", "nan"),
], ids=["K", "B", "Ra-inf", "lc", "g0", "amplitude", "quantum"])
def test_nan_and_inf(tmp_path, edit, key, value):
    path = write_plant(tmp_path, mutated(SINGLE, edit))
    assert "nan" in path.read_text() or "inf" in path.read_text()   # really TOML nan/inf
    expect_error(path, key, value, "must be")


@pytest.mark.parametrize("edit, key, value, rule", [
    (lambda d: d["joint"].update(K="stiff"), "joint.K", "'stiff'", "must be a list of 1 numbers"),
    (lambda d: d["joint"].update(K=2.0), "joint.K", "2.0", "must be a list of 1 numbers"),
    (lambda d: d["joint"].update(J=["2e-3"]), "joint.J", "['2e-3']", "every entry must be a number"),
    (lambda d: d["joint"].update(Ra=[True]), "joint.Ra", "[True]", "every entry must be a number"),
    (lambda d: d.update(n="1"), "n", "'1'", "must be an integer >= 1"),
    (lambda d: d.update(n=1.5), "n", "1.5", "must be an integer >= 1"),
    (lambda d: d.update(n=0), "n", "0", "must be an integer >= 1"),
    (lambda d: d.update(name=5), "name", "5", "identifier"),
    (lambda d: d["rigid"].update(m="heavy"), "rigid.m", "'heavy'", "must be a number"),
    (lambda d: d.update(joint=[1.0]), "joint", "[1.0]", "must be a table"),
    (lambda d: d.update(rigid="single_link"), "rigid", "'single_link'", "must be a table"),
    (lambda d: d.update(measurement={"seed": 1.5}), "measurement.seed", "1.5", "must be an integer >= 1"),
    (lambda d: d.update(disturbance={"kind": 3}), "disturbance.kind", "3", "must be a string"),
    (lambda d: d.update(disturbance={"kind": "gaussian"}), "disturbance.kind", "'gaussian'", "must be one of"),
    (lambda d: d.update(description=7), "description", "7", "must be a string"),
], ids=["K-str", "K-scalar", "J-str-entry", "Ra-bool", "n-str", "n-float", "n-zero", "name", "m-str",
        "joint-list", "rigid-str", "seed-float", "kind-int", "kind-choice", "description"])
def test_wrong_type(tmp_path, edit, key, value, rule):
    expect_error(write_plant(tmp_path, mutated(SINGLE, edit)), key, value, rule)


# ------------------------------------------------------------ rigid kind, URDF, n, file
def test_unknown_rigid_kind(tmp_path):
    path = write_plant(tmp_path, mutated(SINGLE, lambda d: d["rigid"].update(kind="delta_robot")))
    expect_error(path, "rigid.kind", "'delta_robot'", "must be one of ['single_link', 'planar_2link', 'urdf']")


def test_missing_rigid_kind(tmp_path):
    path = write_plant(tmp_path, mutated(SINGLE, lambda d: d["rigid"].pop("kind")))
    expect_error(path, "rigid.kind", "None", "must be one of")


def test_n_inconsistent_with_closed_form(tmp_path):
    data = mutated(PLANAR, lambda d: d.update(n=3))
    expect_error(write_plant(tmp_path, data), "n", "3", "has 2 joint(s)")


def urdf_plant(urdf):
    return {"name": "bad_urdf", "n": 2, "rigid": {"kind": "urdf", "urdf": urdf}, "joint": PLANAR["joint"]}


def test_missing_urdf_file(tmp_path):
    path = write_plant(tmp_path, urdf_plant("no_such_arm.urdf"))
    expect_error(path, "rigid.urdf", "'no_such_arm.urdf'", "file not found")
    with pytest.raises(ParamError, match=str(tmp_path / "no_such_arm.urdf")):   # says where it looked
        load_plant(path)


def test_urdf_path_relative_to_the_toml_file(tmp_path, data_dir):
    (tmp_path / "arms").mkdir()
    shutil.copy(data_dir / "planar_2link.urdf", tmp_path / "arms" / "two.urdf")
    p = load_plant(write_plant(tmp_path, urdf_plant("arms/two.urdf")))
    assert p.rigid.urdf == str((tmp_path / "arms" / "two.urdf").resolve())
    path = write_plant(tmp_path, mutated(urdf_plant("arms/two.urdf"), lambda d: d["rigid"].update(urdf=3)))
    expect_error(path, "rigid.urdf", "3", "must be a file path string")


def test_invalid_toml_syntax(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\nn = \n')
    expect_error(path, "<file>", repr(str(path)), "invalid TOML")


def test_no_such_file_or_model(tmp_path):
    with pytest.raises(ParamError) as info:
        load_plant("no_such_model_anywhere")
    assert "no_such_model_anywhere" in str(info.value) and "shipped" in str(info.value)
