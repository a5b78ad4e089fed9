"""The docs examples: the README's `fmpy simulate` example and the Python scripts in docs/examples/, all run."""
import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fjedr.fmi.cosim import cosim
from fmu_fixtures import REPO, fmu_dir  # noqa: F401

EXAMPLE = REPO / "docs" / "examples" / "controller_n1_input.csv"


def test_example_input_is_the_closed_loop_and_fmpy_simulate_reproduces_its_commands(fmu_dir, tmp_path):
    loop = cosim(fmu_dir / "fjedr_controller_n1.fmu", fmu_dir / "fjedr_plant_single_link_rig.fmu",
                 stop_time=20.0, step=0.01)
    rows = list(csv.DictReader(open(EXAMPLE)))
    assert len(rows) == 2001
    # the file is current: the measured angles of today's paper-case loop (regenerate with
    # python docs/examples/make_controller_input.py otherwise)
    np.testing.assert_array_equal([float(r["theta[1]"]) for r in rows], loop.columns["theta_meas[1]"])
    np.testing.assert_array_equal([float(r["theta_m[1]"]) for r in rows], loop.columns["theta_m_meas[1]"])

    out = tmp_path / "controller_n1.csv"
    proc = subprocess.run([str(Path(sys.executable).with_name("fmpy")), "simulate",
                           str(fmu_dir / "fjedr_controller_n1.fmu"), "--input-file", str(EXAMPLE),
                           "--output-interval", "0.01", "--stop-time", "20", "--output-file", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    got = list(csv.DictReader(open(out)))
    u = np.array([float(r["u[1]"]) for r in got])
    # fmpy reports at t_k+1 the output of the step that started at t_k: the closed loop's u_k
    assert u[0] == 0.0
    np.testing.assert_array_equal(u[1:], loop.columns["u[1]"][:-1])


EXAMPLE_SCRIPTS = sorted(p for p in (REPO / "docs" / "examples").glob("*.py") if p.name != "make_controller_input.py")


def _run_example(name: str, tmp_path) -> str:
    proc = subprocess.run([sys.executable, str(REPO / "docs" / "examples" / name)], cwd=tmp_path,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_every_example_script_is_tested():
    assert {p.name for p in EXAMPLE_SCRIPTS} == {"margins_along_the_run.py", "reference_step.py"}


def test_margins_example_prints_the_margins_along_the_run(tmp_path):
    out = _run_example("margins_along_the_run.py", tmp_path).splitlines()
    assert out[0].startswith("sampled loop at Ts = 10 ms stable along the trajectory")
    rows = [[float(v) for v in line.split()] for line in out[2:]]
    assert len(rows) == 10 and rows[-1][0] == 20.0
    worst = float(out[0].rsplit("max spectral radius ", 1)[1].rstrip(")"))
    assert max(r[5] for r in rows) == pytest.approx(worst, abs=5e-5)      # printed to 4 digits
    assert all(r[1] > 1.5 and r[2] > 30 and r[3] > 1.5 and r[4] > 30 for r in rows)


def test_reference_step_example(tmp_path):
    out = _run_example("reference_step.py", tmp_path)
    assert "in-process run: rms |e| over 10-20 s = 0.0040 rad" in out
    assert "linearised loop at t = 20 s: theta after 3 s =" in out
