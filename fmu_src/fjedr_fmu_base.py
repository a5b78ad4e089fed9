"""Common base of the fjedr co-simulation FMUs (pythonfmu 0.7.0 ``Fmi2Slave``).

No physics and no control law lives here: this module only maps FMI variables
onto the parameter tables, inputs and outputs of the fjedr library objects, and
makes every FMI entry point safe for the host process.

Facts about pythonfmu 0.7.0 that shape this module (read from its sources):

* an exception escaping any Python method is turned into ``fmi2Fatal`` and the
  C++ wrapper releases the Python instance, so a later call can crash the host.
  Every entry point here therefore catches everything, logs it and returns
  normally;
* ``do_step`` returning ``False`` gives ``fmi2Discard``; ``exit_initialization_mode``
  cannot return a status at all, so invalid parameters are logged there with
  status error (``fmi2Error`` through the loader) and every ``do_step`` then
  refuses with the same message;
* log messages are queued in Python and passed to the host's logger as a
  printf format string, so ``%`` is escaped; they are only forwarded when the
  FMU was instantiated with ``loggingOn``.  The queue is bounded
  (:data:`LOG_QUEUE_MAX`): a host that never drains it does not grow memory;
* on linux64 the native loader (``fjedr_fmi_loader.c``) turns what this module
  logs into the status of the call: a call that logs an error returns
  ``fmi2Error``, one that logs a warning ``fmi2Warning``.  So every refusal here
  is logged with status error, naming the variable;
* ``fmi2Reset`` creates a fresh Python instance (parameters back to their
  start values);
* the FMU state is whatever ``_get_fmu_state`` returns; here it is JSON-safe
  plain data (see :mod:`fjedr.fmi.fmu_state`), never a pickle.

Variables are registered through :meth:`SlaveBase.add`, which also records the
unit, min/max and output dependencies that ``fjedr.build.fmu_build`` writes into
modelDescription.xml after pythonfmu has built the FMU.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import site
import sys
from pathlib import Path
from typing import Any, Callable


def _process_pth_files() -> None:
    """Read the ``.pth`` files of the site-packages folders on ``sys.path`` that ``site`` did not.

    A host that embeds Python and is given only ``PYTHONPATH=<site-packages>``
    does not process that folder's ``.pth`` files; the ``pin`` wheel (Pinocchio,
    used by the URDF arm plants) is found only through ``cmeel.pth``.  Folders
    that ``site`` already handled (a Python host's own site-packages) are left
    alone: their ``.pth`` lines must not run twice.
    """
    done = set() if sys.flags.no_site else {os.path.realpath(p) for p in site.getsitepackages()}
    if site.ENABLE_USER_SITE:
        done.add(os.path.realpath(site.getusersitepackages()))
    for p in list(sys.path):
        real = os.path.realpath(p or ".")
        if Path(p).name in ("site-packages", "dist-packages") and real not in done and Path(p).is_dir():
            site.addsitedir(p)
            done.add(real)


_process_pth_files()

import numpy as np  # noqa: E402
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String  # noqa: E402
from pythonfmu.enums import Fmi2Status  # noqa: E402

import fjedr  # noqa: E402
from fjedr.fmi import fmu_state  # noqa: E402
from fjedr.core.params import ParamError  # noqa: E402

__all__ = ["SlaveBase", "ParamSpec", "specs_from_dataclass", "Ts_SPEC", "MAX_SAMPLES_PER_STEP", "LOG_QUEUE_MAX"]

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUSALITY = {c.name: c for c in Fmi2Causality}
_VARIABILITY = {v.name: v for v in Fmi2Variability}

STEP_TOL = 1e-9
"""Relative tolerance (times Ts) when matching communication points to sample instants."""
MAX_SAMPLES_PER_STEP = 100_000
"""Most sample times Ts one fmi2DoStep may cover (bounded work per call: doStep(0, 1e9) is refused)."""
MAX_START_TIME = 1e9
"""Largest |startTime| in s (31.7 years, beyond any co-simulation run).  The FMUs count samples
as integers t / Ts: startTime = 1e308 overflowed that count ("cannot convert float infinity to
integer" at initialisation)."""
LOG_QUEUE_MAX = 200
"""Most log messages kept between two FMI calls; beyond, one message counts the dropped ones."""

TEXT_CACHE_MAX = 256
"""Distinct log texts kept as shared objects (see :func:`_shared_text`)."""

_CATEGORY = {int(Fmi2Status.warning): "logStatusWarning", int(Fmi2Status.discard): "logStatusDiscard",
             int(Fmi2Status.error): "logStatusError", int(Fmi2Status.fatal): "logStatusFatal"}
"""The log category of a status, as pythonfmu derives it, as constant strings (other statuses: logAll)."""

_TEXTS: dict[str, str] = {}


def _shared_text(text: str) -> str:
    """One shared string object per distinct message text (up to :data:`TEXT_CACHE_MAX` texts).

    With pythonfmu 0.7.0's binary, every new string object logged stays allocated after
    the queue is drained, whether the host has logging on or off (measured: 10^5 steps
    refused for a NaN input grew the host's RSS by 21 MB; with shared texts and constant
    categories by 0.00 MB).  A repeated refusal logs the same objects again.
    """
    shared = _TEXTS.get(text)
    if shared is None:
        if len(_TEXTS) >= TEXT_CACHE_MAX:
            return text
        shared = _TEXTS[text] = text
    return shared


# --------------------------------------------------------------------------- parameter specs
@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One library parameter as FMU variable(s).

    ``name`` is the FMU base name and also the key the library uses in its
    error messages (``K_D``, ``joint.K``, ``reference.kind``); ``path`` locates
    the value in the nested parameter table.  A vector gives ``name[1..n]``.
    Text parameters with a fixed set of choices become Integer codes 1..m.
    """

    name: str
    path: tuple
    kind: str
    vector: bool
    unit: str | None
    doc: str
    vmin: Any = None
    vmax: Any = None
    choices: tuple | None = None

    def description(self, i: int | None = None) -> str:
        d = self.doc
        if self.choices:
            d += ": " + ", ".join(f"{j + 1} = {c}" for j, c in enumerate(self.choices))
        if i is not None:
            d += f" (joint {i})"
        return d

    def to_code(self, value):
        """Table value -> FMU value (choice text -> its 1-based code)."""
        if self.choices:
            return self.choices.index(value) + 1
        if self.vector:
            return [float(x) for x in value]
        return value

    def from_code(self, value, file):
        """FMU value -> table value; an unknown choice code raises :class:`ParamError`."""
        if self.choices:
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= len(self.choices):
                raise ParamError(file, self.name, value, "must be one of the codes " + ", ".join(
                    f"{j + 1} ({c})" for j, c in enumerate(self.choices)))
            return self.choices[value - 1]
        if self.vector:
            return list(value)
        return value


_MIN_OF_RULE = {"positive": 0.0, "nonnegative": 0.0}


def specs_from_dataclass(cls, prefix: str = "", path: tuple = (), skip: tuple = ()) -> list[ParamSpec]:
    """Parameter specs of a fjedr parameter dataclass (fields made with :func:`fjedr.core.params.param`)."""
    out = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        m = f.metadata
        rule = m.get("rule", "finite")
        name, fpath = prefix + f.name, path + (f.name,)
        unit = m.get("unit") if m.get("unit") not in ("", "-", None) else None
        doc = m.get("doc", f.name)
        if rule == "table":
            out += specs_from_dataclass(m["cls"], name + ".", fpath, skip)
        elif rule == "int>=1":
            out.append(ParamSpec(name, fpath, "Integer", False, None, doc, vmin=1))
        elif rule == "bool":
            out.append(ParamSpec(name, fpath, "Boolean", False, None, doc))
        elif rule == "path":
            out.append(ParamSpec(name, fpath, "String", False, None, doc))
        elif rule == "text":
            if m.get("choices"):
                ch = tuple(m["choices"])
                out.append(ParamSpec(name, fpath, "Integer", False, None, doc, vmin=1, vmax=len(ch), choices=ch))
            else:
                out.append(ParamSpec(name, fpath, "String", False, None, doc))
        else:
            out.append(ParamSpec(name, fpath, "Real", bool(m.get("vector")), unit, doc, vmin=_MIN_OF_RULE.get(rule)))
    return out


Ts_SPEC = ParamSpec("Ts", ("Ts",), "Real", False, "s", "sample time Ts", vmin=0.0)


def _get_path(table: dict, path: tuple):
    for key in path:
        table = table[key]
    return table


def _set_path(table: dict, path: tuple, value) -> None:
    for key in path[:-1]:
        table = table.setdefault(key, {})
    table[path[-1]] = value


def _loaded_build_id() -> str | None:
    """Build id of the fjedr package actually imported (the first FMU loaded wins)."""
    p = Path(fjedr.__file__).resolve().parent / "_fmu_build.json"
    try:
        return json.loads(p.read_text())["build"]
    except (OSError, ValueError, KeyError):
        return None


# --------------------------------------------------------------------------- base slave
class SlaveBase(Fmi2Slave):
    """Variable registry with metadata, safe entry points, JSON FMU state.

    Subclasses implement ``_build()`` (library objects from the parameters, at
    the end of initialisation), ``_step(t, dt) -> bool``, and ``_lib_state()`` /
    ``_restore_lib_state(d)``.  Generated FMU scripts set the class attributes
    below.
    """

    MODEL_NAME = ""
    """FMU model name and modelIdentifier (the FMU file stem)."""
    BUILD_ID = ""
    """Hash of the bundled sources, to detect FMUs of different builds in one process."""
    DESCRIPTION = ""
    DEFAULTS: dict = {}
    """Validated default parameter table (nested, as in the TOML files)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = self.MODEL_NAME or type(self).__name__
        self.description = self.DESCRIPTION or None
        self.version = fjedr.__version__
        self.meta: dict[str, dict] = {}
        self._param_specs: list[ParamSpec] = []
        self._par: dict[str, Any] = {}
        self._mode = "instantiated"
        self._t_start = 0.0
        self._invalid: str | None = None
        self._built_par: str | None = None
        self._warned: set[str] = set()
        loaded = _loaded_build_id()
        if loaded is not None and self.BUILD_ID and loaded != self.BUILD_ID:
            self._log(f"{self.modelName}: this process already imported the fjedr package of another FMU build "
                      f"({loaded[:12]}, this FMU: {self.BUILD_ID[:12]}); that code is used. Rebuild all FMUs "
                      f"together to be sure they match.", Fmi2Status.warning)

    # ------------------------------------------------------------------ registration
    def add(self, kind: str, name: str, causality: str, variability: str, description: str,
            getter: Callable[[], Any], setter: Callable[[Any], None] | None = None, *, unit: str | None = None,
            vmin=None, vmax=None, depends: tuple = ()) -> None:
        """Register one FMI variable and its metadata for modelDescription.xml."""
        initial = None if causality == "input" else Fmi2Initial.exact
        if setter is None:
            setter = self._make_reject(name, causality)
        var = _TYPES[kind](name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
                           description=description, initial=initial, getter=getter, setter=setter)
        self.register_variable(var, nested=False)
        self.meta[name] = {"type": kind, "causality": causality, "variability": variability, "unit": unit,
                           "min": vmin, "max": vmax, "depends": tuple(depends), "description": description}

    def _make_reject(self, name: str, causality: str):
        def reject(value):
            self._error(f"variable {name} has causality {causality} and cannot be set (value {value!r} ignored)")
        return reject

    def add_parameters(self, specs: list[ParamSpec], defaults: dict, n: int) -> None:
        """Register ``specs`` as fixed parameters with start values taken from ``defaults``."""
        for spec in specs:
            self._param_specs.append(spec)
            self._par[spec.name] = spec.to_code(_get_path(defaults, spec.path))
            if spec.vector:
                for i in range(n):
                    self.add(spec.kind, f"{spec.name}[{i + 1}]", "parameter", "fixed", spec.description(i + 1),
                             (lambda s=spec.name, i=i: self._par[s][i]),
                             (lambda v, s=spec, i=i: self._set_par(s, v, i)), unit=spec.unit, vmin=spec.vmin,
                             vmax=spec.vmax)
            else:
                self.add(spec.kind, spec.name, "parameter", "fixed", spec.description(),
                         (lambda s=spec.name: self._par[s]), (lambda v, s=spec: self._set_par(s, v)),
                         unit=spec.unit, vmin=spec.vmin, vmax=spec.vmax)

    def _set_par(self, spec: ParamSpec, value, i: int | None = None) -> None:
        name = spec.name if i is None else f"{spec.name}[{i + 1}]"
        if self._mode not in ("instantiated", "initialization"):
            self._error(f"parameter {name} is fixed: the new value {value!r} set after initialisation is ignored")
            return
        conv = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[spec.kind]
        value = conv(value)
        if i is None:
            self._par[spec.name] = value
        else:
            self._par[spec.name][i] = value

    def param_table(self, base: dict, file) -> dict:
        """Nested parameter table (TOML layout) from the current parameter values."""
        table = json.loads(json.dumps(base))
        for spec in self._param_specs:
            if spec.path[0] == "Ts":
                continue
            _set_path(table, spec.path, spec.from_code(self._par[spec.name], file))
        return table

    def param_message(self, exc: ParamError) -> str:
        """An invalid-parameter message naming the FMU variables and their values."""
        names = []
        for key in str(exc.key).replace("*", " ").split():
            for spec in self._param_specs:
                if spec.name == key:
                    val = self._par[key]
                    if spec.vector:
                        names += [f"{key}[{i + 1}] = {v!r}" for i, v in enumerate(val)]
                    else:
                        names.append(f"{key} = {val!r}")
        what = ", ".join(names) if names else f"{exc.key} = {exc.value!r}"
        return f"{self.modelName}: invalid parameter {what}: {exc.rule}"

    # ------------------------------------------------------------------ logging
    def _log(self, msg: str, status: Fmi2Status = Fmi2Status.ok) -> None:
        # pythonfmu hands the message to the host logger as a printf format string
        q = self.log_queue
        if len(q) >= LOG_QUEUE_MAX:
            # keep the first messages and the worst status; count the rest in the last entry
            self._dropped = getattr(self, "_dropped", 0) + 1
            last = q[-1]
            last.status = max(last.status, status, key=int)
            last.msg = f"{self.modelName}: {self._dropped} more messages dropped (log queue full)"
            return
        self._dropped = 0
        self.log(_shared_text(str(msg).replace("%", "%%")), status, _CATEGORY.get(int(status), "logAll"))

    def _error(self, msg: str) -> None:
        self._log(msg, Fmi2Status.error)

    def _warn_once(self, key: str, msg: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self._log(msg, Fmi2Status.warning)

    # ------------------------------------------------------------------ FMI entry points
    def _in_mode(self, call: str, *modes: str) -> bool:
        """True if the FMU is in one of ``modes``; else logs the illegal call sequence (fmi2Error)."""
        if self._mode in modes:
            return True
        self._error(f"{self.modelName}: {call} is not allowed in mode {self._mode} (allowed in: {', '.join(modes)}); "
                    f"call ignored")
        return False

    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None, *args):
        if not self._in_mode("fmi2SetupExperiment", "instantiated"):
            return
        t = float(start_time)
        if not math.isfinite(t):
            self._error(f"{self.modelName}: fmi2SetupExperiment: startTime = {t!r} is not finite; 0 is used")
            t = 0.0
        elif abs(t) > MAX_START_TIME:
            self._error(f"{self.modelName}: fmi2SetupExperiment: startTime = {t!r} s is outside "
                        f"+-{MAX_START_TIME:g} s (MAX_START_TIME: the FMU counts samples t / Ts in double "
                        f"precision); 0 is used")
            t = 0.0
        self._t_start = t

    def enter_initialization_mode(self):
        if self._in_mode("fmi2EnterInitializationMode", "instantiated"):
            self._mode = "initialization"

    def exit_initialization_mode(self):
        if self._in_mode("fmi2ExitInitializationMode", "initialization"):
            self._mode = "step"
            self._initialize()

    def _initialize(self) -> None:
        try:
            self._build()
            self._built_par = self._par_key()
            self._invalid = None
        except ParamError as exc:
            self._invalid = self.param_message(exc)
            self._error(self._invalid)
        except Exception as exc:  # noqa: BLE001 - nothing may escape into pythonfmu
            self._invalid = f"{self.modelName}: initialisation failed: {exc}"
            self._error(self._invalid)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._mode != "step":
            self._error(f"{self.modelName}: fmi2DoStep called in mode {self._mode} (allowed only after "
                        f"fmi2ExitInitializationMode and before fmi2Terminate)")
            return False
        if self._invalid is not None:
            self._error(self._invalid)
            return False
        try:
            t, dt = float(current_time), float(step_size)
            bad = self.check_step(t, dt, self._ts)
            if bad:
                self._error(bad)
                return False
            return bool(self._step(t, dt))
        except Exception as exc:  # noqa: BLE001
            self._error(f"{self.modelName}: do_step(t={current_time!r}, dt={step_size!r}) failed: {exc}")
            return False

    def terminate(self):
        if self._in_mode("fmi2Terminate", "step"):
            self._mode = "terminated"

    # pythonfmu raises on an unknown value reference or a wrong type: never let that escape
    def _guard_get(self, what: str, getter, vrs, fallback):
        try:
            return getter(vrs)
        except Exception as exc:  # noqa: BLE001
            self._error(f"{self.modelName}: fmi2Get{what}({list(vrs)!r}) failed: {exc}")
            return [fallback] * len(vrs)

    def _guard_set(self, what: str, setter, vrs, values) -> None:
        try:
            setter(vrs, values)
        except Exception as exc:  # noqa: BLE001
            self._error(f"{self.modelName}: fmi2Set{what}({list(vrs)!r}) failed: {exc}")

    def get_real(self, vrs):
        return self._guard_get("Real", super().get_real, vrs, math.nan)

    def get_integer(self, vrs):
        return self._guard_get("Integer", super().get_integer, vrs, 0)

    def get_boolean(self, vrs):
        return self._guard_get("Boolean", super().get_boolean, vrs, False)

    def get_string(self, vrs):
        return self._guard_get("String", super().get_string, vrs, "")

    def set_real(self, vrs, values):
        self._guard_set("Real", super().set_real, vrs, values)

    def set_integer(self, vrs, values):
        self._guard_set("Integer", super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._guard_set("Boolean", super().set_boolean, vrs, values)

    def set_string(self, vrs, values):
        self._guard_set("String", super().set_string, vrs, values)

    def check_step(self, t: float, dt: float, ts: float) -> str | None:
        """None if ``fmi2DoStep(t, dt)`` is a step this FMU takes, else the reason it is refused."""
        where = f"{self.modelName}: fmi2DoStep(currentCommunicationPoint = {t!r}, communicationStepSize = {dt!r})"
        if not (math.isfinite(t) and math.isfinite(dt)):
            return f"{where}: time and step size must be finite"
        if dt < 0:
            return f"{where}: the communication step size must not be negative; step refused, state unchanged"
        if dt > MAX_SAMPLES_PER_STEP * ts:
            return (f"{where}: the step covers {dt / ts:.3g} sample times Ts = {ts!r} s, more than the limit "
                    f"MAX_SAMPLES_PER_STEP = {MAX_SAMPLES_PER_STEP} (bounded work per call); take smaller steps")
        return None

    def check_inputs(self, buf: np.ndarray, names: list[str]) -> str | None:
        """None if every input is finite, else a message naming the offending input variables."""
        if math.isfinite(buf.sum()):  # a finite sum: every entry is finite (NaN and +-Inf propagate)
            return None
        if np.isfinite(buf).all():  # finite entries whose sum overflowed
            return None
        bad = [f"{names[j]} = {float(buf[j])!r}" for j in np.flatnonzero(~np.isfinite(buf))]
        return f"{self.modelName}: input {', '.join(bad)} is not finite; step rejected, state unchanged"

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict:
        try:
            state = fmu_state.header(self.modelName, self.BUILD_ID)
            state.update(mode=self._mode, t_start=self._t_start, invalid=self._invalid, params=self._par)
            state.update(self._lib_state())
            return fmu_state.jsonable(state)
        except Exception as exc:  # noqa: BLE001
            self._error(f"{self.modelName}: cannot save the FMU state: {exc}")
            return {"error": str(exc)}

    def _set_fmu_state(self, state: dict) -> None:
        """Apply a saved state all or nothing: on any problem the state before the call is put back."""
        if isinstance(state, dict) and "error" in state and "format" not in state:
            self._error(f"{self.modelName}: cannot restore the FMU state: {state['error']}")
            return
        try:
            fmu_state.check_header(state, self.modelName)
        except Exception as exc:  # noqa: BLE001
            self._error(f"{self.modelName}: cannot restore the FMU state: {exc}")
            return
        before = self._get_fmu_state()
        try:
            self._apply_state(state)
        except Exception as exc:  # noqa: BLE001
            try:
                self._apply_state(before)
            except Exception as exc2:  # noqa: BLE001 - the state saved a moment ago does not apply: say so
                self._invalid = f"{self.modelName}: the FMU state could not be restored nor rolled back: {exc2}"
            self._error(f"{self.modelName}: cannot restore the FMU state (nothing changed): {exc}")

    def _apply_state(self, state: dict) -> None:
        s = fmu_state.from_jsonable(state)
        par = s["params"]
        if not isinstance(par, dict) or set(par) != set(self._par):
            raise fmu_state.StateError("the state has a different parameter set (another FMU version?)")
        for k, v in par.items():
            if isinstance(self._par[k], list) != isinstance(v, list) or (
                    isinstance(v, list) and len(v) != len(self._par[k])):
                raise fmu_state.StateError(f"parameter {k} has the wrong shape in the state")
        if s["mode"] not in ("instantiated", "initialization", "step", "terminated"):
            raise fmu_state.StateError(f"unknown mode {s['mode']!r} in the state")
        self._par = {k: (list(v) if isinstance(v, list) else v) for k, v in par.items()}
        self._mode, self._t_start, self._invalid = s["mode"], float(s["t_start"]), s["invalid"]
        if self._mode in ("step", "terminated") and self._invalid is None and self._built_par != self._par_key():
            self._initialize()
        self._restore_lib_state(s)

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        try:
            return fmu_state.to_bytes(state)
        except Exception as exc:  # noqa: BLE001
            return fmu_state.to_bytes({"error": f"cannot serialize the FMU state: {exc}"})

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes) -> dict:
        # called on the class by pythonfmu (no instance, no log): an error travels inside the state
        try:
            return fmu_state.from_bytes(data, cls.MODEL_NAME or None)
        except Exception as exc:  # noqa: BLE001
            return {"error": str(exc)}

    # ------------------------------------------------------------------ subclass hooks
    def _build(self) -> None:
        raise NotImplementedError

    def _step(self, t: float, dt: float) -> bool:
        raise NotImplementedError

    def _lib_state(self) -> dict:
        return {}

    def _restore_lib_state(self, s: dict) -> None:
        pass

    # ------------------------------------------------------------------ helpers
    def _par_key(self) -> str:
        return json.dumps(fmu_state.jsonable(self._par), sort_keys=True)

    @staticmethod
    def sample_index(t: float, ts: float) -> int:
        """k = round(t / Ts): the sample a communication point belongs to."""
        return int(round(t / ts))

    @staticmethod
    def snap(t: float, ts: float) -> float:
        """k * Ts if t is within STEP_TOL * Ts of that sample instant, else t."""
        k = round(t / ts)
        return k * ts if abs(t - k * ts) <= STEP_TOL * ts else t
