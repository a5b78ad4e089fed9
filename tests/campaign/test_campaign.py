"""Campaigns on a real dask.distributed LocalCluster: results store, resume, statuses, outputs, exit codes."""
import json
import sqlite3

import pytest

from fjedr.campaign import run_campaign, write_outputs
from fjedr.core.acceptance import BOUNDS, violations
from fjedr.campaign.execute import Progress, plan_chunks, resolve_engine
from fjedr.campaign.runs import run_chunk
from fjedr.campaign.store import ResultStore
from fjedr.cli import main
from fjedr.core.params import ParamError
from fjedr.campaign.study_file import study_from_table

MEASURED = 'velocity = "measured"\nK_D = 0.459\nKb_hat = 0.26\nalpha = 4.7\nLambda = 10.3\n'


def small_study(tmp_path, **extra):
    (tmp_path / "measured.toml").write_text(MEASURED)
    t = {"name": "small", "seed": 4, "samples": 3, "plant": {"model": "single_link_rig"},
         "controllers": {"fat": "fat", "baseline": "baseline", "measured": "measured.toml"},
         "run": {"stop_time": 2.0, "relax": 10.0},
         "uncertain": [{"quantity": ["joint.K", "joint.J"], "rel": 0.2}]}
    t.update(extra)
    return study_from_table(t, file=tmp_path / "small.toml")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """The product's own LocalCluster (fjedr.campaign.execute.campaign_client): 2 workers, private scratch folder."""
    from fjedr.campaign.execute import campaign_client

    parent = tmp_path_factory.mktemp("cluster")
    client, local, scratch = campaign_client(None, 2, parent)
    yield client, parent, scratch
    client.close()
    local.close()


@pytest.fixture(scope="module")
def client(cluster):
    return cluster[0]


@pytest.fixture(scope="module")
def first_run(client, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("campaign")
    study = small_study(tmp)
    return tmp, study, run_campaign(study, tmp / "out", client=client, progress=False)


def test_campaign_stores_every_row_once_and_resumes(client, first_run):
    tmp_path, study, first = first_run
    out = tmp_path / "out"
    assert first.total == 12 and first.computed == 12 and not first.interrupted
    rows = first.rows
    assert [(r["sample"], r["controller"]) for r in rows] == sorted((s, c) for s in range(4)
                                                                   for c in ("baseline", "fat", "measured"))
    by = {(r["sample_name"], r["controller"]): r for r in rows}
    failed = by[("nominal", "measured")]
    assert failed["status"] == "failed" and "needs a measured link velocity" in failed["reason"]
    assert by[("nominal", "fat")]["status"] == "ok" and by[("nominal", "fat")]["summary"]["samples"] == 201
    assert by[("mc_4", "fat")]["sampled"]["joint.K"] != 1.0
    # the same call again computes nothing; an extended Monte-Carlo study computes only the new samples
    again = run_campaign(study, out, client=client, progress=False)
    assert again.computed == 0 and again.stored_before == 12 and again.rows == rows
    more = run_campaign(small_study(tmp_path, samples=4), out, client=client, progress=False)
    assert more.computed == 3 and len(more.rows) == 15 and more.rows[:12] == rows
    # another study in the same folder is refused, not mixed
    with pytest.raises(ParamError, match="another study"):
        run_campaign(small_study(tmp_path, seed=5), out, client=client, progress=False)


def test_rows_are_the_same_with_the_batched_and_per_run_engines(tmp_path):
    study = small_study(tmp_path)
    jobs = [(s, c) for s in study.samples() for c, _ in study.controllers]
    batched, per_run = run_chunk(study, jobs, "batch"), run_chunk(study, jobs, "perrun")
    assert [r["engine"] for r in batched] == ["batch", "batch", "perrun"] * 4   # measured: not batchable
    for a, b in zip(batched, per_run):
        assert (a["status"], a["reason"]) == (b["status"], b["reason"])
        if a["summary"]:
            for key in BOUNDS:
                assert a["summary"][key] == pytest.approx(b["summary"][key], rel=1e-12, abs=1e-15)


def test_violations_failures_and_timeouts_are_marked(tmp_path):
    study = small_study(tmp_path, run={"stop_time": 2.0, "relax": 1.0})
    recs = run_chunk(study, [(study.samples()[0], "baseline")], "perrun")
    assert recs[0]["status"] == "violation" and "rms_error" in recs[0]["reason"]
    assert recs[0]["reason"] == "; ".join(violations(recs[0]["summary"], 1.0))
    # a loop that runs away (fjedr.core.plant.RunawayError) is a violation, the same from both engines
    wild = small_study(tmp_path, samples=0, uncertain=[],
                       case=[{"name": "wild", "set": {"disturbance.kind": "constant", "disturbance.amplitude": 1e4}}])
    job = [(wild.samples()[1], "fat")]
    batched, per_run = run_chunk(wild, job, "batch")[0], run_chunk(wild, job, "perrun")[0]
    assert batched["status"] == per_run["status"] == "violation" and "run stopped at t =" in per_run["reason"]
    assert batched["reason"] == per_run["reason"]
    slow = small_study(tmp_path, run={"stop_time": 20.0, "timeout": 0.05})
    for engine in ("perrun", "batch"):
        rec = run_chunk(slow, [(slow.samples()[0], "fat")], engine)[0]
        assert rec["status"] == "timeout" and "timeout" in rec["reason"].lower() + "deadline", rec


def test_outputs_summary_figures_html(first_run, tmp_path):
    _, study, outcome = first_run
    summary = write_outputs(study, outcome.rows, tmp_path / "o")
    data = json.loads((tmp_path / "o" / "summary.json").read_text())   # valid JSON (no NaN/Infinity)
    assert data == json.loads(json.dumps(summary))
    fat = data["per_controller"]["fat"]
    assert fat["runs"] == 4 and fat["ok"] + fat["violation"] == 4 and fat["failures"] == 0
    rms = sorted(r["rms_error"] for r in outcome.rows if r["controller"] == "fat")
    assert fat["rms_error"]["worst"] == rms[-1] and fat["rms_error"]["median"] == pytest.approx(sum(rms[1:3]) / 2)
    assert data["per_controller"]["measured"]["failed"] == 4 and data["per_controller"]["measured"]["rms_error"] is None
    assert {d for d, _ in data["influence_spearman_abs_rho_vs_rms_error"]} == {"joint.K", "joint.J"}
    for f in ("campaign.csv", "index.html", "figures/ecdf_rms_error.png", "figures/ecdf_saturation.png"):
        assert (tmp_path / "o" / f).stat().st_size > 0
    assert "fat" in (tmp_path / "o" / "index.html").read_text()


def test_store_keeps_one_row_per_key_and_retries_lost(tmp_path):
    store = ResultStore(tmp_path / "r.sqlite", "abc", "s")
    rec = {"sample": 1, "sample_name": "x", "controller": "fat", "sampled": {"a": 1.0}, "status": "lost",
           "reason": "task lost"}
    assert store.add(rec) and store.done() == set()
    ok = {**rec, "status": "ok", "reason": "", "summary": {"rms_error": [float("inf")], "max_abs_error": [0.1],
                                                          "saturation_fraction_after_2s": [0.0], "max_abs_u": [1.0]}}
    assert store.add(ok) and not store.add(ok)
    assert store.done() == {(1, "fat")} and len(store.rows()) == 1 and store.rows()[0]["rms_error"] is None
    store.close()
    assert sqlite3.connect(tmp_path / "r.sqlite").execute("SELECT COUNT(*) FROM runs").fetchone() == (1,)


def test_private_dask_scratch_folder_inside_the_output(cluster):
    client, parent, scratch = cluster
    dirs = list(client.run(lambda dask_worker: dask_worker.local_directory).values())
    assert len(dirs) == 2 and scratch.parent == parent and scratch.name.startswith(".dask-scratch-")
    assert all(str(d).startswith(str(scratch)) for d in dirs)


def test_chunks_engines_and_progress_line(tmp_path):
    study = small_study(tmp_path)
    assert resolve_engine(study) == "batch" and resolve_engine(study, "perrun") == "perrun"
    jobs = [(i, c) for i in range(5) for c in ("a", "b")]
    assert plan_chunks(jobs, "perrun", 4) == [[j] for j in jobs]
    for engine in ("batch", "native"):
        assert plan_chunks(jobs, engine, 4) == [[(0, "a"), (1, "a"), (2, "a"), (3, "a")], [(4, "a")],
                                                [(0, "b"), (1, "b"), (2, "b"), (3, "b")], [(4, "b")]]
    bar = Progress(10, 2, enabled=False)
    bar.update([{"status": "ok"}, {"status": "violation"}])
    line = bar.line(bar.t0 + 2.0)
    assert "4/10 runs" in line and "1.00 runs/s" in line and "left 0:06" in line and "violation 1" in line


@pytest.mark.parametrize("argv, text", [
    (["--rel", "2"], "--rel = 2.0: must be < 1"),
    (["--disturbance", "nan"], "--disturbance = nan: must be a finite number"),
    (["--disturbance", "-0.5"], "--disturbance = -0.5: must be >= 0"),
    (["--seed", "-1"], "--seed = -1: must be an integer >= 0"),
    (["robustness", "--rel", "0.1"], "give either a study file or the robustness flags"),
    (["no_such_study"], "no such study file"),
    (["--engine", "fmu", "--samples", "1"], "the fmu engine needs plant.fmu"),
])
def test_bad_campaign_input_is_one_line_and_exit_2(argv, text, tmp_path, capsys):
    assert main(["campaign", *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and text in err
    assert not (tmp_path / "o").exists()


def test_cli_exit_codes_0_all_within_bounds_1_violations(client, tmp_path, capsys):
    run = ["campaign", "--samples", "1", "--stop-time", "2", "--disturbance", "0", "--no-progress", "--no-figures",
           "--scheduler", client.scheduler.address]
    assert main([*run, "--relax", "100", "--out", str(tmp_path / "a")]) == 0
    assert "fat" in capsys.readouterr().out
    assert main([*run, "--relax", "1", "--out", str(tmp_path / "b")]) == 1
    assert "violation" in capsys.readouterr().out


def test_workers_import_this_fjedr_not_a_copy_that_an_fmu_put_on_sys_path(tmp_path):
    """A pythonfmu FMU instantiated in the host puts its resources (with a fjedr copy) first on sys.path."""
    import csv
    import subprocess
    import sys

    copy = tmp_path / "resources" / "fjedr"
    copy.mkdir(parents=True)
    (copy / "__init__.py").write_text('raise ImportError("a copy of fjedr bundled in an FMU\'s resources")\n')
    argv = ["campaign", "--samples", "1", "--stop-time", "0.2", "--disturbance", "0", "--no-figures",
            "--no-progress", "--workers", "1", "--out", str(tmp_path / "out")]
    script = (f"import sys, fjedr.cli; sys.path.insert(0, {str(copy.parent)!r}); "
              f"sys.exit(fjedr.cli.main({argv!r}))")
    # before the fix the worker failed to unpickle every task and the campaign waited for ever
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, 1) and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    rows = list(csv.DictReader(open(tmp_path / "out" / "campaign.csv", newline="")))
    assert len(rows) == 2 and all(r["status"] in ("ok", "violation") for r in rows), rows
