"""Shared helper of the hardening tests: run ``fjedr`` in this process and check its one-line errors."""
from __future__ import annotations

from pathlib import Path

from fjedr.cli import main


def run_cli(argv, capsys):
    """(exit code, stdout, stderr) of ``fjedr argv`` run in this process (argparse exits included)."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *words, code: int = 2):
    """Exit ``code`` (2: bad input, 1: the run failed), stderr one line ``fjedr: error: ...`` with every one of ``words``."""
    assert rc == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fjedr: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])


def interrupted_run(argv, after: float, timeout: float = 180.0, again: float = 15.0):
    """Run ``python -m fjedr.cli argv`` in a subprocess, send SIGINT after ``after`` s; (exit code, stderr).

    If the process is still running ``again`` s after the signal, SIGINT is sent once more (and
    so on): in a CI run on a heavily loaded machine three such runs never ended, the one signal
    having gone astray somewhere in the start-up; a Ctrl-C that a user repeats.  The assertions
    on the exit code and the one line on stderr are the same either way.
    """
    import signal
    import subprocess
    import sys

    # SIGINT back to its default in the child: a test run started in the background by a non-interactive shell
    # ignores SIGINT, the child would inherit that, and Python installs no KeyboardInterrupt handler then
    proc = subprocess.Popen([sys.executable, "-m", "fjedr.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline, wait = timeout, after
    while True:
        try:
            _, err = proc.communicate(timeout=wait)
            return proc.returncode, err
        except subprocess.TimeoutExpired:
            deadline -= wait
            if deadline <= 0:
                proc.kill()
                proc.communicate()
                raise
            proc.send_signal(signal.SIGINT)
            wait = min(again, deadline)


def assert_interrupted(rc, err):
    """Exit 130 and the single line ``fjedr: interrupted ...`` on stderr."""
    assert rc == 130, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("fjedr: interrupted"), err


def plant_variant(tmp_path, stem, edit, name="variant.toml") -> Path:
    """models/<stem>.toml with ``edit(text)`` applied, written to tmp_path (URDFs copied along)."""
    from fjedr.core.params import MODELS_DIR

    text = (MODELS_DIR / f"{stem}.toml").read_text()
    for urdf in MODELS_DIR.glob("*.urdf"):
        (tmp_path / urdf.name).write_bytes(urdf.read_bytes())
    p = tmp_path / name
    p.write_text(edit(text))
    return p
