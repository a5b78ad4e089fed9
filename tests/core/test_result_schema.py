"""One result schema for every engine (fjedr.core.result_schema).

The paper case (single_link_rig, its FMU-default preset) runs for 1 s through every
engine: the in-process loop (delay 0 and 1), fjedr's fmpy master (Gauss-Seidel and
Jacobi), libcosim (Jacobi, in a fresh process) and an fmucontainer container FMU
under ``fmpy simulate`` (sequential).  Every engine must write the same column set,
each column must be in the schema, and the values must agree with the in-process
loop of the same delay.
"""
from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
from fmu_fixtures import fmu_dir  # noqa: F401
from masters import libcosim, oracle, read_result

from fjedr.fmi.cosim import cosim
from fjedr.fmi.external import build_container, run_container
from fjedr.core.result_schema import COLUMNS, column_spec, markdown_table, ordered, result_column, units_of
from fjedr.sim.loop import write_result
from fjedr.fmi.ssp import build_loop_ssp, loop_fmu_names, shipped_ssd

REPO = Path(__file__).resolve().parents[2]
LOOP, STOP, TS = "single_link_rig", 1.0, 0.01


def test_schema_names_are_unique_and_have_units():
    names = [c.name for c in COLUMNS]
    assert len(names) == len(set(names))
    assert names[0] == "time"
    assert all(c.unit and c.description and c.shape in ("scalar", "joint", "matrix") for c in COLUMNS)
    assert column_spec("D_hat[1,2]").unit == "s^2" and column_spec("theta_meas[3]").unit == "rad"
    with pytest.raises(KeyError, match="not_a_column"):
        column_spec("not_a_column[1]")


def test_fmu_names_map_to_schema_columns():
    assert result_column("plant", "theta[2]") == "theta_meas[2]"
    assert result_column("plant", "theta_true[2]") == "theta[2]"
    assert result_column("controller", "dtheta_used[1]") == "dtheta_est[1]"
    assert result_column("plant", "sample") is None
    assert list(ordered({"u[1]": 0, "theta[2]": 0, "time": 0, "theta[1]": 0})) == ["time", "theta[1]", "theta[2]",
                                                                                   "u[1]"]


def test_docs_list_every_column():
    """docs/cosim.md holds the schema table as generated (regenerate it from markdown_table())."""
    doc = (REPO / "docs" / "cosim.md").read_text()
    assert markdown_table() in doc


@pytest.fixture(scope="module")
def engines(fmu_dir, tmp_path_factory):
    """Result of the paper case per engine, with the in-process loop's delay it must equal."""
    tmp = tmp_path_factory.mktemp("engines")
    c, p = loop_fmu_names(LOOP)
    runs = {
        "simulate": (oracle(LOOP, STOP, delay=0), 0),
        "simulate delay=1": (oracle(LOOP, STOP, delay=1), 1),
        "cosim gauss-seidel": (cosim(fmu_dir / c, fmu_dir / p, STOP, TS, order="gauss-seidel"), 0),
        "cosim jacobi": (cosim(fmu_dir / c, fmu_dir / p, STOP, TS, order="jacobi"), 1),
    }
    ssp = build_loop_ssp(LOOP, fmu_dir, tmp / "loop.ssp")
    runs["libcosim"] = (libcosim(ssp, STOP, tmp / "lc"), 1)
    fmu = build_container(shipped_ssd(LOOP), fmu_dir, tmp / "loop.fmu", order="gauss-seidel")
    runs["container"] = (run_container(fmu, STOP, TS, order="gauss-seidel"), 0)
    return runs


def test_every_engine_writes_the_same_columns(engines, tmp_path):
    ref = list(engines["simulate"][0].columns)
    assert {"theta[1]", "theta_meas[1]", "dtheta[1]", "dtheta_est[1]", "theta_m_meas[1]", "tau_s[1]", "energy",
            "V_tracking"} <= set(ref)
    for label, (res, _) in engines.items():
        cols = list(res.columns)
        assert set(cols) == set(ref), (label, sorted(set(cols) ^ set(ref)))
        assert cols == list(ordered(res.columns)), label   # schema order
        out = write_result(res, tmp_path / re.sub(r"\W+", "_", label))
        with open(out / "result.csv", newline="") as fh:
            header = next(csv.reader(fh))
        units = json.loads((out / "summary.json").read_text())["units"]
        assert header[0] == "time" and set(header) <= set(units), label
        assert units == {**units_of(header), **units}, label


@pytest.mark.parametrize("label", ["cosim gauss-seidel", "cosim jacobi", "libcosim", "container"])
def test_every_engine_agrees_with_the_in_process_loop(engines, label):
    """All columns within 1e-9 of their range (the FMUs run the same code), the true and estimated rates differ."""
    res, delay = engines[label]
    ref = engines["simulate" if delay == 0 else "simulate delay=1"][0]
    assert np.allclose(res.time, ref.time, rtol=0, atol=1e-12)
    bad = {}
    for k, v in ref.columns.items():
        scale = max(1.0, float(np.max(np.abs(v))))
        d = float(np.max(np.abs(res.columns[k] - v)))
        if not d <= 1e-9 * scale:
            bad[k] = d
    assert not bad, bad
    # true rate and the controller's estimate are different signals (issue: the estimate used to overwrite it)
    assert np.max(np.abs(res.columns["dtheta[1]"] - res.columns["dtheta_est[1]"])) > 1e-3


def test_true_and_measured_angles_differ_by_the_sensor_quantum(engines):
    res = engines["simulate"][0]
    q = 1.45e-3  # models/single_link_rig.toml, both sensors
    for true, meas in (("theta[1]", "theta_meas[1]"), ("theta_m[1]", "theta_m_meas[1]")):
        d = np.abs(res.columns[meas] - res.columns[true])
        assert d.max() <= q / 2 + 1e-12 and d.max() > q / 10, (true, d.max())


def test_fine_macro_step_takes_errors_at_the_controller_samples(fmu_dir):
    """cosim --step 0.001 with Ts = 10 ms: the summary's errors are those of the controller samples.

    Between samples the controller holds theta_d of its last sample; comparing the true
    angle with that held value on every 1 ms row overstates max|e|.  At the samples the
    1 ms run must give the 10 ms run's errors (the plant integrates the same held
    voltages in ten 1 ms pieces: equal to the integrator's accuracy).
    """
    c, p = loop_fmu_names(LOOP)
    stop = 20.0
    coarse = cosim(fmu_dir / c, fmu_dir / p, stop, TS)
    fine = cosim(fmu_dir / c, fmu_dir / p, stop, 0.001)
    assert fine.summary["controller_ts"] == TS and fine.summary["controller_samples"] == coarse.time.size
    np.testing.assert_allclose(fine.summary["max_abs_error"], coarse.summary["max_abs_error"], rtol=1e-6)
    np.testing.assert_allclose(fine.summary["rms_error"], coarse.summary["rms_error"], rtol=1e-6)
    half = fine.time >= stop / 2
    every_row = np.max(np.abs(fine.columns["theta[1]"] - fine.columns["theta_d[1]"])[half])
    # what the summary used to report: larger, by the held reference (at most max|dtheta_d| * Ts = 6.3 mrad)
    # plus the true error between samples (5 mrad allowed)
    assert fine.summary["max_abs_error"][0] * 1.001 < every_row <= fine.summary["max_abs_error"][0] + 0.0063 + 0.005


def test_controller_fmu_output_units_are_the_result_schema_units():
    """The controller FMU declares its outputs' units in fmu_src; the result columns they become must agree."""
    import importlib
    import sys

    sys.path.insert(0, str(REPO / "fmu_src"))
    try:
        outputs = importlib.import_module("fjedr_fmu_controller").OUTPUTS
    finally:
        sys.path.remove(str(REPO / "fmu_src"))
    assert outputs
    for name, _key, shape, unit, _doc in outputs:
        var = {"vec": f"{name}[1]", "mat": f"{name}[1,1]", "scalar": name}[shape]
        column = result_column("controller", var)
        assert column is not None, name
        assert column_spec(column).unit == (unit or "1"), (name, unit, column_spec(column).unit)
