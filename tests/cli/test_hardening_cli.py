"""Regression tests of issue 11: every bad command line or file ends in one line and exit 2.

Each case below ended in a traceback (exit 1), a hang or a silently wrong run before.
They run ``fjedr.cli.main`` in this process (fast) and check the exit code, that stderr is
the single line ``fjedr: error: ...`` naming the culprit, and that nothing was written.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cli_run import assert_interrupted, assert_one_line_error, interrupted_run, plant_variant, run_cli
from fjedr.core.params import MODELS_DIR

SIM = ["simulate", "--stop-time", "0.1"]


def arm3_with_two_joints(text: str) -> str:
    text = text.replace("n = 3", "n = 2")
    return re.sub(r"^(\w+) = \[([^,\]]+), ([^,\]]+), ([^,\]]+)\]", r"\1 = [\2, \3]", text, flags=re.M)


def _bad_plants(tmp: Path) -> dict[str, tuple[str, tuple[str, ...]]]:
    bad_utf8 = tmp / "bad_utf8.toml"
    bad_utf8.write_bytes(b'name = "x"\n\xff\xfe = 1\n')
    deep = tmp / "deep.toml"
    deep.write_text("a = " + "[" * 20000 + "]" * 20000 + "\n")
    return {
        "directory": (str(tmp), ("is a directory",)),
        "empty name": ("", ("empty name",)),
        "invalid UTF-8": (str(bad_utf8), ("not valid UTF-8",)),
        "20000-deep array": (str(deep), ("nested too deeply",)),
        "/dev/zero": ("/dev/zero", ("/dev/zero", "not a regular file")),
        "lc = 0, I = 0": (str(plant_variant(tmp, "single_link_rig", lambda t: re.sub(
            r"^lc = .*$", "lc = 0.0", re.sub(r"^I = .*$", "I = 0.0", t, flags=re.M), flags=re.M), "lc0.toml")),
            ("rigid.I", "I + m lc^2 must be > 0")),
        "K = [1e308]": (str(plant_variant(tmp, "single_link_rig", lambda t: re.sub(
            r"^K = .*$", "K = [1e308]", t, flags=re.M), "k308.toml")), ("joint.K", "overflows")),
        "arm3 with n = 2": (str(plant_variant(tmp, "arm3", arm3_with_two_joints, "arm3n2.toml")),
                            ("n = 2", "has 3 joints")),
        # found by tests/test_fuzz_files.py: OverflowError, LinAlgError, TypeError before
        "lc = 1e155": (str(plant_variant(tmp, "single_link_rig", lambda t: re.sub(
            r"^lc = .*$", "lc = 1e155", t, flags=re.M), "lc155.toml")), ("rigid.I", "finite")),
        "lc = 1.3407807929942597e154": (str(plant_variant(tmp, "single_link_rig", lambda t: re.sub(
            r"^lc = .*$", "lc = 1.3407807929942597e154", t, flags=re.M), "lc154.toml")), ("rigid.I", "finite")),
        "m = 1e308": (str(plant_variant(tmp, "single_link_rig", lambda t: re.sub(
            r"^m = .*$", "m = 1e308", t, flags=re.M), "m308.toml")), ("non-finite coefficients",)),
        "rigid.kind = []": (str(plant_variant(tmp, "single_link_rig", lambda t: re.sub(
            r"^kind = .*$", "kind = []", t, flags=re.M), "kind.toml")), ("rigid.kind = []",)),
    }


BAD_PLANTS = ["directory", "empty name", "invalid UTF-8", "20000-deep array", "/dev/zero", "lc = 0, I = 0",
              "K = [1e308]", "arm3 with n = 2", "lc = 1e155", "lc = 1.3407807929942597e154", "m = 1e308",
              "rigid.kind = []"]


@pytest.mark.parametrize("case", BAD_PLANTS)
def test_bad_plant_file_is_one_line_exit_2(case, tmp_path, capsys, monkeypatch):
    plant, words = _bad_plants(tmp_path)[case]
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(SIM + ["--plant", plant, "--controller", "baseline", "--out", str(tmp_path / "out")], capsys)
    assert_one_line_error(rc, err, *words)
    assert not (tmp_path / "out").exists()


def test_argparse_errors_are_one_line_too(capsys):
    rc, _, err = run_cli(["simulate", "--ts", "-1"], capsys)
    assert_one_line_error(rc, err, "simulate: argument --ts")


@pytest.mark.parametrize("argv, words", [
    (["--stop-time", "0.015"], ("stop_time = 0.015", "whole number")),
    (["--ts", "1e-5", "--stop-time", "20"], ("samples", "limit of 2000000")),
    (["--ts", "1e9", "--stop-time", "1e9"], ("substeps per interval", "limit of 10000")),
])
def test_unbounded_or_inexact_runs_are_refused_before_any_work(argv, words, tmp_path, capsys):
    rc, _, err = run_cli(["simulate", *argv, "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, *words)
    assert not (tmp_path / "o").exists()


def test_out_an_existing_file_or_unwritable_folder(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("keep me")
    rc, _, err = run_cli(SIM + ["--out", str(f)], capsys)
    assert_one_line_error(rc, err, "--out", "not a folder")
    assert f.read_text() == "keep me"
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        rc, _, err = run_cli(SIM + ["--out", str(ro / "sub")], capsys)
        if rc == 0:  # running as root: permissions do not stop it, nothing to test here
            pytest.skip("the file system lets this user write into a read-only folder")
        assert_one_line_error(rc, err, "--out", "not a writable folder")
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("preset, words", [
    ('velocity = "measured"\n', ("velocity = 'measured'", "measured link velocity")),
    ('[reference]\nkind = "external"\n', ("reference.kind = 'external'", "from outside")),
])
def test_controller_inputs_simulate_cannot_provide(preset, words, tmp_path, capsys):
    p = tmp_path / "ctrl.toml"
    p.write_text(preset)
    rc, _, err = run_cli(SIM + ["--controller", str(p), "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, *words)


def test_beta_beyond_the_limit(tmp_path, capsys):
    p = tmp_path / "ctrl.toml"
    p.write_text("beta = 100000000\n")
    rc, _, err = run_cli(SIM + ["--controller", str(p), "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "beta = 100000000", "limit of 1000")


def test_runaway_stops_the_run_with_time_state_and_reason(tmp_path, capsys):
    """A plant whose spring is so stiff against its motor that the sampled loop diverges.

    Before: the run went on to theta ~ 1e100 rad, exited 0 and wrote ``Infinity`` into
    summary.json.  Now it stops at the first implausible state and says where.
    """
    p = plant_variant(tmp_path, "single_link_rig", lambda t: re.sub(r"^u_max = .*$", "u_max = [1e12]", t,
                                                                  flags=re.M))
    rc, _, err = run_cli(["simulate", "--plant", str(p), "--controller", "paper", "--stop-time", "2",
                          "--out", str(tmp_path / "o")], capsys)
    # a runaway is a failed run (fjedr.errors.RunError): exit 1, one line
    assert_one_line_error(rc, err, "run stopped at t =", "plausible bound", "state: theta[1]=", code=1)
    assert not (tmp_path / "o" / "summary.json").exists()


def test_summary_is_strict_json_with_a_flag_for_non_finite_values(tmp_path):
    import numpy as np

    from fjedr.sim.loop import Result, write_result

    res = Result(np.array([0.0, 0.01]), {"theta[1]": np.array([0.0, np.inf])},
                 {"rms_error": [float("nan")], "finite": False})
    write_result(res, tmp_path)
    text = (tmp_path / "summary.json").read_text()
    s = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    assert s["rms_error"] == [None] and s["non_finite_values"] == ["rms_error[0]"]


def test_sigint_during_simulate_exits_130_and_keeps_the_previous_pair(tmp_path):
    """SIGINT while simulate runs: one line, exit 130, the previous result.csv/summary.json untouched."""
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "fjedr.cli", "simulate", "--stop-time", "0.2", "--out", str(out)]
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc, err = interrupted_run(["simulate", "--stop-time", "10000", "--out", str(out)], after=6.0)  # mid-run
    assert_interrupted(rc, err)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
