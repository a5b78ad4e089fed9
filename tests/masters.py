"""Shared helpers of the tests that compare masters: the in-process oracle, result.csv, libcosim in a fresh process."""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from fjedr.core.controller import FatController
from fjedr.core.params import load_plant
from fjedr.fmi.ssp import loop_controller_params
from fjedr.sim.loop import Result, simulate

REPO = Path(__file__).resolve().parent.parent
TS = 0.01


def oracle(loop: str, stop_time: float, delay: int, params=None) -> Result:
    plant = load_plant(loop)
    params = params or loop_controller_params(loop)
    return simulate(plant, FatController(params, plant.n, TS), stop_time=stop_time, ts=TS, delay=delay)


def read_result(path: Path) -> Result:
    with open(path / "result.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    return Result(data[:, 0], {name: data[:, j] for j, name in enumerate(rows[0][1:], start=1)})


def libcosim(ssp: Path, stop_time: float, out: Path) -> Result:
    """run_libcosim in a fresh Python process; the result comes back as result.csv."""
    code = ("import sys; from fjedr.fmi.external import run_libcosim; from fjedr.sim.loop import write_result; "
            "write_result(run_libcosim(sys.argv[1], float(sys.argv[2]), float(sys.argv[3])), sys.argv[4])")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", code, str(ssp), repr(stop_time), repr(TS), str(out)],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return read_result(out)
