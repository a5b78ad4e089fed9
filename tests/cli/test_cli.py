"""The fjedr command line: defaults, outputs, and one-line errors with exit code 2."""
import csv
import json
import subprocess
import sys

import pytest

from fjedr.cli import main

BAD_JOINT = """name = "bad"
n = 1
[rigid]
kind = "single_link"
m = 0.3
lc = 0.1
I = 1e-3
[joint]
K = [-2.0]
J = [2e-3]
B = [0.0]
r = [1.0]
Km = [0.2]
Kb = [0.2]
La = [1e-3]
Ra = [2.0]
u_max = [12.0]
"""


def test_simulate_defaults_write_csv_and_summary(tmp_path, capsys):
    assert main(["simulate", "--stop-time", "2", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "result.csv") as fh:
        header = next(csv.reader(fh))
        rows = list(csv.reader(fh))
    assert header[0] == "time"
    for col in ("theta[1]", "dtheta[1]", "theta_m[1]", "i_a[1]", "u[1]", "theta_d[1]"):
        assert col in header
    assert len(rows) == 201 and float(rows[-1][0]) == pytest.approx(2.0)
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("plant", "controller", "ts", "stop_time", "rms_error", "max_abs_error", "max_abs_u",
                "saturation_fraction"):
        assert key in s
    assert s["plant"] == "single_link_rig" and s["controller"] == "fat" and s["ts"] == 0.01
    assert len(s["rms_error"]) == 1 and s["max_abs_u"][0] <= 12.0
    assert "rms" in capsys.readouterr().out


def test_bad_plant_file_is_one_line_on_stderr_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD_JOINT)
    assert main(["simulate", "--plant", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(bad) in err and "joint.K" in err and "-2.0" in err and "> 0" in err
    assert not (tmp_path / "o").exists()


def test_unknown_plant_and_controller_names_exit_2(tmp_path, capsys):
    assert main(["simulate", "--plant", "no_such_plant", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    # the shipped plants are listed, not the controller presets beside them in models/
    assert "no_such_plant" in err and "(shipped: arm3, quanser_rotflex, single_link_rig, two_link_planar)" in err
    assert main(["simulate", "--controller", "no_such_controller", "--out", str(tmp_path)]) == 2
    assert "--controller" in capsys.readouterr().err


def test_console_entry_prints_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD_JOINT.replace("K = [-2.0]", "K = [2.0]").replace("Ra = [2.0]", "Ra = [nan]"))
    p = subprocess.run([sys.executable, "-m", "fjedr.cli", "simulate", "--plant", str(bad)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and "joint.Ra" in p.stderr and "nan" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--ts", "-1"], "positive"),
    (["reproduce", "--stop-time", "nan"], "positive"),
    (["reproduce", "--points", "-3"], "integer >= 0"),
    (["cosim", "--step", "0"], "positive"),
    (["analyze", "--points", "1"], "integer >= 2"),
    (["campaign", "--workers", "0"], "integer >= 1"),
    (["campaign", "--rel", "ten"], "not a number"),
])
def test_bad_numbers_on_the_command_line_are_usage_errors(capsys, argv, words):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert words in capsys.readouterr().err


def test_reproduce_runs_both_presets_through_the_fmus(tmp_path, capsys):
    # A short reproduction: FMUs built into OUT/fmu, co-simulated, checked against the
    # in-process loop, figures and an analysis report per preset.
    assert main(["reproduce", "--stop-time", "2", "--points", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert {p.name for p in (tmp_path / "fmu").glob("*.fmu")} == {"fjedr_controller_n1.fmu",
                                                                   "fjedr_plant_single_link_rig.fmu"}
    for label in ("tuned", "paper"):
        s = json.loads((tmp_path / label / "summary.json").read_text())
        assert s["engine"] == "fmu" and s["controller"] == label and s["samples"] == 201
        assert s["max_abs_theta_difference_vs_inprocess"] <= 1e-9
        assert (tmp_path / label / "analysis" / "report.html").exists()
        a = json.loads((tmp_path / label / "analysis" / "analysis.json").read_text())
        assert a["verdict"] in out and s["analysis_verdict"] == a["verdict"]
        for fig in ("fig4_tracking", "fig5_S", "fig6_voltage", "fig7_D_hat", "fig8_C_hat", "fig9_g_hat",
                    "fig10_eta_hat"):
            assert (tmp_path / "figures" / f"{label}_{fig}.png").stat().st_size > 1000
    assert "tuned" in out and "paper" in out and "max |theta difference|" in out


def test_reproduce_prints_the_plants_reference_and_every_joint(tmp_path, capsys):
    assert main(["reproduce", "--plant", "two_link_planar", "--engine", "inprocess", "--stop-time", "1",
                 "--points", "0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "theta_d[1] = 0.8 - 0.4 sin(2 pi 0.2 t), theta_d[2] = 0.6 - 0.4 sin(2 pi 0.2 t)" in out
    assert "1 - 0.5 sin" not in out
    table = out[out.index("run      joint"):].splitlines()[1:]
    assert [r.split()[:2] for r in table] == [["tuned", "1"], ["tuned", "2"], ["paper", "1"], ["paper", "2"]]
    s = json.loads((tmp_path / "tuned" / "summary.json").read_text())
    assert f"{s['rms_error'][1]:.4f}" in table[1]


def test_reproduce_engine_fmu_refuses_a_plant_file_with_exit_2(tmp_path, capsys):
    from fjedr.core.params import MODELS_DIR

    plant = tmp_path / "my_rig.toml"
    plant.write_text((MODELS_DIR / "single_link_rig.toml").read_text().replace('name = "single_link_rig"',
                                                                             'name = "my_rig"'))
    assert main(["reproduce", "--plant", str(plant), "--stop-time", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fjedr: error:") and "--engine inprocess" in err and len(err.splitlines()) == 1


def test_build_fmu_then_cosim_from_the_command_line(tmp_path, capsys):
    fmu_dir = tmp_path / "fmu"
    assert main(["build-fmu", "--out", str(fmu_dir)]) == 0
    assert (fmu_dir / "fjedr_controller_n1.fmu").exists() and (fmu_dir / "fjedr_plant_arm3.fmu").exists()
    assert {p.name for p in fmu_dir.glob("*.ssp")} == {f"fjedr_loop_{m}.ssp" for m in
                                                      ("single_link_rig", "quanser_rotflex", "two_link_planar", "arm3")}
    assert main(["cosim", "--controller", str(fmu_dir / "fjedr_controller_n1.fmu"), "--plant",
                 str(fmu_dir / "fjedr_plant_single_link_rig.fmu"), "--stop-time", "1", "--out",
                 str(tmp_path / "run")]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["samples"] == 101 and s["plant"] == "single_link_rig"


def test_analyze_from_the_command_line(tmp_path, capsys):
    assert main(["analyze", "--controller", "baseline", "--stop-time", "2", "--points", "3",
                 "--out", str(tmp_path)]) == 0
    a = json.loads((tmp_path / "analysis.json").read_text())
    assert a["verdict"] in capsys.readouterr().out and (tmp_path / "report.html").exists()


def _defaults(command: str) -> dict:
    from fjedr.cli import build_parser

    ap = build_parser()
    sub = next(a for a in ap._actions if a.dest == "command")
    return {a.dest: a.default for a in sub.choices[command]._actions}


def test_every_command_with_a_controller_defaults_to_fat():
    from fjedr.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    with_ctrl = [c for c in sub.choices if "controller" in _defaults(c) and c != "cosim"]   # cosim takes an FMU
    assert {"simulate", "analyze", "campaign"} <= set(with_ctrl)
    assert {c: _defaults(c)["controller"] for c in with_ctrl} == {c: "fat" for c in with_ctrl}
    assert "default: fat" in " ".join(sub.choices["simulate"].format_help().split())


def test_version(capsys):
    from fjedr import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"fjedr {__version__}"


@pytest.mark.parametrize("where", ["before", "after"])
def test_quiet_keeps_results_and_drops_progress(tmp_path, capsys, where):
    argv = ["reproduce", "--engine", "inprocess", "--points", "2", "--stop-time", "1", "--out", str(tmp_path)]
    assert main(["-q"] + argv if where == "before" else argv + ["-q"]) == 0
    out, err = capsys.readouterr()
    assert "Reproducing" not in out and "linearising" not in out and err == ""
    assert "tuned" in out and "rms|e|" in out              # the results table stays


def test_verbose_adds_the_analysis_progress(tmp_path, capsys):
    argv = ["reproduce", "--engine", "inprocess", "--points", "2", "--stop-time", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    normal = capsys.readouterr()
    assert main(["-v"] + argv) == 0
    verbose = capsys.readouterr()
    assert "Reproducing" in normal.out and "linearised 2 points" not in normal.err
    assert "linearised 2 points" in verbose.err


def test_quiet_and_verbose_together_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "-q", "-v"])
    assert exc.value.code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv", [
    ["simulate", "--ts", "0.013", "--stop-time", "1"],
    ["reproduce", "--ts", "0.013", "--stop-time", "1", "--engine", "inprocess"],
    ["analyze", "--ts", "0.013", "--stop-time", "1"],
    ["campaign", "--ts", "0.013", "--stop-time", "1"],
    ["cosim", "--step", "0.013", "--stop-time", "1"],
])
def test_ts_that_does_not_divide_stop_time_is_refused_before_any_work(argv, tmp_path, capsys):
    assert main(argv + ["--out", str(tmp_path / "o")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1
    assert "whole number" in err and "0.013" in err and argv[0] in err
    assert not (tmp_path / "o").exists()
