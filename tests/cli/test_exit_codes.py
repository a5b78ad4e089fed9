"""Every exit code the README documents, produced by a real ``fjedr`` invocation (issue 17).

0 done; 1 the run itself failed (here: ``fjedr reproduce --engine fmu`` with a controller FMU
whose ``do_step`` raises, and a loop that runs away); 2 bad input; 130 SIGINT.  Each failure is
one line on stderr, never a traceback.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

import fjedr.cli.reproduce as reproduce
from cli_run import assert_interrupted, assert_one_line_error, interrupted_run, plant_variant, run_cli
from fjedr.build.fmu_build import build_all
from fjedr.errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, FjedrError, InputError, RunError

README = Path(__file__).resolve().parents[2] / "README.md"


def documented_exit_codes() -> set[int]:
    """The codes of the README's exit-code table (``| 0 | done |`` ...)."""
    text = README.read_text()
    table = text[text.index("| exit code | meaning |"):]
    return {int(m) for m in re.findall(r"^\| (\d+) \|", table.split("\n\n")[0], flags=re.M)}


def test_the_readme_documents_exactly_the_codes_of_fjedr_errors():
    assert documented_exit_codes() == {EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED}
    assert InputError.exit_code == EXIT_USAGE and RunError.exit_code == EXIT_FAILED
    assert issubclass(InputError, FjedrError) and issubclass(RunError, FjedrError)


def test_exit_0_done(tmp_path, capsys):
    rc, out, err = run_cli(["simulate", "--stop-time", "0.1", "--out", str(tmp_path / "o")], capsys)
    assert rc == EXIT_OK and "wrote" in out, err


def test_exit_2_bad_input(tmp_path, capsys):
    rc, _, err = run_cli(["simulate", "--plant", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")],
                         capsys)
    assert_one_line_error(rc, err, "missing.toml", code=EXIT_USAGE)


def test_exit_2_host_only_without_native(tmp_path, capsys):
    rc, _, err = run_cli(["build-fmu", "--host-only", "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "--native", code=EXIT_USAGE)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def _break_controller(fmu: Path) -> None:
    """Rewrite the controller FMU's slave script so that every ``do_step`` raises (a broken FMU)."""
    broken = fmu.with_suffix(".broken")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(broken, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == f"resources/{fmu.stem}.py":
                data += (b"\n\ndef _broken_do_step(self, current_time, step_size):\n"
                         b"    raise RuntimeError('broken on purpose by the test')\n\n"
                         + f"{_class_name(data.decode())}.do_step = _broken_do_step\n".encode())
            dst.writestr(item, data)
    broken.replace(fmu)


def _class_name(script: str) -> str:
    return re.search(r"^class (\w+)\(", script, flags=re.M).group(1)


def test_exit_1_reproduce_with_a_broken_controller_fmu(tmp_path, capsys, monkeypatch):
    """Before: the FMU's failure (CosimError) escaped main() as a traceback."""

    def build_then_break(out, **kw):
        ctrl, plant = build_all(out, **kw)
        _break_controller(Path(ctrl))
        return ctrl, plant

    monkeypatch.setattr(reproduce, "build_all", build_then_break)
    rc, _, err = run_cli(["reproduce", "--engine", "fmu", "--points", "0", "--stop-time", "0.2",
                          "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "fjedr_controller_n1", code=EXIT_FAILED)
    assert "Traceback" not in err


def test_exit_1_a_run_that_fails(tmp_path, capsys):
    """A runaway loop (fjedr.core.plant.RunawayError) is a failed run, not bad input."""
    p = plant_variant(tmp_path, "single_link_rig", lambda t: re.sub(r"^u_max = .*$", "u_max = [1e12]", t,
                                                                  flags=re.M))
    rc, _, err = run_cli(["simulate", "--plant", str(p), "--controller", "paper", "--stop-time", "0.5",
                          "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "run stopped at t =", code=EXIT_FAILED)


@pytest.mark.parametrize("argv", [["simulate", "--stop-time", "10000"]])
def test_exit_130_interrupted(argv, tmp_path):
    rc, err = interrupted_run([*argv, "--out", str(tmp_path / "o")], after=6.0)
    assert rc == EXIT_INTERRUPTED
    assert_interrupted(rc, err)
