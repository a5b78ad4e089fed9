"""Acceptance: a real `dask scheduler` and two `dask worker` processes on localhost.

The campaign runs there; a worker killed mid-run and an interrupted client (SIGINT) followed by
the same command give the complete result set, each row once; the rows equal those of one
worker and of the per-run engine.
"""
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fjedr.campaign import run_campaign
from fjedr.campaign.study_file import study_from_table

BIN = Path(sys.executable).parent
STUDY = """name = "cluster"
seed = 11
samples = {samples}
controllers = ["fat", "baseline"]
[plant]
model = "single_link_rig"
[run]
stop_time = {stop}
relax = 10.0
engine = "{engine}"
[[uncertain]]
quantity = ["joint.K", "joint.J", "joint.Ra"]
rel = 0.2
"""


def _wait(pred, timeout, what):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _count(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(db, timeout=5) as con:
            return con.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:   # table not created yet
        return 0


def _rows(db: Path):
    with sqlite3.connect(db, timeout=5) as con:
        return con.execute("SELECT sample, controller, status, reason, rms_error, max_abs_error, "
                           "saturation_fraction_after_2s, max_abs_u FROM runs ORDER BY sample, controller").fetchall()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """`dask scheduler` + two single-threaded `dask worker` processes (no nanny: a killed worker stays dead)."""
    tmp = tmp_path_factory.mktemp("dask")
    sched_file = tmp / "scheduler.json"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--scheduler-file", str(sched_file), "--port", "0",
                               "--no-dashboard", "--host", "127.0.0.1"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp)]
    try:
        _wait(sched_file.exists, 60, "the scheduler file")
        _wait(lambda: "address" in sched_file.read_text(), 10, "the scheduler address")
        address = json.loads(sched_file.read_text())["address"]
        for i in range(2):
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", "--scheduler-file", str(sched_file), "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--local-directory", str(tmp / f"w{i}"), "--name", f"w{i}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp))
        from dask.distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=120)
        yield {"address": address, "workers": procs[1:]}
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:  # a worker whose scheduler went first can wait 20 s and more to reconnect: not kept waiting
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _campaign(study_file: Path, out: Path, address: str):
    return subprocess.Popen([str(BIN / "fjedr"), "campaign", str(study_file), "--scheduler", address, "--out", str(out),
                             "--no-progress", "--no-figures"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _running_campaign(tmp_path: Path, address: str, samples: int, stop: float, rows: int):
    """(study file, results store, client process) once ``rows`` rows are stored and the client still runs."""
    study_file = tmp_path / "study.toml"
    study_file.write_text(STUDY.format(samples=samples, stop=stop, engine="perrun"))
    db = tmp_path / "out" / "results.sqlite"
    proc = _campaign(study_file, tmp_path / "out", address)
    _wait(lambda: _count(db) >= rows or proc.poll() is not None, 180, "the first stored rows")
    assert proc.poll() is None, "the campaign ended before the test could act on it"
    return study_file, db, proc


def test_interrupted_client_then_the_same_command_completes_each_row_once(cluster, tmp_path):
    study_file, db, proc = _running_campaign(tmp_path, cluster["address"], samples=7, stop=3.0, rows=3)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "run the same command again" in stderr and "Traceback" not in stderr, stderr
    kept = _count(db)
    assert 3 <= kept < 16
    again = _campaign(study_file, tmp_path / "out", cluster["address"])
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode in (0, 1), stderr
    assert f"{kept} already stored" in stdout and f"computing {16 - kept} with" in stdout
    rows = _rows(db)
    assert len(rows) == 16 and len({(r[0], r[1]) for r in rows}) == 16
    assert {r[2] for r in rows} <= {"ok", "violation"}
    cluster["two_workers"] = (study_file, rows)


def test_a_worker_killed_mid_run_loses_nothing(cluster, tmp_path):
    study_file, db, proc = _running_campaign(tmp_path, cluster["address"], samples=5, stop=5.0, rows=2)
    victim = cluster["workers"][1]
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait(timeout=30)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode in (0, 1), stderr
    rows = _rows(db)
    assert len(rows) == 12 and len({(r[0], r[1]) for r in rows}) == 12
    assert {r[2] for r in rows} <= {"ok", "violation"}, [r for r in rows if r[2] not in ("ok", "violation")]
    # the surviving worker's rows equal the in-process loop's
    from fjedr.campaign.runs import run_chunk

    study = study_from_table(_toml(study_file), file=study_file)
    ref = run_chunk(study, [(s, c) for s in study.samples()[:2] for c in ("baseline", "fat")], "perrun")
    for r, a in zip(ref, rows[:4]):
        assert (r["sample"], r["controller"], r["status"]) == a[:3]
        assert max(r["summary"]["rms_error"]) == pytest.approx(a[4], rel=1e-12)


def test_the_same_rows_with_one_worker_and_the_batched_engine(cluster, tmp_path):
    """Runs after the kill: the cluster has one worker left."""
    if "two_workers" not in cluster:
        pytest.skip("needs the rows of the two-worker run above")
    from dask.distributed import Client

    with Client(cluster["address"], timeout="30s") as c:
        assert len(c.scheduler_info()["workers"]) == 1
    study_file, two = cluster["two_workers"]
    table = _toml(study_file)
    study = study_from_table({**table, "run": {**table["run"], "engine": "batch"}}, file=study_file)
    one = run_campaign(study, tmp_path / "one", scheduler=cluster["address"], progress=False)
    assert one.computed == 16
    for a, b in zip(two, _rows(tmp_path / "one" / "results.sqlite")):
        assert a[:4] == b[:4]
        assert a[4:] == pytest.approx(b[4:], rel=1e-12, abs=1e-15)


def _toml(path: Path) -> dict:
    from fjedr.core.params import load_toml

    return load_toml(path)
