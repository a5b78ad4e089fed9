"""Port maps: how the variables of a plant FMU fjedr did not generate meet fjedr's signals.

A port map (TOML, example: ``models/maps/modelica_rig.toml``) says, per joint i:

* ``command``: the plant input that takes the controller's voltage u[i] (V), either
  in a voltage unit (``unit = "V"`` or ``"mV"``) or as a normalised command
  (``unit = "normalized"``) whose +1 is ``full_scale`` volts;
* ``theta``: the output that is the link angle; optionally ``theta_m`` (motor angle,
  on the motor side of the transmission r, or on the link side with ``side = "link"``
  and its ``r``) and ``dtheta`` (link velocity);
* ``sign`` and ``offset`` of each: the fjedr value is
  ``sign * unit_factor * (reading - offset)``, so ``offset`` is the FMU's reading, in
  its own unit, where fjedr's angle is zero (theta = 0: the link hanging down);

and for the whole plant, ``[parameters]`` and ``[start]``: values set on the plant
FMU before initialisation (parameters, and start values of variables with
``initial = "exact"`` or ``"approx"``).

Conversions are affine, ``fjedr = gain * (fmu - offset)`` for the outputs and
``fmu = gain * u`` for the command (:attr:`Sensor.gain`, :attr:`Command.gain`), so a
master applies them with one multiply-add per connection.

:func:`own_names_map` is the map of a plant with fjedr's own port names (``u[i]``,
``theta[i]``, ``theta_m[i]``); :func:`template` writes a map to fill in for any FMU,
listing its inputs, outputs and parameters with their units.
"""
from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any, Mapping

from ..core.params import ParamError, load_toml

__all__ = ["Sensor", "Command", "JointMap", "PortMap", "load_port_map", "port_map_from_dict", "as_port_map",
           "own_names_map", "template", "describe_ports", "ANGLE_UNITS", "RATE_UNITS", "VOLTAGE_UNITS",
           "NORMALIZED", "read_description"]

ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3, "rev": 2.0 * math.pi}
"""Angle units a map may name, in rad per unit."""

RATE_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi}
"""Angular-rate units, in rad/s per unit."""

VOLTAGE_UNITS = {"V": 1.0, "mV": 1e-3}
"""Voltage units of a command input, in V per unit."""

NORMALIZED = "normalized"
"""Command unit of a -1..1 input: +1 is ``full_scale`` volts."""

_SENSOR_KEYS = {"output", "unit", "sign", "offset", "side", "r"}
_COMMAND_KEYS = {"input", "unit", "full_scale", "sign"}
_TOP_KEYS = {"name", "description", "joint", "parameters", "start"}


def _sign(file, key: str, value) -> float:
    if isinstance(value, bool) or value not in (1, -1):
        raise ParamError(file, key, value, "must be 1 or -1")
    return float(value)


def _finite(file, key: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParamError(file, key, value, "must be a finite number")
    if positive and not value > 0:
        raise ParamError(file, key, value, "must be > 0")
    return float(value)


def _name(file, key: str, value) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ParamError(file, key, value, "must be the name of an FMU variable (a non-empty string)")
    return value


def _table(file, key: str, value) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ParamError(file, key, value, "must be a table")
    return value


def _unknown(file, key: str, table: Mapping, allowed: set[str]) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise ParamError(file, f"{key}.{extra[0]}", table[extra[0]], f"unknown key (allowed: {', '.join(sorted(allowed))})")


@dataclasses.dataclass(frozen=True)
class Sensor:
    """One plant output read as a fjedr signal: ``fjedr = gain * (reading - offset)``.

    Attributes
    ----------
    output : str
        Name of the FMU output.
    unit : str
        Unit of the reading: an angle unit (:data:`ANGLE_UNITS`) for theta and theta_m, a
        rate unit (:data:`RATE_UNITS`) for dtheta.
    sign : {1, -1}
        -1 where the FMU counts the angle the other way round.
    offset : float
        The reading (FMU unit) where the fjedr quantity is zero.
    side : {"motor", "link"}
        theta_m only: the reading is the motor angle itself (``motor``) or referred to
        the link side of the transmission (``link``: r theta_m); then ``r`` divides.
    r : float
        Transmission ratio used with ``side = "link"`` (fjedr's r of eq. 2).
    """

    output: str
    unit: str = "rad"
    sign: float = 1.0
    offset: float = 0.0
    side: str = "motor"
    r: float = 1.0

    @property
    def gain(self) -> float:
        """fjedr SI units (rad, rad/s, motor side) per FMU unit, sign included."""
        factor = ANGLE_UNITS.get(self.unit) or RATE_UNITS[self.unit]
        return self.sign * factor / (self.r if self.side == "link" else 1.0)

    def to_fjedr(self, reading):
        """The fjedr value (rad or rad/s) of an FMU reading."""
        return self.gain * (reading - self.offset)


@dataclasses.dataclass(frozen=True)
class Command:
    """The plant input that takes the voltage u (V): ``fmu value = gain * u``.

    Attributes
    ----------
    input : str
        Name of the FMU input.
    unit : str
        ``"V"``, ``"mV"`` or ``"normalized"`` (then +1 is ``full_scale`` V).
    full_scale : float or None
        Volts of a normalised command of +1 (required with ``unit = "normalized"``).
    sign : {1, -1}
        -1 where a positive FMU command turns the motor the negative way.
    """

    input: str
    unit: str = "V"
    full_scale: float | None = None
    sign: float = 1.0

    @property
    def gain(self) -> float:
        """FMU units per volt, sign included."""
        if self.unit == NORMALIZED:
            return self.sign / self.full_scale
        return self.sign / VOLTAGE_UNITS[self.unit]

    def to_volts(self, value):
        """The voltage (V) of a value of the FMU input."""
        return value / self.gain


@dataclasses.dataclass(frozen=True)
class JointMap:
    """The ports of one joint: command input, link angle, optional motor angle and link velocity."""

    command: Command
    theta: Sensor
    theta_m: Sensor | None = None
    dtheta: Sensor | None = None

    def sensors(self) -> dict[str, Sensor]:
        """fjedr signal base name -> sensor, for the mapped ones (theta, theta_m, dtheta)."""
        return {k: s for k, s in (("theta", self.theta), ("theta_m", self.theta_m), ("dtheta", self.dtheta))
                if s is not None}


@dataclasses.dataclass(frozen=True)
class PortMap:
    """A validated port map of one plant FMU (see the module docstring).

    ``parameters`` and ``start`` are name -> value of FMU variables set before
    initialisation; ``source`` is the file it was read from (for messages).
    """

    joints: tuple[JointMap, ...]
    parameters: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    start: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    name: str | None = None
    source: str = "<port map>"

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joints)

    def values(self) -> dict[str, Any]:
        """Every value to set on the plant before initialisation (parameters, then start values)."""
        return {**self.parameters, **self.start}

    def with_parameters(self, values: Mapping[str, Any]) -> "PortMap":
        """This map with some ``[parameters]`` replaced or added (a campaign's perturbed plant)."""
        return dataclasses.replace(self, parameters={**self.parameters, **values})

    def check(self, md) -> "PortMap":
        """Check the map against an FMU's model description (fmpy); raise one :class:`ParamError` per problem.

        Every named variable must exist with the right causality and type Real; where the
        FMU declares a unit, it must be the map's unit (a normalised command: the FMU's
        unit must be empty or "1").
        """
        variables = {v.name: v for v in md.modelVariables}
        f = self.source
        for i, j in enumerate(self.joints, start=1):
            _check_var(f, f"joint[{i}].command.input", j.command.input, variables, ("input",), md)
            declared = _unit_of(variables[j.command.input])
            if declared and j.command.unit == NORMALIZED and declared not in ("1", "-"):
                raise ParamError(f, f"joint[{i}].command.unit", j.command.unit,
                                 f"the FMU declares unit {declared!r} for {j.command.input}: not a normalised command")
            if declared and j.command.unit != NORMALIZED and declared != j.command.unit:
                raise ParamError(f, f"joint[{i}].command.unit", j.command.unit,
                                 f"the FMU declares unit {declared!r} for {j.command.input}")
            for sig, s in j.sensors().items():
                _check_var(f, f"joint[{i}].{sig}.output", s.output, variables, ("output",), md)
                declared = _unit_of(variables[s.output])
                if declared and declared != s.unit:
                    raise ParamError(f, f"joint[{i}].{sig}.unit", s.unit,
                                     f"the FMU declares unit {declared!r} for {s.output}")
        for key, name in [("parameters", k) for k in self.parameters] + [("start", k) for k in self.start]:
            v = variables.get(name)
            if v is None:
                raise ParamError(f, f"{key}.{name}", (self.parameters | self.start)[name],
                                 f"the FMU has no variable {name!r}")
            if key == "parameters" and v.causality != "parameter":
                raise ParamError(f, f"{key}.{name}", self.parameters[name],
                                 f"{name} has causality {v.causality!r}, not 'parameter' (use [start] for a start value)")
            if key == "start" and (v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx")):
                raise ParamError(f, f"{key}.{name}", self.start[name],
                                 f"{name} (causality {v.causality}, initial {v.initial}) takes no start value")
        return self


def _unit_of(v) -> str:
    return (v.declaredType.unit if v.unit is None and v.declaredType is not None else v.unit) or ""


def _check_var(file, key: str, name: str, variables: dict, causality: tuple[str, ...], md) -> None:
    v = variables.get(name)
    if v is None:
        io = ", ".join(x.name for x in md.modelVariables if x.causality in causality)
        raise ParamError(file, key, name, f"the FMU has no variable {name!r} (its {causality[0]}s: {io or 'none'})")
    if v.causality not in causality or v.type != "Real":
        raise ParamError(file, key, name, f"{name} is a {v.type} {v.causality}, expected a Real {causality[0]}")


# --------------------------------------------------------------------------- reading
def _sensor(file, key: str, table, *, motor: bool, rate: bool) -> Sensor:
    table = _table(file, key, table)
    allowed = _SENSOR_KEYS if motor else _SENSOR_KEYS - {"side", "r"}
    _unknown(file, key, table, allowed)
    if "output" not in table:
        raise ParamError(file, f"{key}.output", None, "missing: the name of the FMU output")
    units = RATE_UNITS if rate else ANGLE_UNITS
    unit = table.get("unit", "rad/s" if rate else "rad")
    if unit not in units:
        raise ParamError(file, f"{key}.unit", unit, f"must be one of {', '.join(units)}")
    side = table.get("side", "motor")
    if side not in ("motor", "link"):
        raise ParamError(file, f"{key}.side", side, "must be 'motor' (the motor angle) or 'link' (r * motor angle)")
    if "r" in table and side != "link":
        raise ParamError(file, f"{key}.r", table["r"], "only with side = 'link' (the reading is r * theta_m)")
    if side == "link" and "r" not in table:
        raise ParamError(file, f"{key}.r", None, "missing: side = 'link' needs the transmission ratio r")
    return Sensor(output=_name(file, f"{key}.output", table["output"]), unit=unit,
                  sign=_sign(file, f"{key}.sign", table.get("sign", 1)),
                  offset=_finite(file, f"{key}.offset", table.get("offset", 0.0)), side=side,
                  r=_finite(file, f"{key}.r", table.get("r", 1.0), positive=True))


def _command(file, key: str, table) -> Command:
    table = _table(file, key, table)
    _unknown(file, key, table, _COMMAND_KEYS)
    if "input" not in table:
        raise ParamError(file, f"{key}.input", None, "missing: the name of the FMU input that takes the command")
    unit = table.get("unit", "V")
    if unit not in (*VOLTAGE_UNITS, NORMALIZED):
        raise ParamError(file, f"{key}.unit", unit, f"must be one of {', '.join((*VOLTAGE_UNITS, NORMALIZED))}")
    full = table.get("full_scale")
    if unit == NORMALIZED:
        if full is None:
            raise ParamError(file, f"{key}.full_scale", None, "missing: a normalised command needs the volts of +1")
        full = _finite(file, f"{key}.full_scale", full, positive=True)
    elif full is not None:
        raise ParamError(file, f"{key}.full_scale", full, "only with unit = 'normalized'")
    return Command(input=_name(file, f"{key}.input", table["input"]), unit=unit, full_scale=full,
                   sign=_sign(file, f"{key}.sign", table.get("sign", 1)))


def _values(file, key: str, table) -> dict[str, Any]:
    table = _table(file, key, table)
    for name, value in table.items():
        if isinstance(value, Mapping) or isinstance(value, list):
            raise ParamError(file, f"{key}.{name}", value, "must be a number, boolean or string "
                             "(quote dotted FMU names: \"link.m\" = 0.35)")
        if isinstance(value, float) and not math.isfinite(value):
            raise ParamError(file, f"{key}.{name}", value, "must be finite")
    return dict(table)


def port_map_from_dict(data: Mapping[str, Any], source: str | Path = "<port map>") -> PortMap:
    """A :class:`PortMap` from the TOML table of a map; one :class:`ParamError` naming file, key, value, rule."""
    f = str(source)
    _unknown(f, "<map>", data, _TOP_KEYS)
    joints = data.get("joint")
    if not isinstance(joints, list) or not joints:
        raise ParamError(f, "joint", joints, "must be one or more [[joint]] tables")
    out = []
    for i, j in enumerate(joints, start=1):
        key = f"joint[{i}]"
        j = _table(f, key, j)
        _unknown(f, key, j, {"command", "theta", "theta_m", "dtheta"})
        for need in ("command", "theta"):
            if need not in j:
                raise ParamError(f, f"{key}.{need}", None, "missing (every joint needs a command input and a link angle)")
        out.append(JointMap(
            command=_command(f, f"{key}.command", j["command"]),
            theta=_sensor(f, f"{key}.theta", j["theta"], motor=False, rate=False),
            theta_m=_sensor(f, f"{key}.theta_m", j["theta_m"], motor=True, rate=False) if "theta_m" in j else None,
            dtheta=_sensor(f, f"{key}.dtheta", j["dtheta"], motor=False, rate=True) if "dtheta" in j else None))
    names = [s.output for j in out for s in j.sensors().values()] + [j.command.input for j in out]
    dup = next((x for x in names if names.count(x) > 1), None)
    if dup is not None:
        raise ParamError(f, "joint", dup, "each FMU variable may be mapped once")
    name = data.get("name")
    if name is not None and not (isinstance(name, str) and re.fullmatch(r"[A-Za-z0-9_.\-]+", name)):
        raise ParamError(f, "name", name, "must be a plain label (letters, digits, _ . -)")
    return PortMap(tuple(out), _values(f, "parameters", data.get("parameters", {})),
                   _values(f, "start", data.get("start", {})), name, f)


def load_port_map(path: str | Path) -> PortMap:
    """Read and validate a port map TOML file."""
    return port_map_from_dict(load_toml(path), path)


def as_port_map(port_map) -> PortMap | None:
    """``None``, a :class:`PortMap`, a path of a map file, or the map's table as a dict -> PortMap or None."""
    if port_map is None or isinstance(port_map, PortMap):
        return port_map
    if isinstance(port_map, (str, Path)):
        return load_port_map(port_map)
    if isinstance(port_map, Mapping):
        return port_map_from_dict(port_map)
    raise TypeError(f"port_map = {port_map!r}: expected a path, a PortMap or a dict")


# --------------------------------------------------------------------------- fjedr's own names, templates
def own_names_map(md) -> PortMap | None:
    """The map of a plant FMU with fjedr's own names (inputs u[i] in V, outputs theta[i], theta_m[i]), or None."""
    variables = {v.name: v for v in md.modelVariables}

    def has(name, causality):
        v = variables.get(name)
        return v is not None and v.causality == causality and v.type == "Real"

    joints = []
    i = 1
    while has(f"u[{i}]", "input") and has(f"theta[{i}]", "output"):
        joints.append(JointMap(Command(f"u[{i}]"), Sensor(f"theta[{i}]"),
                               Sensor(f"theta_m[{i}]") if has(f"theta_m[{i}]", "output") else None))
        i += 1
    return PortMap(tuple(joints), name=md.modelName, source=f"fjedr's own names ({md.modelName})") if joints else None


def describe_ports(md) -> str:
    """The FMU's Real inputs and outputs with their units, one per line (for error messages and templates)."""
    lines = []
    for causality in ("input", "output"):
        vs = [v for v in md.modelVariables if v.causality == causality]
        lines.append(f"{causality}s ({len(vs)}):" if vs else f"{causality}s: none")
        for v in vs:
            unit = _unit_of(v) or "no unit"
            lines.append(f"  {v.name} [{unit}] {v.type}" + (f" - {v.description}" if v.description else ""))
    return "\n".join(lines)


def _guess(vs, units) -> str | None:
    return next((v.name for v in vs if _unit_of(v) in units), None)


def template(md) -> str:
    """A port map to fill in for an FMU (TOML text): its ports and parameters listed, the likely names filled in."""
    ins = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    pars = [v for v in md.modelVariables if v.causality == "parameter"]
    angle = [v for v in outs if _unit_of(v) in ANGLE_UNITS]
    rate = [v for v in outs if _unit_of(v) in RATE_UNITS]
    lines = [f"# Port map of {md.modelName} for fjedr (fjedr map-template). Fill in, then:",
             "#   fjedr cosim --plant PLANT.fmu --map THIS.toml",
             "# fjedr value = sign * unit * (reading - offset); offset = the FMU's reading where fjedr's angle is 0.",
             "#", "# The FMU's ports:"]
    lines += [f"#   {x}" for x in describe_ports(md).splitlines()]
    lines += [f'name = "{re.sub(r"[^A-Za-z0-9_.-]", "_", md.modelName)}"', ""]
    own = own_names_map(md)
    if own is not None:  # fjedr's own names: the map of every joint, as the master would connect them
        lines += _joint_lines(own)
    else:
        lines += ["[[joint]]"] + _guessed_joint_lines(ins, angle, rate)
    lines += ["", "[parameters]   # set before initialisation; the FMU's parameters and their start values:"]
    for v in pars:
        start = v.start if v.start is not None else "?"
        lines.append(f'# "{v.name}" = {start}   # {_unit_of(v) or "-"}' + (f"  {v.description}" if v.description else ""))
    lines += ["", "[start]   # start values of states, e.g. the initial link angle", ""]
    return "\n".join(lines)


def _joint_lines(pm: PortMap) -> list[str]:
    """``[[joint]]`` tables of a map with fjedr's own names: the connections a master makes without a map."""
    lines = []
    for j in pm.joints:
        lines += ["[[joint]]", f'command = {{ input = "{j.command.input}", unit = "V" }}',
                  f'theta = {{ output = "{j.theta.output}", unit = "rad", sign = 1, offset = 0.0 }}']
        if j.theta_m is not None:
            lines.append(f'theta_m = {{ output = "{j.theta_m.output}", unit = "rad" }}')
        lines += ['# dtheta = { output = "...", unit = "rad/s" }   # link velocity, optional', ""]
    return lines


def _guessed_joint_lines(ins, angle, rate) -> list[str]:
    """One ``[[joint]]`` table with the likely names of an FMU with names of its own filled in."""
    lines = []
    cmd = ins[0] if ins else None
    if cmd is None:
        lines.append('command = { input = "FILL_IN", unit = "V" }   # or unit = "normalized", full_scale = <V at +1>')
    else:
        u = _unit_of(cmd)
        if u in VOLTAGE_UNITS:
            lines.append(f'command = {{ input = "{cmd.name}", unit = "{u}" }}')
        else:
            lines.append(f'command = {{ input = "{cmd.name}", unit = "normalized", full_scale = 12.0 }}'
                         f'   # unit {u or "none"}: say "V" if it takes volts')
    th = angle[0].name if angle else "FILL_IN"
    lines.append(f'theta = {{ output = "{th}", unit = "{_unit_of(angle[0]) if angle else "rad"}", sign = 1, offset = 0.0 }}')
    if len(angle) > 1:
        lines.append(f'theta_m = {{ output = "{angle[1].name}", unit = "{_unit_of(angle[1])}" }}'
                     '   # add side = "link", r = <ratio> if it is r * theta_m')
    else:
        lines.append('# theta_m = { output = "...", unit = "rad" }   # motor angle, optional')
    if rate:
        lines.append(f'dtheta = {{ output = "{rate[0].name}", unit = "{_unit_of(rate[0])}" }}')
    else:
        lines.append('# dtheta = { output = "...", unit = "rad/s" }   # link velocity, optional')
    return lines


def read_description(fmu: str | Path):
    """The fmpy model description of an FMU file; a missing or unreadable file is a :class:`ParamError`."""
    from fmpy import read_model_description

    fmu = Path(fmu)
    if not fmu.is_file():
        raise ParamError(fmu, "<file>", str(fmu), "no such FMU file")
    try:
        return read_model_description(str(fmu), validate=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable archive or XML
        raise ParamError(fmu, "modelDescription.xml", str(fmu), f"cannot be read: {exc}") from None
