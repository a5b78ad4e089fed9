"""The FMUs in a non-Python host: the C host of tests/chost/ loads them with dlopen, without LD_PRELOAD.

Each run is a fresh process with the documented environment for non-Python hosts
(``PYTHONPATH`` = site-packages only).  The host checks every FMI status and exits 0
only if all were fmi2OK; an abort at exit (the pythonfmu 0.7.0 double release fixed
by the FMUs' native loader) would show as exit code -6.  The loop it runs is the
Gauss-Seidel order of docs/fmu.md, so its CSV must equal :func:`fjedr.sim.loop.simulate`
bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest
from chost import EXIT_OK, compile_host, run_host
from fmu_fixtures import fmu_dir, loaded  # noqa: F401

from fjedr.core.controller import FatController
from fjedr.core.params import load_plant
from fjedr.sim.loop import simulate
from fjedr.fmi.ssp import LOOPS, bindings_for, fmu_parameter_values, loop_controller_params, loop_fmu_names

TS = 0.01
STEPS = 100
"""Macro steps per CI run (1 s); the slow test runs 20 processes of 500 steps per loop."""


@pytest.fixture(scope="session")
def host(tmp_path_factory):
    return compile_host(tmp_path_factory.mktemp("chost"))


def _loop(fmu_dir, loop: str):
    c, p = (name.removesuffix(".fmu") for name in loop_fmu_names(loop))
    params = loop_controller_params(loop)
    bound = bindings_for(fmu_dir / f"{c}.fmu", fmu_parameter_values(params))
    return loaded(fmu_dir, c).dir, loaded(fmu_dir, p).dir, params, bound


def _oracle(loop: str, params, steps: int):
    plant = load_plant(loop)
    return simulate(plant, FatController(params, plant.n, TS), stop_time=steps * TS, ts=TS)


def _assert_ok(run, runs: int = 1):
    assert run.returncode == EXIT_OK, f"exit {run.returncode}\n{run.stderr[-3000:]}"
    assert f"{runs} run(s)" in run.stdout and "all calls returned fmi2OK" in run.stdout


@pytest.mark.parametrize("loop", list(LOOPS))
def test_every_loop_runs_without_preload_and_matches_simulate_bit_for_bit(fmu_dir, host, tmp_path, loop):
    c, p, params, bound = _loop(fmu_dir, loop)
    out = tmp_path / "host.csv"
    run = run_host(host, c, p, steps=STEPS, h=TS, out=out, controller_params=bound, logging=False)
    _assert_ok(run)
    ref = _oracle(loop, params, STEPS)
    n = LOOPS[loop]
    assert np.array_equal(run.table()["time"], ref.time[:STEPS])
    for host_col, ref_col in (("u", "u"), ("theta", "theta_meas"), ("theta_m", "theta_m_meas"), ("dtheta", "dtheta")):
        a, b = run.joint(host_col), ref.joint(ref_col, n)[:STEPS]
        assert a.shape == b.shape and a.tolist() == b.tolist(), (host_col, float(np.max(np.abs(a - b))))
    assert np.max(np.abs(run.joint("u"))) > 0.1  # the loop does something


def test_both_fmus_freed_and_loaded_again_in_one_process(fmu_dir, host):
    """Three runs in one process, the binaries dlclose'd and dlopen'ed between them."""
    c, p, _, bound = _loop(fmu_dir, "single_link_rig")
    _assert_ok(run_host(host, c, p, steps=50, controller_params=bound, runs=3, reload=True), runs=3)


def test_one_fmu_alone_loaded_freed_and_loaded_again(fmu_dir, host):
    ctrl = loaded(fmu_dir, "fjedr_controller_n2").dir
    _assert_ok(run_host(host, ctrl, steps=30, runs=2, reload=True), runs=2)


def test_messages_reach_the_host_logger_only_with_logging_on(fmu_dir, host):
    c = loaded(fmu_dir, "fjedr_controller_n1").dir
    on = run_host(host, c, steps=5, scenario="huge-step")
    off = run_host(host, c, steps=5, scenario="huge-step", logging=False)
    assert on.returncode == off.returncode == 3
    assert "MAX_SAMPLES_PER_STEP" in on.stderr and "[fmi2Error]" in on.stderr
    assert "MAX_SAMPLES_PER_STEP" not in off.stderr and "fmi2DoStep(0, 1e9) returned fmi2Error" in off.stderr


@pytest.mark.slow
@pytest.mark.parametrize("loop", list(LOOPS))
def test_twenty_runs_no_abort(fmu_dir, host, tmp_path, loop):
    """20 host processes per loop (500 steps each), every one exits 0 and writes the same CSV."""
    c, p, _, bound = _loop(fmu_dir, loop)
    codes, tables = [], []
    for i in range(20):
        out = tmp_path / f"run{i}.csv"
        run = run_host(host, c, p, steps=500, out=out, controller_params=bound, logging=False)
        codes.append(run.returncode)
        if run.csv:
            tables.append(run.joint("u").tolist())
    print(f"{loop}: 20 runs, exit codes {sorted(set(codes))}, aborts {sum(c == -6 for c in codes)}, "
          f"max |dtheta| {np.max(np.abs(run.joint('dtheta'))):.4g} rad/s")
    assert codes == [EXIT_OK] * 20
    assert all(t == tables[0] for t in tables)
