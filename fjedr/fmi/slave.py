"""One FMU instance under fmpy for fjedr's masters: :class:`Slave`, the :class:`Link` between two.

:class:`Slave` instantiates a co-simulation FMU (fmpy ``FMU2Slave``) with a logger that
keeps the FMU's messages, sets start values, names the FMU, the call, the time and the
FMU's log when a call fails (:class:`CosimError`), and frees the instance.
:class:`Link` passes the Real outputs of one slave to the inputs of another (with a
port map's unit conversion).  :func:`guard_pythonfmu` makes repeated instantiations of
a PythonFMU FMU safe in one Python process, for this master and for others run here.
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..errors import RunError
from ..core.safezip import check_archive, extract
from .ssp import Connection

__all__ = ["CosimError", "Slave", "Link", "is_pythonfmu", "guard_pythonfmu"]

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


class CosimError(RunError, RuntimeError):
    """An FMU failed during the co-simulation: names the FMU, the call, the time and the FMU's message."""


_LOG_SINKS: dict[str, list] = {}
_INSTANCE_COUNTER = itertools.count(1)
_CALLBACKS: list = []


def _callbacks():
    """The fmi2CallbackFunctions of every instance this module creates, its logger in front.

    fmpy's C logger proxy (which formats the variadic message) forwards to one logger per process:
    the one registered last. One logger serves all instances here and routes each message by
    instance name. Any other fmpy instantiation in the host process registers its own logger and
    would take the messages of instances made later, so the proxy is pointed back at this one
    each time an instance is made.
    """
    from ctypes import byref

    if not _CALLBACKS:
        from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

        def log(env, instance, status, category, message):
            name = instance.decode("utf-8", "replace") if instance else ""
            text = message.decode("utf-8", "replace") if message else ""
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            _LOG_SINKS.get(name, []).append((label, text))

        cb = fmi2CallbackFunctions()
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _CALLBACKS.append((cb, fmi2CallbackLoggerTYPE(log)))  # both kept alive for the process
    cb, logger = _CALLBACKS[0]
    cb.logger = logger  # the proxy forwards to what it replaces: this logger, not the proxy itself
    try:
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(byref(cb))
    except Exception:  # noqa: BLE001 - without the proxy the raw format string is logged
        pass
    return cb


class Slave:
    """One FMU instance under fmpy, with a logger that keeps the FMU's messages."""

    def __init__(self, role: str, path: Path, workdir: Path):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.role, self.path = role, Path(path)
        self.messages: list[tuple[str, str]] = []
        self.fmu = None
        self.instantiated = False
        self.initialized = False
        if not self.path.exists():
            raise CosimError(f"{role} FMU {self.path}: no such file")
        check_archive(self.path)  # member names and sizes, before fmpy opens it
        try:
            self.md = read_model_description(str(self.path), validate=False)
        except Exception as exc:  # noqa: BLE001 - any unreadable FMU
            raise CosimError(f"{role} FMU {self.path}: cannot read modelDescription.xml: {exc}") from exc
        if self.md.coSimulation is None:
            raise CosimError(f"{role} FMU {self.path}: not a co-simulation FMU")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.label = f"{role} FMU {self.path.name} ({self.md.modelName})"
        unzip = str(extract(self.path, workdir / role))
        self.unzip = Path(unzip)

        self.instance_name = f"{role}_{next(_INSTANCE_COUNTER)}"
        _LOG_SINKS[self.instance_name] = self.messages
        self._callbacks = _callbacks()
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.instance_name)

    def start(self, values: Mapping[str, object]) -> None:
        """Instantiate, set ``values`` (parameters, start values), initialise at t = 0."""
        if is_pythonfmu(self.md, self.unzip):
            self.call("importing the FMU's Python module", None, guard_pythonfmu, self.unzip)
        self.call("fmi2Instantiate", None, self.fmu.instantiate, False, self._callbacks, True)
        self.instantiated = True
        self.call("fmi2SetupExperiment", 0.0, self.fmu.setupExperiment, None, 0.0, None)
        for name, value in values.items():
            self.set_value(name, value)
        self.call("fmi2EnterInitializationMode", 0.0, self.fmu.enterInitializationMode)
        self.call("initialisation (fmi2ExitInitializationMode)", 0.0, self.fmu.exitInitializationMode)
        self.initialized = True
        if self.errors():
            raise self.fail("initialisation", 0.0, None)

    def errors(self) -> list[str]:
        return [m for s, m in self.messages if s in ("ERROR", "FATAL", "DISCARD")]

    def fail(self, call: str, t: float | None, exc: BaseException | None) -> CosimError:
        msgs = self.errors() or [m for _, m in self.messages[-3:]]
        when = f" at t = {t:.6g} s" if t is not None else ""
        what = f": {exc}" if exc is not None else ""
        tail = f"; FMU says: {' | '.join(msgs[-3:])}" if msgs else ""
        return CosimError(f"{self.label}: {call}{when} failed{what}{tail}")

    def call(self, call: str, t: float | None, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - fmpy raises FMICallException, ctypes errors, ...
            raise self.fail(call, t, exc) from exc

    def var(self, name: str, *, causality: str | Sequence[str] | None = None):
        v = self.vars.get(name)
        if v is None:
            raise CosimError(f"{self.label}: no variable {name!r}")
        if causality is not None:
            allowed = (causality,) if isinstance(causality, str) else tuple(causality)
            if v.causality not in allowed:
                raise CosimError(f"{self.label}: {name!r} has causality {v.causality}, expected {' or '.join(allowed)}")
        return v

    def set_value(self, name: str, value) -> None:
        v = self.var(name)
        if v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
            raise CosimError(f"{self.label}: {name!r} (causality {v.causality}, initial {v.initial}) cannot be set "
                             f"before initialisation")
        f = {"Real": (self.fmu.setReal, float), "Integer": (self.fmu.setInteger, int),
             "Enumeration": (self.fmu.setInteger, int), "Boolean": (self.fmu.setBoolean, bool),
             "String": (self.fmu.setString, str)}[v.type]
        self.call(f"setting {name} = {value!r}", None, f[0], [v.valueReference], [f[1](value)])

    def cleanup(self) -> None:
        if self.fmu is None:
            return
        _LOG_SINKS.pop(self.instance_name, None)
        if self.instantiated:
            if self.initialized:
                try:
                    self.fmu.terminate()
                except Exception:  # noqa: BLE001 - the FMU may already be in an error state
                    pass
            try:
                self.fmu.freeInstance()
            except Exception:  # noqa: BLE001
                pass
        self.fmu = None


class Link:
    """The Real connections from one component to another, as value-reference lists.

    ``scale``: per connection (gain, offset), the destination gets ``gain * (source -
    offset)`` (a port map's unit, sign and zero; :mod:`fjedr.fmi.portmap`); ``None``: values
    are passed unchanged.
    """

    def __init__(self, src: Slave, dst: Slave, conns: list[Connection],
                 scale: Sequence[tuple[float, float]] | None = None):
        self.src, self.dst = src, dst
        for c in conns:
            sv = src.var(c.start_connector, causality="output")
            dv = dst.var(c.end_connector, causality="input")
            if sv.type != "Real" or dv.type != "Real":
                raise CosimError(f"connection {c}: only Real connections are supported ({sv.type} -> {dv.type})")
        self.src_vr = [src.vars[c.start_connector].valueReference for c in conns]
        self.dst_vr = [dst.vars[c.end_connector].valueReference for c in conns]
        identity = scale is None or all(s == (1.0, 0.0) for s in scale)
        self.gain, self.offset = (None, None) if identity else (np.array([g for g, _ in scale], float),
                                                                 np.array([o for _, o in scale], float))

    def convert(self, values: Sequence[float]) -> list[float]:
        """The destination's values of the source's values."""
        if self.gain is None:
            return list(values)
        return (self.gain * (np.asarray(values, float) - self.offset)).tolist()

    def transfer(self, values: Sequence[float], t: float) -> list[float]:
        """Set the destination's inputs from the source's values; returns the values set."""
        out = self.convert(values)
        if self.dst_vr:
            self.dst.call("setReal of its inputs", t, self.dst.fmu.setReal, self.dst_vr, out)
        return out



_GUARDED: list = []


def is_pythonfmu(md, unzip_dir: str | Path | None = None) -> bool:
    """Whether an FMU (fmpy model description, extracted directory) was made with PythonFMU."""
    if "pythonfmu" in (md.generationTool or "").lower():
        return True
    return unzip_dir is not None and (Path(unzip_dir) / "resources" / "slavemodule.txt").exists()


def guard_pythonfmu(unzip_dir: str | Path) -> None:
    """Make one more instantiation of an extracted PythonFMU FMU safe in this Python process.

    PythonFMU 0.7.0's ``fmi2Instantiate`` (``findClass`` in PySlaveInstance.cpp)
    calls ``Py_DECREF`` on the *borrowed* dict of the FMU's Python module, once per
    instantiation.  In a Python host (fmpy, libcosimpy) the module stays in
    ``sys.modules``, so the second instantiation of the same FMU in one process
    fails ("module has no attribute <class>") or crashes the process.  The host
    can compensate: right before each ``fmi2Instantiate``, import the FMU's module
    afresh (from the FMU's resources; a module left by an earlier instance is kept
    referenced, never touched) and hold one extra reference to its dict, which the
    instantiation then consumes.  Call this before every instantiation of the FMU
    in this process, also those made by another master here (libcosim).
    """
    import ctypes
    import importlib
    import sys

    res = Path(unzip_dir) / "resources"
    name = (res / "slavemodule.txt").read_text().splitlines()[0].strip()
    old = sys.modules.pop(name, None)
    if old is not None:
        _GUARDED.append(old)  # possibly damaged by an unguarded instantiation: keep it alive, do not touch it
    sys.path.insert(0, str(res))
    try:
        importlib.invalidate_caches()
        module = importlib.import_module(name)
    finally:
        sys.path.remove(str(res))
    _GUARDED.append(module)  # the module must outlive every instance made from it
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(module.__dict__))

