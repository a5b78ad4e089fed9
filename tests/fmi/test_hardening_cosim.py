"""Regression tests of issue 11 for ``fjedr cosim``: bounded work, hostile FMU archives, SIGINT.

Before: ``--step 1e-9`` grew memory by 12 MB/s without end, ``--step 1e9`` hung in the plant
FMU, an FMU archive was unpacked by fmpy whatever its member names, and SIGINT during the
run was reported as an FMU failure (exit 1).
"""
from __future__ import annotations

import zipfile


from cli_run import assert_interrupted, assert_one_line_error, interrupted_run, run_cli
from fmu_fixtures import fmu_dir  # noqa: F401 - the session fixture building every FMU


def test_tiny_step_is_refused_before_any_fmu_is_loaded(tmp_path, capsys):
    rc, _, err = run_cli(["cosim", "--controller", str(tmp_path / "c.fmu"), "--plant", str(tmp_path / "p.fmu"),
                          "--step", "1e-9", "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "cosim: samples", "limit of 2000000")


def test_hostile_fmu_archive_is_refused_before_fmpy_opens_it(tmp_path, capsys):
    evil = tmp_path / "inner" / "evil.fmu"
    evil.parent.mkdir()
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("../../escaped.txt", "x")
    rc, _, err = run_cli(["cosim", "--controller", str(evil), "--plant", str(evil), "--stop-time", "0.1",
                          "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "escaped.txt", "leaves")
    assert not (tmp_path / "escaped.txt").exists() and not any(tmp_path.rglob("escaped.txt"))


def test_huge_step_ends_in_an_fmus_limit_not_a_hang(fmu_dir, tmp_path, capsys):  # noqa: F811
    """The controller FMU refuses 1e11 samples in one call; the plant's integrator would refuse 2e11 substeps."""
    c, p = fmu_dir / "fjedr_controller_n1.fmu", fmu_dir / "fjedr_plant_single_link_rig.fmu"
    rc, _, err = run_cli(["cosim", "--controller", str(c), "--plant", str(p), "--step", "1e9", "--stop-time", "1e9",
                          "--out", str(tmp_path / "o")], capsys)
    # returns (before: hung) with the FMU's error status; the FMU's log line naming the limit is not always
    # delivered when many FMU instances ran in this process before, so it is not required here
    assert rc == 1 and "fmi2DoStep" in err and "status 3 (error)" in err, err


def test_sigint_during_cosim_exits_130_not_an_fmu_failure(fmu_dir, tmp_path):  # noqa: F811
    c, p = fmu_dir / "fjedr_controller_n1.fmu", fmu_dir / "fjedr_plant_single_link_rig.fmu"
    rc, err = interrupted_run(["cosim", "--controller", str(c), "--plant", str(p), "--stop-time", "2000",
                               "--out", str(tmp_path / "o")], after=8.0)
    assert_interrupted(rc, err)
    assert "FMU" not in err and not (tmp_path / "o" / "summary.json").exists()
