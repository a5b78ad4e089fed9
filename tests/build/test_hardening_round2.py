"""Reliability, second round: the port-map round trip, absurd sizes, overflow-sized parameters,
memory of refused steps, faults at start-up and the smaller defects of the second fuzz pass.

Each test here failed before the fix it covers (the figures before/after are in the commit messages).
"""
from __future__ import annotations

import csv
import re
import time

import numpy as np
import pytest
from fmu_fixtures import fmu_dir, loaded, plant_model_names, refused  # noqa: F401
from foreign.build import build_c_rig, build_modelica_rig, build_own_names_rig

from cli_run import assert_one_line_error, run_cli
from fmu_fixtures import native_dir  # noqa: F401
from fjedr.campaign.study_file import load_study
from fjedr.core.limits import MAX_STUDY_SAMPLES
from fjedr.core.params import MODELS_DIR
from fjedr.fmi.cosim import cosim
from fjedr.fmi.portmap import load_port_map, read_description
from fjedr.fmi.ssp import loop_system

FOREIGN = {"modelica": build_modelica_rig, "c": build_c_rig, "own": build_own_names_rig}


@pytest.fixture(scope="module")
def foreign_plants(tmp_path_factory):
    d = tmp_path_factory.mktemp("foreign2")
    return {kind: build(d) for kind, build in FOREIGN.items()}


def read_csv(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _joints(md) -> int:
    return sum(1 for v in md.modelVariables if v.causality == "input" and re.fullmatch(r"u\[\d+\]", v.name)) or 1


# ------------------------------------------------------------------------------ 1. the port-map round trip
@pytest.mark.parametrize("plant", [f"fjedr_plant_{m}" for m in plant_model_names()] + [f"foreign:{k}" for k in FOREIGN])
def test_every_map_template_writes_round_trips_through_cosim(plant, fmu_dir, foreign_plants, tmp_path, capsys):
    path = foreign_plants[plant.split(":")[1]] if plant.startswith("foreign:") else fmu_dir / f"{plant}.fmu"
    rc, text, err = run_cli(["map-template", str(path)], capsys)
    assert rc == 0, err
    (tmp_path / "map.toml").write_text(text)
    pm = load_port_map(tmp_path / "map.toml")
    md = read_description(path)
    n = _joints(md)
    assert len(pm.joints) == n  # a map of every joint of a plant with fjedr's names
    controller = str(fmu_dir / f"fjedr_controller_n{n}.fmu")
    argv = ["cosim", "--controller", controller, "--plant", str(path), "--stop-time", "0.2", "--step", "0.01"]
    rc, _, err = run_cli(argv + ["--map", str(tmp_path / "map.toml"), "--out", str(tmp_path / "mapped")], capsys)
    assert rc == 0 and "Traceback" not in err, err
    mapped = read_csv(tmp_path / "mapped" / "result.csv")
    for i in range(1, n + 1):
        assert np.all(np.isfinite(mapped[f"theta[{i}]"]))
    if plant.startswith("fjedr_plant_") or plant == "foreign:own":  # fjedr's names: the map changes nothing
        mapped = cosim(controller, path, stop_time=0.2, step=0.01, port_map=tmp_path / "map.toml").columns
        own = cosim(controller, path, stop_time=0.2, step=0.01, connections=loop_system(controller, path)).columns
        for i in range(1, n + 1):
            for col in (f"theta[{i}]", f"u[{i}]", f"u_applied[{i}]"):
                assert np.array_equal(mapped[col], own[col]), col


# ------------------------------------------------------------------------------ 2. absurd sample counts
ROBUSTNESS = (MODELS_DIR / "studies" / "robustness.toml").read_text()


def _study_file(tmp_path, text: str) -> str:
    f = tmp_path / "study.toml"
    f.write_text(text)
    return str(f)


GRID = ROBUSTNESS.replace('sampling = "montecarlo"\nsamples = 20', 'sampling = "grid"').replace(
    'rel = 0.2          # factor', 'rel = 0.2\npoints = POINTS   # factor')


@pytest.mark.parametrize("case, words", [
    ("file samples = 1e9", ("study.toml: samples = 1000000000", f"limit of {MAX_STUDY_SAMPLES}")),
    ("--samples 1e9 over a study file", ("--samples = 1000000000", f"limit of {MAX_STUDY_SAMPLES}")),
    ("--samples 1e9", ("--samples = 1000000000", f"limit of {MAX_STUDY_SAMPLES}")),
    ("grid points = 1e9", ("study.toml: uncertain[0].points = 1000000000", f"limit of {MAX_STUDY_SAMPLES}")),
    ("grid of 10 x 10 points", ("samples = 10000000000", "grid", f"limit of {MAX_STUDY_SAMPLES}")),
])
def test_absurd_sample_counts_are_refused_up_front(case, words, tmp_path, capsys):
    out = tmp_path / "out"
    argv = {"file samples = 1e9": lambda: [_study_file(tmp_path, ROBUSTNESS.replace("samples = 20",
                                                                                     "samples = 1000000000"))],
            "--samples 1e9 over a study file": lambda: [_study_file(tmp_path, ROBUSTNESS), "--samples", "1000000000"],
            "--samples 1e9": lambda: ["--samples", "1000000000"],
            "grid points = 1e9": lambda: [_study_file(tmp_path, GRID.replace("POINTS", "1000000000"))],
            "grid of 10 x 10 points": lambda: [_study_file(tmp_path, GRID.replace("POINTS", "10"))]}[case]()
    t0 = time.perf_counter()
    rc, _, err = run_cli(["campaign", *argv, "--out", str(out), "--no-progress"], capsys)
    assert time.perf_counter() - t0 < 10.0
    assert_one_line_error(rc, err, *words)
    assert not out.exists()


def test_the_largest_allowed_sample_count_still_loads(tmp_path):
    study = load_study(_study_file(tmp_path, ROBUSTNESS.replace("samples = 20", f"samples = {MAX_STUDY_SAMPLES}")))
    assert study.samples_count == MAX_STUDY_SAMPLES


# ------------------------------------------------------------------------------ 3. overflow-sized parameters
OVERFLOWS = {  # controller file text -> (key in the message, rule word)
    "omega = 1e308": ("omega = 1e+308", "at most 1e+12"),
    "Lambda = 1e308": ("Lambda = 1e+308", "at most 1e+12"),
    "g_hat0 = 1e308": ("g_hat0 = 1e+308", "at most 1e+12"),
    "sigma_g = 1e308": ("sigma_g = 1e+308", "at most 1e+12"),
    "Q_g = 1e-320": ("Q_g = 1e-320", ">= 1e-12"),
    "tau_eta = 1e308": ("tau_eta = 1e+308", "at most 1e+12"),
    "tau_eta = 0.03\ntau_m = 1e308": ("tau_m = 1e+308", "at most 1e+12"),
    "tau_eta = 0.03\nTm_hat = 1e308": ("Tm_hat = 1e+308", "at most 1e+12"),
    "tau_eta = 0.03\ntau_lead = 1e308": ("tau_lead = 1e+308", "at most 1e+12"),
    "[reference]\nfrequency = 1e308": ("reference.frequency = 1e+308", "at most 1e+12"),
}


@pytest.mark.parametrize("text", list(OVERFLOWS))
def test_overflow_sized_controller_parameters_are_one_line_exit_2(text, tmp_path, capsys):
    (tmp_path / "c.toml").write_text(text + "\n")
    rc, _, err = run_cli(["simulate", "--controller", str(tmp_path / "c.toml"), "--stop-time", "0.1",
                          "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "c.toml", *OVERFLOWS[text])
    assert not (tmp_path / "o").exists()


def test_overflow_sized_noise_is_one_line_exit_2(tmp_path, capsys):
    text = re.sub(r"^noise_std = .*$", "noise_std = 1e308", (MODELS_DIR / "single_link_rig.toml").read_text(), flags=re.M)
    (tmp_path / "p.toml").write_text(text)
    rc, _, err = run_cli(["simulate", "--plant", str(tmp_path / "p.toml"), "--stop-time", "0.1",
                          "--out", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "p.toml", "measurement.noise_std = 1e+308", "at most 1e+12")


FMU_OVERFLOWS = [("Q_g[1]", 1e-320, ">= 1e-12"), ("omega", 1e308, "at most 1e+12"),
                 ("sigma_g[1]", 1e308, "at most 1e+12"), ("g_hat0[1]", 1e308, "at most 1e+12"),
                 ("tau_eta", 1e308, "at most 1e+12"), ("reference.frequency[1]", 1e308, "at most 1e+12")]


@pytest.mark.parametrize("key, value, rule", FMU_OVERFLOWS)
def test_controller_fmus_refuse_overflow_sized_parameters_at_initialisation(key, value, rule, fmu_dir, native_dir):
    for lf in (loaded(fmu_dir, "fjedr_controller_n1"), loaded(native_dir, "fjedr_controller_native_n1")):
        lf.clear_messages()
        fmu = lf.instance(init=False)
        fmu.setReal([lf.vr[key]], [value])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        refused(fmu.exitInitializationMode, name="fmi2ExitInitializationMode")
        assert any(f"{key} = " in m and rule in m for _, m in lf.messages), (lf.path, lf.messages)
        fmu.freeInstance()


# ------------------------------------------------------------------------------ 4. memory of refused steps
def _rss() -> int:
    import os

    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.parametrize("name, var", [("fjedr_controller_n1", "theta[1]"), ("fjedr_plant_single_link_rig", "u[1]")])
def test_refused_steps_with_logging_off_keep_no_memory(name, var, fmu_dir):
    """10^5 doSteps refused for a NaN input, loggingOn = false: RSS grows < 1 MB (measured 0.00 MB; before: 21 MB)."""
    import math

    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    lf = loaded(fmu_dir, name)
    fmu = FMU2Slave(guid=lf.md.guid, unzipDirectory=lf.dir, modelIdentifier=name, instanceName=f"quiet_{name}")
    fmu.instantiate(loggingOn=False)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([lf.vr[var]], [math.nan])

    def refuse(count):
        statuses = set()
        for k in range(count):
            try:
                fmu.doStep(k * 0.01, 0.01)
                statuses.add(0)
            except FMICallException as exc:
                statuses.add(exc.status)
        return statuses

    assert refuse(2000) == {3}  # warm-up: fmi2Error every time
    before = _rss()
    assert refuse(100_000) == {3}
    growth = _rss() - before
    fmu.terminate()
    fmu.freeInstance()
    assert growth < 1e6, f"RSS grew by {growth / 1e6:.2f} MB"


# ------------------------------------------------------------------------------ 6. the smaller ones
@pytest.mark.parametrize("at_call", [1, 2])
def test_interrupt_while_the_result_is_replaced_keeps_a_matching_pair(at_call, tmp_path, monkeypatch):
    """SIGINT at the n-th file replacement: result.csv and summary.json are the old pair or the new pair."""
    import json
    import os
    import signal

    from fjedr.core.params import load_plant
    from fjedr.core.presets import make_controller
    from fjedr.sim.loop import simulate, write_result

    plant = load_plant("single_link_rig")
    old = simulate(plant, make_controller("fat", plant, 0.01)[0], stop_time=0.05, ts=0.01)
    new = simulate(plant, make_controller("fat", plant, 0.01)[0], stop_time=0.1, ts=0.01)
    write_result(old, tmp_path)
    real, calls = os.replace, []

    def replace_then_interrupt(src, dst):
        real(src, dst)
        calls.append(dst)
        if len(calls) == at_call:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(os, "replace", replace_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_result(new, tmp_path)
    monkeypatch.setattr(os, "replace", real)
    rows = len((tmp_path / "result.csv").read_text().splitlines()) - 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (rows, summary["stop_time"]) in ((6, 0.05), (11, 0.1)), (rows, summary.get("stop_time"))
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".part")]


_FREE_TWICE = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
d = extract(path)
fmus = []
for k in range(2):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=f"i{k}")
    fmu.instantiate(loggingOn=False)
    fmus.append(fmu)
first, other = fmus
comp = first.component
first.fmi2FreeInstance(comp)
first.fmi2FreeInstance(comp)  # host misuse: a second free of the same instance
first.fmi2FreeInstance(None)  # and a null one
other.setupExperiment(startTime=0.0)  # the other instance is untouched
other.enterInitializationMode()
other.exitInitializationMode()
other.doStep(0.0, 0.01)
other.terminate()
other.fmi2FreeInstance(other.component)
other.fmi2FreeInstance(other.component)
print("ok")
"""


@pytest.mark.parametrize("which", ["fjedr_controller_n1", "fjedr_plant_single_link_rig", "native"])
def test_free_instance_twice_is_null_safe_and_idempotent(which, fmu_dir, native_dir, tmp_path):
    import subprocess
    import sys

    path = native_dir / "fjedr_controller_native_n1.fmu" if which == "native" else fmu_dir / f"{which}.fmu"
    (tmp_path / "free_twice.py").write_text(_FREE_TWICE)
    proc = subprocess.run([sys.executable, str(tmp_path / "free_twice.py"), str(path)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", (proc.returncode, proc.stdout, proc.stderr[-2000:])


@pytest.mark.parametrize("name", ["fjedr_plant_single_link_rig", "fjedr_controller_n1"])
@pytest.mark.parametrize("t0", [1e308, -1e308])
def test_absurd_start_time_is_refused_with_a_clear_message(name, t0, fmu_dir):
    lf = loaded(fmu_dir, name)
    lf.clear_messages()
    fmu = lf.instance("start", init=False)
    refused(fmu.setupExperiment, None, t0, name="fmi2SetupExperiment")
    msgs = [m for _, m in lf.messages]
    assert any(f"startTime = {t0!r}" in m and "1e+09 s" in m for m in msgs), msgs
    assert not any("infinity to integer" in m for m in msgs), msgs
    fmu.freeInstance()


# ------------------------------------------------------------------------------ 5. a cluster that fails to start
CAMPAIGN = ["-m", "fjedr.cli", "campaign", "--samples", "1", "--stop-time", "0.2", "--disturbance", "0",
            "--no-figures", "--no-progress", "--workers", "1"]


def _campaign(out, env_extra=None, extra=(), timeout=240):
    import os
    import subprocess
    import sys

    env = {**os.environ, **(env_extra or {})}
    return subprocess.run([sys.executable, *CAMPAIGN, *extra, "--out", str(out)], capture_output=True, text=True,
                          env=env, timeout=timeout)


def test_a_local_cluster_that_fails_to_start_is_one_line_exit_1_and_a_retry_runs(tmp_path):
    out = tmp_path / "out"
    # every worker's preload fails: the nanny cannot start (as when a worker process is killed at start-up)
    proc = _campaign(out, {"DASK_DISTRIBUTED__WORKER__PRELOAD": '["fjedr_no_such_module"]'})
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert len(lines) == 1 and lines[0].startswith("fjedr: error: ") and "Traceback" not in proc.stderr, proc.stderr
    assert "did not start" in lines[0] and "again" in lines[0]
    assert not list(out.glob(".dask-scratch-*"))
    again = _campaign(out)  # 0.2 s runs miss the 20 s bounds: exit 1 with every run done, not a failure
    assert again.returncode in (0, 1) and "Traceback" not in again.stderr, again.stderr[-3000:]
    rows = list(csv.DictReader(open(out / "campaign.csv", newline="")))
    assert len(rows) == 2 and all(r["status"] in ("ok", "violation") for r in rows), rows
    assert not list(out.glob(".dask-scratch-*"))


def test_an_unreachable_scheduler_says_what_it_waits_for_and_gives_up_in_time(tmp_path):
    from fjedr.campaign.execute import SCHEDULER_TIMEOUT

    t0 = time.perf_counter()
    proc = _campaign(tmp_path / "out", extra=("--scheduler", "tcp://127.0.0.1:1"))
    wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert any("connecting to the dask scheduler at tcp://127.0.0.1:1" in ln and f"{SCHEDULER_TIMEOUT:g} s" in ln
               for ln in lines), lines
    assert lines[-1].startswith("fjedr: error: ") and "tcp://127.0.0.1:1" in lines[-1]
    assert wall < SCHEDULER_TIMEOUT + 15.0, wall


def test_numeric_warnings_are_one_line_each_and_never_precede_an_error(tmp_path, capsys):
    text = re.sub(r"^m = .*$", "m = 1e300", (MODELS_DIR / "single_link_rig.toml").read_text(), flags=re.M)
    (tmp_path / "m300.toml").write_text(text)
    rc, _, err = run_cli(["analyze", "--plant", str(tmp_path / "m300.toml"), "--stop-time", "0.1", "--out",
                          str(tmp_path / "a")], capsys)
    assert rc == 0, err
    warned = [ln for ln in err.splitlines() if "Warning" in ln or "warning" in ln]
    assert warned and all(ln.startswith("fjedr: warning: ") for ln in warned), err  # no source lines
    (tmp_path / "bad.toml").write_text(text.replace("n = 1", "n = 1\nbogus = 1"))
    rc, _, err = run_cli(["analyze", "--plant", str(tmp_path / "bad.toml"), "--stop-time", "0.1"], capsys)
    assert_one_line_error(rc, err, "bogus")
