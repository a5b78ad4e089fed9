"""``fjedr excite`` and ``fjedr identify`` on the command line: files, the walk, one-line errors for bad logs."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cli_run import assert_one_line_error, run_cli
from fmu_fixtures import fmu_dir  # noqa: F401
from fjedr.core.params import load_plant
from fjedr.identify.log import read_log
from fjedr.identify.structure import structure_of

Q12_PLANT = """name = "rig_q"
n = 1
[rigid]
kind = "single_link"
m = 0.353
lc = 0.15
I = 2.65e-3
[joint]
K = [2.0]
J = [2.0e-3]
B = [5.0e-3]
r = [1.0]
Km = [0.234]
Kb = [0.26]
La = [2.5e-3]
Ra = [2.5]
u_max = [12.0]
[measurement]
quantum = 1.45e-3
quantum_m = 1.45e-3
"""


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Two 60 s logs of the default experiment (seeds 1, 2) on the rig with 12-bit sensors, by ``fjedr excite``."""
    d = tmp_path_factory.mktemp("excite")
    (d / "rig.toml").write_text(Q12_PLANT)
    for seed in (1, 2):
        rc = _main(["excite", "--kind", "single_link", "--seed", str(seed), "--run", str(d / "rig.toml"),
                    "--out", str(d / f"s{seed}")])
        assert rc == 0
    return d


def _main(argv):
    from fjedr.cli import main

    return main(argv)


def _table(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], float)


def _write(path, header, data):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(data.tolist())
    return path


def test_excite_writes_the_voltages_the_experiment_and_the_log(logs):
    header, data = _table(logs / "s1" / "excitation.csv")
    assert header == ["time", "u[1]"] and data.shape == (6001, 2)
    assert math.isclose(np.max(np.abs(data[:, 1])), 3.0)
    meta = json.loads((logs / "s1" / "experiment.json").read_text())
    assert meta["experiment"]["signal"] == "multisine" and meta["nominal_run"]["max_abs_theta"][0] < 1.2
    header, data = _table(logs / "s1" / "log.csv")
    assert header == ["time", "u[1]", "theta[1]", "theta_m[1]"]
    k = data[:, 2] / 1.45e-3
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)          # the sensors' quantum is in the log


def test_excite_beyond_a_limit_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "x"
    rc, _, err = run_cli(["excite", "--amplitude", "11", "--band", "0.1,0.5", "--theta-max", "0.3",
                          "--out", str(out)], capsys)
    assert_one_line_error(rc, err, "theta-max")
    assert not (out / "excitation.csv").exists()


def _as_daq_log(src, dst):
    """The log with a DAQ's own column names and the angles in degrees."""
    _, data = _table(src)
    data[:, 2:] = np.degrees(data[:, 2:])
    return _write(dst, ["t", "volts", "arm_deg", "motor_deg"], data)


def test_the_walk_identify_then_every_command_takes_the_plant(logs, tmp_path, capsys):
    """identify (renamed columns in degrees) -> plant file; simulate and analyze take it; it is within 2 %."""
    renamed, renamed2 = (_as_daq_log(logs / f"s{s}" / "log.csv", tmp_path / f"daq{s}.csv") for s in (1, 2))
    np.testing.assert_allclose(read_log(renamed, 1, {"time": "t", "u[1]": "volts", "theta[1]": "arm_deg",
                                                     "theta_m[1]": "motor_deg"}, "deg").theta,
                               read_log(logs / "s1" / "log.csv", 1).theta, rtol=1e-12)
    plant_file = tmp_path / "my_rig.toml"
    rc, out, err = run_cli(["identify", str(renamed), "--kind", "single_link", "--out", str(plant_file),
                            "--columns", "time=t,u[1]=volts,theta[1]=arm_deg,theta_m[1]=motor_deg", "--units", "deg",
                            "--validate", str(renamed2)], capsys)
    assert rc == 0, err
    assert "not identifiable" in out and "fit %" in out
    ident, truth = load_plant(plant_file), load_plant(logs / "rig.toml")
    st = structure_of(truth)
    assert np.all(np.abs(st.combinations(ident) / st.combinations(truth) - 1) < 0.02)
    report = json.loads((tmp_path / "my_rig_identification" / "identification.json").read_text())
    assert min(report["validation"]["fit_percent"]) >= 95.0
    assert set(report["combinations"]) == set(st.names)
    for v in report["combinations"].values():
        assert v["ci95"][0] < v["value"] < v["ci95"][1]
    assert "<img" in (tmp_path / "my_rig_identification" / "report.html").read_text()
    rc, out, err = run_cli(["simulate", "--plant", str(plant_file), "--controller", "models/single_link_rig.fat.toml",
                            "--stop-time", "2", "--out", str(tmp_path / "sim")], capsys)
    assert rc == 0, err
    rc, out, err = run_cli(["analyze", "--plant", str(plant_file), "--controller", "models/single_link_rig.fat.toml",
                            "--stop-time", "2", "--points", "2", "--out", str(tmp_path / "an")], capsys)
    assert rc == 0, err


# --------------------------------------------------------------------------- bad logs: one line, exit 2
def _bad(tmp_path, logs, edit):
    header, data = _table(logs / "s1" / "log.csv")
    header, data = edit(list(header), data.copy())
    return _write(tmp_path / "bad.csv", header, data)


BAD = {
    "missing column": (lambda h, d: (h[:3], d[:, :3]), ("column theta_m[1]", "missing")),
    "non-uniform time": (lambda h, d: (h, np.vstack((d[:100], d[101:]))), ("non-uniform sampling",)),
    "NaN": (lambda h, d: (h, np.where(np.arange(d.shape[0])[:, None] == 7, np.nan, d)), ("row 9", "finite")),
    "too short": (lambda h, d: (h, d[:100]), ("too short",)),
    "saturated": (lambda h, d: (h, np.column_stack((d[:, 0], np.clip(10 * d[:, 1], -12, 12), d[:, 2:]))),
                  ("saturated log",)),
    "unexcited": (lambda h, d: (h, np.column_stack((d[:, 0], 0 * d[:, 1], d[:, 2:]))), ("unexcited log",)),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_logs_get_one_line_and_exit_2(case, logs, tmp_path, capsys):
    edit, words = BAD[case]
    bad = _bad(tmp_path, logs, edit)
    rc, _, err = run_cli(["identify", str(bad), "--kind", "single_link", "--out", str(tmp_path / "p.toml")], capsys)
    assert_one_line_error(rc, err, *words)
    assert not (tmp_path / "p.toml").exists()


def test_urdf_kind_and_bad_options_are_refused(logs, tmp_path, capsys):
    log = str(logs / "s1" / "log.csv")
    rc, _, err = run_cli(["identify", log, "--kind", "urdf", "--out", str(tmp_path / "p.toml")], capsys)
    assert_one_line_error(rc, err, "URDF arms is not implemented")
    rc, _, err = run_cli(["identify", log, "--kind", "single_link", "--out", str(tmp_path / "p.toml"),
                          "--fix", "Rb=2"], capsys)
    assert_one_line_error(rc, err, "--fix")
    rc, _, err = run_cli(["identify", log, "--kind", "single_link", "--out", str(tmp_path / "p.toml"),
                          "--columns", "theta[1]"], capsys)
    assert_one_line_error(rc, err, "OURS=THEIRS")


@pytest.mark.slow
def test_a_preset_tuned_on_the_identified_plant_meets_the_bounds_on_the_true_plant(logs, tmp_path, capsys):
    """identify -> tune --plant my_rig.toml (from the nominal rig's preset) -> the true plant, in process."""
    from fjedr.core.acceptance import violations
    from fjedr.core.presets import make_controller
    from fjedr.sim.loop import simulate

    plant_file, preset = tmp_path / "my_rig.toml", tmp_path / "my_rig.fat.toml"
    rc, _, err = run_cli(["identify", str(logs / "s1" / "log.csv"), "--kind", "single_link", "--out",
                          str(plant_file)], capsys)
    assert rc == 0, err
    rc, out, err = run_cli(["tune", "--plant", str(plant_file), "--start", "models/single_link_rig.fat.toml",
                            "--max-evals", "8", "--robust", "2", "--analyze-points", "0", "--out", str(preset)], capsys)
    assert rc == 0, err
    truth = load_plant(logs / "rig.toml")
    ctrl, _, _ = make_controller(str(preset), truth, 0.01)
    s = simulate(truth, ctrl, stop_time=20.0, ts=0.01).summary
    assert violations(s) == [], s


@pytest.mark.slow
def test_the_foreign_c_plant_fmu_identified_from_its_log_tuned_and_cosimulated(fmu_dir, tmp_path, capsys):  # noqa: F811
    """excite --run-fmu on the C rig of the tests -> identify -> tune -> controller FMU + C rig FMU within the bounds."""
    import sys

    from fjedr.core.acceptance import violations
    from fjedr.fmi.cosim import cosim
    from fjedr.core.params import MODELS_DIR
    from fjedr.core.presets import make_controller
    from fjedr.fmi.ssp import fmu_parameter_values

    sys.path.insert(0, str(Path(__file__).parents[1]))
    from foreign.build import build_c_rig

    c_fmu, c_map = build_c_rig(tmp_path / "c"), MODELS_DIR / "maps" / "c_rig.toml"
    rc, _, err = run_cli(["excite", "--kind", "single_link", "--run-fmu", str(c_fmu), "--map", str(c_map),
                          "--out", str(tmp_path / "ex")], capsys)
    assert rc == 0, err
    plant_file, preset = tmp_path / "c_rig.toml", tmp_path / "c_rig.fat.toml"
    rc, out, err = run_cli(["identify", str(tmp_path / "ex" / "log.csv"), "--kind", "single_link", "--out",
                            str(plant_file)], capsys)
    assert rc == 0, err
    # the C rig's own parameters are those of single_link_rig (tests/foreign/c_rig/c_rig.c, DEFAULTS)
    st = structure_of(load_plant("single_link_rig"))
    assert np.all(np.abs(st.combinations(load_plant(plant_file)) / st.combinations(load_plant("single_link_rig"))
                         - 1) < 0.02)
    rc, _, err = run_cli(["tune", "--plant", str(plant_file), "--start", "models/single_link_rig.fat.toml",
                          "--max-evals", "8", "--robust", "2", "--analyze-points", "0", "--out", str(preset)], capsys)
    assert rc == 0, err
    ctrl, _, _ = make_controller(str(preset), load_plant(plant_file), 0.01)
    res = cosim(fmu_dir / "fjedr_controller_n1.fmu", c_fmu, stop_time=20.0, step=0.01, port_map=c_map,
                parameters={"controller": {"Ts": 0.01, **fmu_parameter_values(ctrl.params)}})
    assert violations(res.summary) == [], res.summary
