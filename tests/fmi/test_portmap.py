"""Port maps (fjedr.fmi.portmap): reading, validation errors, conversions, templates."""
from __future__ import annotations

import math

import pytest

from fjedr.core.params import MODELS_DIR, ParamError
from fjedr.fmi.portmap import (NORMALIZED, Command, Sensor, as_port_map, load_port_map, port_map_from_dict,
                           template)

MAPS = sorted((MODELS_DIR / "maps").glob("*.toml"))


def joint(**over):
    j = {"command": {"input": "motor.v", "unit": "normalized", "full_scale": 12.0},
         "theta": {"output": "link.phi", "unit": "deg"}}
    j.update(over)
    return {"joint": [j]}


@pytest.mark.parametrize("path", MAPS, ids=[p.stem for p in MAPS])
def test_shipped_maps_load(path):
    pm = load_port_map(path)
    assert pm.n == 1 and pm.name == path.stem and pm.parameters


def test_conversions_are_the_documented_affine_maps():
    s = Sensor("arm", unit="rad", sign=-1.0, offset=math.pi)
    assert s.to_fjedr(math.pi - 0.3) == pytest.approx(0.3, abs=1e-15)
    d = Sensor("phi", unit="deg")
    assert d.to_fjedr(180.0) == pytest.approx(math.pi, rel=1e-15)
    m = Sensor("gear_out", unit="rad", side="link", r=2.0)
    assert m.to_fjedr(1.0) == 0.5  # the reading is r * theta_m
    c = Command("v", unit=NORMALIZED, full_scale=12.0)
    assert c.gain * 6.0 == 0.5 and c.to_volts(0.5) == 6.0
    assert Command("v", unit="mV").gain == 1000.0
    assert Command("v", sign=-1.0).gain == -1.0


@pytest.mark.parametrize("data, key, rule", [
    ({}, "joint", "one or more [[joint]]"),
    (joint(theta={"output": "x", "unit": "grad"}), "joint[1].theta.unit", "must be one of"),
    (joint(theta={"output": "x", "sign": 2}), "joint[1].theta.sign", "1 or -1"),
    (joint(theta={"unit": "deg"}), "joint[1].theta.output", "missing"),
    (joint(command={"input": "v", "unit": "normalized"}), "joint[1].command.full_scale", "missing"),
    (joint(command={"input": "v", "unit": "V", "full_scale": 12.0}), "joint[1].command.full_scale", "only with"),
    (joint(command={"input": "v", "unit": "normalized", "full_scale": -1.0}), "joint[1].command.full_scale", "> 0"),
    (joint(theta_m={"output": "m", "side": "link"}), "joint[1].theta_m.r", "needs the transmission ratio"),
    (joint(theta_m={"output": "m", "r": 2.0}), "joint[1].theta_m.r", "only with side"),
    (joint(dtheta={"output": "w", "unit": "deg"}), "joint[1].dtheta.unit", "must be one of"),
    (joint(theta={"output": "motor.v"}), "joint", "mapped once"),
    (joint(extra=1), "joint[1].extra", "unknown key"),
    ({**joint(), "parameters": {"a": [1, 2]}}, "parameters.a", "number, boolean or string"),
    ({**joint(), "name": "a b"}, "name", "plain label"),
])
def test_bad_maps_give_one_error_naming_file_key_value_rule(data, key, rule):
    with pytest.raises(ParamError) as exc:
        port_map_from_dict(data, "map.toml")
    assert exc.value.key == key and rule in exc.value.rule
    assert str(exc.value).startswith(f"map.toml: {key} = ")
    assert "\n" not in str(exc.value)


def test_as_port_map_accepts_path_object_and_dict(tmp_path):
    pm = as_port_map(joint())
    assert as_port_map(pm) is pm and as_port_map(None) is None
    assert as_port_map(MAPS[0]).source == str(MAPS[0])
    with pytest.raises(ParamError, match="file not found"):
        as_port_map(tmp_path / "missing.toml")
    with pytest.raises(TypeError):
        as_port_map(3)


def test_with_parameters_keeps_the_rest():
    pm = as_port_map({**joint(), "parameters": {"a": 1.0, "b": 2.0}})
    q = pm.with_parameters({"a": 1.5})
    assert q.parameters == {"a": 1.5, "b": 2.0} and pm.parameters["a"] == 1.0 and q.joints == pm.joints


class _Var:
    def __init__(self, name, causality, unit=None, start=None, initial=None):
        self.name, self.causality, self.unit, self.start, self.initial = name, causality, unit, start, initial
        self.type, self.declaredType, self.description = "Real", None, ""


class _Md:
    modelName = "rig"

    def __init__(self, variables):
        self.modelVariables = variables


def test_check_against_a_model_description_names_the_problem():
    md = _Md([_Var("motor.v", "input", "1"), _Var("link.phi", "output", "deg"), _Var("link.m", "parameter", "kg", 1.0)])
    pm = as_port_map({**joint(), "parameters": {"link.m": 0.3}})
    assert pm.check(md) is pm
    with pytest.raises(ParamError, match=r"joint\[1\].theta.unit = 'rad': the FMU declares unit 'deg'"):
        as_port_map(joint(theta={"output": "link.phi"})).check(md)
    with pytest.raises(ParamError, match="no variable 'link.x' .its outputs: link.phi"):
        as_port_map(joint(theta={"output": "link.x", "unit": "deg"})).check(md)
    with pytest.raises(ParamError, match="not a normalised command"):
        as_port_map(joint()).check(_Md([_Var("motor.v", "input", "V"), _Var("link.phi", "output", "deg")]))
    with pytest.raises(ParamError, match="parameters.link.q"):
        as_port_map({**joint(), "parameters": {"link.q": 1.0}}).check(md)


def test_template_lists_the_ports_and_loads_once_filled_in():
    md = _Md([_Var("motor.v", "input", "1"), _Var("link.phi", "output", "deg"), _Var("motor.phi", "output", "deg"),
              _Var("link.w", "output", "deg/s"), _Var("link.m", "parameter", "kg", 0.35)])
    text = template(md)
    assert "link.phi [deg]" in text and '# "link.m" = 0.35' in text
    import tomllib

    pm = port_map_from_dict(tomllib.loads(text))
    j = pm.joints[0]
    assert (j.command.input, j.theta.output, j.theta_m.output, j.dtheta.output) == ("motor.v", "link.phi",
                                                                                   "motor.phi", "link.w")
    assert pm.check(md) is pm
