"""The README's `fmpy simulate` example: the shipped input CSV drives the controller FMU alone."""
import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

from fjedr.cosim import cosim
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
