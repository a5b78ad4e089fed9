"""Compile and run the C host ``tests/chost/fjedr_host.c`` (a non-Python FMI 2.0 master).

The host is compiled with the system C compiler against the FMI 2.0 headers that fmpy
ships, once per test session.  It runs in a subprocess with the environment that
docs/fmu.md gives for non-Python hosts on Linux (:func:`host_env`: ``PYTHONPATH`` to the
site-packages of the Python that has numpy and scipy, **no** ``LD_PRELOAD``), so a
crash or an abort at exit shows as its exit code.

Other tests use :func:`run_host` with a failure scenario (``scenario=``, see the
usage text at the top of ``fjedr_host.c``) and check the exit code and the message.
"""
from __future__ import annotations

import csv
import os
import shutil
import site
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "fjedr_host.c"
EXIT_OK, EXIT_USAGE, EXIT_STATUS = 0, 2, 3
"""Exit codes of the host: every call returned fmi2OK / bad usage or unloadable FMU / a non-OK status."""

_compiled: dict[str, Path] = {}


def compile_host(build_dir: Path) -> Path:
    """The host executable, compiled into ``build_dir`` (once per process)."""
    if "exe" not in _compiled:
        import fmpy

        cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            raise RuntimeError("no C compiler (cc or gcc) to build the C host")
        exe = Path(build_dir) / "fjedr_host"
        headers = Path(fmpy.__file__).resolve().parent / "c-code"
        proc = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{headers}", "-o", str(exe),
                               str(SOURCE), "-ldl", "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {SOURCE.name} failed:\n{proc.stderr}")
        _compiled["exe"] = exe
    return _compiled["exe"]


def host_env() -> dict[str, str]:
    """The documented environment of a non-Python host: PYTHONPATH = site-packages, no LD_PRELOAD."""
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH", "PYTHONHOME")}
    env["PYTHONPATH"] = site.getsitepackages()[0]
    return env


@dataclass
class HostRun:
    """One run of the host: exit code, output, and the CSV it wrote (if any)."""

    returncode: int
    stdout: str
    stderr: str
    csv: Path | None

    def table(self) -> dict[str, np.ndarray]:
        """The CSV as columns (``time`` first), parsed exactly (the host writes %.17g)."""
        with open(self.csv, newline="") as fh:
            rows = list(csv.reader(fh))
        head, data = rows[0], np.array(rows[1:], dtype=float)
        return {name: data[:, j] for j, name in enumerate(head)}

    def joint(self, base: str) -> np.ndarray:
        """Columns ``base[1..n]`` as an array (samples x n)."""
        t = self.table()
        names = sorted((k for k in t if k.startswith(base + "[")), key=lambda k: int(k[len(base) + 1:-1]))
        return np.column_stack([t[k] for k in names])


def run_host(exe: Path, controller_dir: Path, plant_dir: Path | None = None, *, steps: int = 100, h: float = 0.01,
             out: Path | None = None, controller_params: dict | None = None, plant_params: dict | None = None,
             runs: int = 1, reload: bool = False, logging: bool = True, scenario: str | None = None,
             timeout: float = 300, env: dict | None = None) -> HostRun:
    """Run the C host on extracted FMUs (``plant_dir`` None: the controller alone).

    ``env``: the environment of the host process (default :func:`host_env`; ``{}`` for native FMUs).
    """
    cmd = [str(exe), "-n", str(steps), "-h", repr(float(h)), "-r", str(runs)]
    for prefix, params in (("c", controller_params), ("p", plant_params)):
        for name, value in (params or {}).items():
            v = int(value) if isinstance(value, bool) else value
            cmd += ["-p", f"{prefix}:{name}={v!r}" if isinstance(v, float) else f"{prefix}:{name}={v}"]
    if out is not None:
        cmd += ["-o", str(out)]
    if reload:
        cmd.append("-d")
    if not logging:
        cmd.append("-q")
    if scenario:
        cmd += ["-x", scenario]
    if plant_dir is None:
        cmd += ["-1", str(controller_dir)]
    else:
        cmd += [str(controller_dir), str(plant_dir)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=host_env() if env is None else env,
                          timeout=timeout)
    return HostRun(proc.returncode, proc.stdout, proc.stderr, out if out is not None and out.exists() else None)
