"""How fjedr's master connects a controller FMU and a plant FMU: :func:`wire`.

The connections come from an SSP ``SystemStructure.ssd`` (:mod:`fjedr.fmi.ssp`; by
default the shipped ``models/ssp/<plant model>.ssd``), from explicit connection
tuples, or from a port map of a plant FMU with its own names (:mod:`fjedr.fmi.portmap`:
connections with their unit conversions).  Each direction becomes a
:class:`fjedr.fmi.slave.Link`; the start values are the SSD's parameter bindings or the
map's values, then the caller's ``parameters`` on top.
"""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Mapping

from .portmap import PortMap, as_port_map, describe_ports, own_names_map, template
from .result import plant_model_of
from .slave import CosimError, Link, Slave
from .ssp import CONTROLLER, LOOPS, PLANT, Connection, SystemStructure, loop_system, read_ssd, shipped_ssd

__all__ = ["Wiring", "wire", "system_for", "parameter_values", "no_match_message", "exact_output",
           "mapped_connections", "controller_u_max", "check_full_scale"]


@dataclasses.dataclass
class Wiring:
    """The loop as the master runs it: the two links, what it is called, start values per role, the port map."""

    p2c: Link
    c2p: Link
    label: str
    values: dict[str, dict[str, object]]
    port_map: PortMap | None = None


def wire(ct: Slave, pl: Slave, connections=None, port_map=None, parameters: Mapping | None = None) -> Wiring:
    """Links and start values of a controller and a plant slave.

    ``connections``, ``port_map`` and ``parameters`` as in :func:`fjedr.fmi.cosim.cosim`.
    """
    pm = as_port_map(port_map)
    if pm is not None:
        if connections is not None:
            raise ValueError("pass either connections (an SSD) or port_map, not both")
        wiring = _mapped_wiring(ct, pl, pm)
    else:
        wiring = _system_wiring(ct, pl, connections)
    for role, extra in parameter_values(parameters).items():
        wiring.values[role].update(extra)
    return wiring


def _mapped_wiring(ct: Slave, pl: Slave, pm: PortMap) -> Wiring:
    """The loop of a port map: its connections with their unit conversions, its values set on the plant."""
    pm.check(pl.md)
    pc, pc_scale, cp, cp_scale = mapped_connections(pm, ct)
    return Wiring(Link(pl, ct, pc, pc_scale), Link(ct, pl, cp, cp_scale), pm.source,
                  {CONTROLLER: {}, PLANT: pm.values()}, pm)


def _system_wiring(ct: Slave, pl: Slave, connections) -> Wiring:
    """The loop of an SSD (given, shipped or derived) or of explicit connections, with its parameter bindings."""
    if connections is None and own_names_map(pl.md) is None:
        raise CosimError(no_match_message(pl.md, pl.path))
    system = system_for(connections, ct.path, pl.path, plant_model_of(pl.md))
    label = system.path or system.name
    by_role = {CONTROLLER: ct, PLANT: pl}
    for name in system.components:
        if name not in by_role:
            raise CosimError(f"{label}: component {name!r} is not 'controller' or 'plant'")
    p2c = Link(pl, ct, [c for c in system.connections if c.start_element == PLANT and c.end_element == CONTROLLER])
    c2p = Link(ct, pl, [c for c in system.connections if c.start_element == CONTROLLER and c.end_element == PLANT])
    if len(system.connections) != len(p2c.src_vr) + len(c2p.src_vr):
        raise CosimError(f"{label}: only controller <-> plant connections are supported")
    values = parameter_values({k: dict(v.parameters) for k, v in system.components.items()})
    return Wiring(p2c, c2p, label, values)


def system_for(connections, controller_fmu: Path, plant_fmu: Path, plant_model: str | None) -> SystemStructure:
    """The loop description of ``connections`` (an SSD path, a SystemStructure, connection tuples or None)."""
    if isinstance(connections, SystemStructure):
        return connections
    if isinstance(connections, (str, Path)):
        return read_ssd(connections)
    if connections is not None:  # explicit (start_element, start_connector, end_element, end_connector) tuples
        s = loop_system(controller_fmu, plant_fmu)
        s.connections = [c if isinstance(c, Connection) else Connection(*c) for c in connections]
        for comp in s.components.values():
            comp.parameters.clear()
        return s.check()
    if plant_model in LOOPS and shipped_ssd(plant_model).exists():
        s = read_ssd(shipped_ssd(plant_model))
        if Path(s.components[CONTROLLER].source).name == controller_fmu.name:
            return s
    return loop_system(controller_fmu, plant_fmu)


def parameter_values(parameters) -> dict[str, dict[str, object]]:
    """``{"controller": {...}, "plant": {...}}`` from that form or from ``{"plant.joint.K[1]": 2.0}``."""
    out: dict[str, dict[str, object]] = {CONTROLLER: {}, PLANT: {}}
    for key, value in (parameters or {}).items():
        if isinstance(value, Mapping):
            if key not in out:
                raise CosimError(f"parameters: unknown component {key!r} (use 'controller' or 'plant')")
            out[key].update(value)
        else:
            comp, _, var = str(key).partition(".")
            if comp not in out or not var:
                raise CosimError(f"parameters: key {key!r} must be 'controller.<variable>' or 'plant.<variable>'")
            out[comp][var] = value
    return out



def no_match_message(md, path) -> str:
    """The error for a plant FMU whose ports fjedr cannot match: its ports with units and a map to fill in."""

    return (f"plant FMU {Path(path).name} ({md.modelName}) has no inputs u[i] / outputs theta[i] that fjedr can "
            f"connect; pass a port map (--map FILE; write one with `fjedr map-template {Path(path).name} > map.toml`)."
            f"\nIts ports:\n{describe_ports(md)}\nA map to fill in:\n{template(md)}")


def exact_output(name: str, outputs: Mapping[str, object]) -> str:
    """The exact counterpart of a measured output of fjedr's plant FMUs (``theta[i]`` -> ``theta_true[i]``).

    A map on one of fjedr's own plants connects the sensor outputs; the result's
    ``theta`` and ``theta_m`` columns are the true angles (:data:`fjedr.core.result_schema.FMU_RENAMES`), read
    through the same map.
    """
    m = re.fullmatch(r"(theta|theta_m)\[(\d+)\]", name)
    exact = f"{m.group(1)}_true[{m.group(2)}]" if m else name
    return exact if exact in outputs else name


def mapped_connections(pm, ct: Slave) -> tuple[list[Connection], list, list[Connection], list]:
    """Connections and (gain, offset) per connection of a port map: plant -> controller, controller -> plant."""
    p2c, p2c_scale, c2p, c2p_scale = [], [], [], []
    for i, j in enumerate(pm.joints, start=1):
        for sig, sensor in j.sensors().items():
            if f"{sig}[{i}]" not in ct.vars:
                raise CosimError(f"{ct.label}: no input {sig}[{i}] for {pm.source} joint {i} {sig}")
            p2c.append(Connection(PLANT, sensor.output, CONTROLLER, f"{sig}[{i}]"))
            p2c_scale.append((sensor.gain, sensor.offset))
        c2p.append(Connection(CONTROLLER, f"u[{i}]", PLANT, j.command.input))
        c2p_scale.append((j.command.gain, 0.0))
    return p2c, p2c_scale, c2p, c2p_scale


def controller_u_max(ct: Slave, n: int) -> tuple | None:
    """The controller FMU's voltage limits u_max[1..n] as set (None if it has no such variables)."""
    names = [f"u_max[{i + 1}]" for i in range(n)]
    if not all(x in ct.vars for x in names):
        return None
    return tuple(ct.call("getReal of u_max", None, ct.fmu.getReal, [ct.vars[x].valueReference for x in names]))


def check_full_scale(pm, u_max) -> None:
    """A normalised command must not be asked for more than +-1: the controller's u_max <= full_scale."""
    for i, j in enumerate(pm.joints):
        full = j.command.full_scale
        if full is not None and u_max is not None and u_max[i] > full * (1 + 1e-12):
            raise CosimError(f"{pm.source}: joint[{i + 1}].command.full_scale = {full!r} V is below the controller's "
                             f"u_max[{i + 1}] = {u_max[i]!r} V: the normalised command would exceed 1 (set the "
                             f"controller's u_max or the full scale)")

