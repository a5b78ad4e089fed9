"""Shared helpers of the FMU integration tests: build every FMU once per session, load them with fmpy.

The FMUs are built by ``build_fmu.py`` (and ``fjedr build-fmu --native``) in a subprocess (so the
CLI is exercised and this process imports the FMUs' Python code the way a host does), once per test
run: under pytest-xdist the first worker to get there builds into the run's shared temp dir while
the others wait on a file lock, then every worker reads the same files.
"""
from __future__ import annotations

import ctypes
import fcntl
import itertools
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONTROLLER_NS = (1, 2, 3)

_cache: dict[str, object] = {}


def plant_model_names() -> list[str]:
    from fjedr.build.fmu_build import plant_models

    return plant_models()


def all_fmu_names() -> list[str]:
    return [f"fjedr_controller_n{n}" for n in CONTROLLER_NS] + [f"fjedr_plant_{m}" for m in plant_model_names()]


def shared_build(tmp_path_factory, name: str, build) -> Path:
    """``build(out)`` into the folder ``name`` of this test run, once for all xdist workers.

    Under xdist every worker's session temp dir is a child of the run's; outside it the session's own is used.
    A build that failed is retried by the next caller (no ``.done`` marker), and its error is raised again.
    """
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    out = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / ".done").exists():
            out.mkdir(exist_ok=True)
            build(out)
            (out / ".done").write_text("")
    return out


def _build_python_fmus(out: Path) -> None:
    proc = subprocess.run([sys.executable, str(REPO / "build_fmu.py"), "--out", str(out), "--docs",
                           str(out / "fmu.md")], capture_output=True, text=True, cwd=str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Directory with every built FMU and the regenerated port reference ``fmu.md``."""
    if "dir" not in _cache:
        _cache["dir"] = shared_build(tmp_path_factory, "fmu", _build_python_fmus)
    return _cache["dir"]


class LoadedFmu:
    """One extracted FMU: model description, value references, log capture, fmpy instances."""

    def __init__(self, path: Path):
        from fmpy import extract, read_model_description

        self.path = Path(path)
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self._instances: set[str] = set()

    def names(self, base: str) -> list[str]:
        """``base[1]``, ``base[2]``, ... (or ``base[1,1]``, ``base[1,2]``, ...) in model order; ``[base]`` for a scalar."""
        if base in self.vr:
            return [base]
        return [v.name for v in self.md.modelVariables if v.name.startswith(base + "[")]

    def refs(self, base: str) -> list[int]:
        return [self.vr[n] for n in self.names(base)]

    @property
    def messages(self) -> list[tuple[int, str]]:
        """(status, message) logged by the instances of this FMU, oldest first."""
        return [(status, msg) for inst, status, msg in _LOG if inst in self._instances]

    def clear_messages(self) -> None:
        _LOG[:] = [entry for entry in _LOG if entry[0] not in self._instances]

    def instance(self, name: str = "inst", *, init: bool = True, params: dict | None = None, start: float = 0.0):
        """A new fmpy FMU2Slave with logging on; its messages appear in ``self.messages``."""
        from fmpy.fmi2 import FMU2Slave

        name = f"{name}#{next(_COUNTER)}"  # unique instance names: the log is shared
        self._instances.add(name)
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=_callbacks(), loggingOn=True)
        if init:
            initialize(self, fmu, params or {}, start)
        return fmu


_LOG: list[tuple[str, int, str]] = []
_COUNTER = itertools.count()


def _callbacks():
    """One fmi2CallbackFunctions for every instance, with this module's logger behind fmpy's proxy.

    fmpy's logger proxy (``addLoggerProxy``, which formats the variadic message in C) forwards to one
    process-wide logger: the one registered last. Any other fmpy instantiation in the process (e.g. an
    ``fmpy.simulate_fmu`` in an earlier test) registers its own and takes the messages. So the proxy is
    pointed at this module's logger again before each instance is made.
    """
    from fmpy.logging import addLoggerProxy

    if "callbacks" not in _cache:
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE)

        def logger(env, instance, status, category, message):
            _LOG.append((instance.decode("utf-8", "replace"), int(status), message.decode("utf-8", "replace")))

        cb = fmi2CallbackFunctions()
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _cache["callbacks"] = cb  # keeps the ctypes callbacks alive for the session
        _cache["logger"] = fmi2CallbackLoggerTYPE(logger)
    cb = _cache["callbacks"]
    cb.logger = _cache["logger"]  # the proxy forwards to what it replaces: this logger, not itself
    addLoggerProxy(ctypes.byref(cb))
    return cb


def set_values(lf: LoadedFmu, fmu, values: dict) -> None:
    for name, value in values.items():
        t = lf.var[name].type
        if t == "Real":
            fmu.setReal([lf.vr[name]], [float(value)])
        elif t == "Integer":
            fmu.setInteger([lf.vr[name]], [int(value)])
        elif t == "Boolean":
            fmu.setBoolean([lf.vr[name]], [bool(value)])
        else:
            fmu.setString([lf.vr[name]], [str(value)])


def refused(call, *args, name: str):
    """Run an fmpy call that must fail with fmi2Error; the ``FMICallException`` it raised."""
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException) as info:
        call(*args)
    # on a mismatch, what the FMUs of this process logged last (a fatal status says why only there)
    assert re.search(rf"{name} failed with status 3 \(error\)", str(info.value)), (str(info.value), _LOG[-8:])
    return info.value


def enter_initialization(lf: LoadedFmu, fmu, params: dict, start: float = 0.0) -> None:
    """Set ``params``, set up the experiment and enter initialisation mode (exit is the caller's)."""
    set_values(lf, fmu, params)
    fmu.setupExperiment(startTime=start)
    fmu.enterInitializationMode()


def initialization_errors(lf: LoadedFmu, params: dict, step: float = 0.01) -> list[str]:
    """The error messages of a new instance given ``params``: exiting initialisation and a first step must fail."""
    lf.clear_messages()
    fmu = lf.instance("bad", init=False)
    enter_initialization(lf, fmu, params)
    refused(fmu.exitInitializationMode, name="fmi2ExitInitializationMode")
    refused(fmu.doStep, 0.0, step, name="fmi2DoStep")
    errors = [m for s, m in lf.messages if s == 3]
    fmu.terminate()
    fmu.freeInstance()
    return errors


def check_state_round_trip(lf: LoadedFmu, fmu, run) -> bytes:
    """From where ``fmu`` stands, ``run(instance)`` (a continuation, its outputs) must repeat exactly after the FMU
    state is restored, and in a second instance that deserializes it; a corrupted or truncated serialized state is
    refused (fmi2Error, a checksum message).  Frees the state and the second instance; returns the serialized state."""
    from fmpy.fmi1 import FMICallException

    state = fmu.getFMUstate()
    blob = fmu.serializeFMUstate(state)
    after = run(fmu)
    fmu.setFMUstate(state)
    assert run(fmu) == after
    other = lf.instance("other")
    other.setFMUstate(other.deSerializeFMUstate(blob))
    assert run(other) == after
    bad = bytearray(blob)
    bad[40] ^= 0xFF
    with pytest.raises(FMICallException):
        other.deSerializeFMUstate(bytes(bad))
    with pytest.raises(FMICallException):
        other.deSerializeFMUstate(blob[:-3])
    assert any("checksum" in m for _, m in lf.messages)
    fmu.freeFMUstate(state)
    other.freeInstance()
    return blob


def initialize(lf: LoadedFmu, fmu, params: dict, start: float = 0.0) -> None:
    enter_initialization(lf, fmu, params, start)
    fmu.exitInitializationMode()


def loaded(fmu_dir: Path, name: str) -> LoadedFmu:
    """The extracted FMU ``name`` (extracted once per session)."""
    key = f"loaded:{name}"
    if key not in _cache:
        _cache[key] = LoadedFmu(fmu_dir / f"{name}.fmu")
    return _cache[key]  # type: ignore[return-value]


def clean_env() -> dict:
    """Environment without PYTHONPATH: a subprocess then sees only what the FMU bundles."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return env


# --------------------------------------------------------------------------- the native FMUs
def build_native_fmus(out: Path, *options: str) -> Path:
    """Every native FMU (``fjedr build-fmu --native [options]``, through the CLI) into ``out``."""
    proc = subprocess.run([sys.executable, "-m", "fjedr.cli", "build-fmu", "--native", "--out", str(out), *options],
                          capture_output=True, text=True, cwd=str(REPO))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


@pytest.fixture(scope="session")
def native_dir(tmp_path_factory) -> Path:
    """Every native FMU (controllers and plants, FMI 2.0 and 3.0) with this machine's binary only
    (``--host-only``), built once per test run through the CLI. The cross-compiled binaries are
    checked by the slow tests on :func:`native_cross_dir` and, bounded, by tests/build/test_native_cross.py."""
    if "native_dir" not in _cache:
        _cache["native_dir"] = shared_build(tmp_path_factory, "native_fmu",
                                            lambda out: build_native_fmus(out, "--host-only"))
    return _cache["native_dir"]


@pytest.fixture(scope="session")
def native_cross_dir(tmp_path_factory) -> Path:
    """Every native FMU for every platform (``fjedr build-fmu --native`` as a user runs it; needs ziglang).

    On a fresh machine this takes minutes (zig first builds the Windows C library): slow tests only."""
    from fjedr.build.native.toolchain import zig_available

    if not zig_available():
        pytest.skip("cross-compiling needs the ziglang package (extra 'native')")
    if "native_cross_dir" not in _cache:
        _cache["native_cross_dir"] = shared_build(tmp_path_factory, "native_fmu_all", build_native_fmus)
    return _cache["native_cross_dir"]


def model_description(path: Path):
    """The root of the modelDescription.xml of the FMU at ``path``."""
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def assert_validators_report_nothing(path: Path) -> None:
    """fmpy's validation and FMU Check (``fmutool -check``) find no error in the FMU at ``path``."""
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(path)) == []
    proc = subprocess.run([str(Path(sys.executable).with_name("fmutool")), "-input", str(path), "-check"],
                          capture_output=True, text=True)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "ERROR" not in out and "No semantic error" in out, out
