"""The fmpy co-simulation master (fjedr.fmi.cosim) and the SSP loop descriptions (fjedr.fmi.ssp).

Real FMUs, built once per session by ``build_fmu.py`` (tests/fmu_fixtures.py), are run
by :func:`fjedr.fmi.cosim.cosim` and compared sample by sample with the in-process oracle
:func:`fjedr.sim.loop.simulate` running the same controller: Gauss-Seidel with
``delay=0``, Jacobi with ``delay=1``.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmu_fixtures import fmu_dir  # noqa: F401

from fjedr.core.controller import FatController
from fjedr.cli.cosim import cmd_cosim
from fjedr.fmi.cosim import CosimError, cosim
from fjedr.core.params import MODELS_DIR, load_plant
from fjedr.sim.loop import simulate, write_result
from fjedr.fmi.ssp import (LOOPS, Connection, SystemStructure, build_loop_ssp, default_loop_system, fmu_parameter_values,
                       loop_controller_params, loop_fmu_names, read_ssd, shipped_ssd, ssd_text)

TS = 0.01
TOL = 1e-9  # rad, the acceptance bound; the runs below are in fact bit-identical
STATE_COLUMNS = ("theta", "dtheta", "theta_m", "dtheta_m", "i_a", "u", "u_applied", "theta_d", "e", "S", "e_theta",
                 "theta_md", "eta_hat", "u_unsat", "dtheta_est", "theta_meas", "theta_m_meas")
"""Columns that mean the same in cosim and simulate results (fjedr.core.result_schema)."""


def fmus(fmu_dir: Path, loop: str) -> tuple[Path, Path]:
    c, p = loop_fmu_names(loop)
    return fmu_dir / c, fmu_dir / p


def oracle(loop: str, stop_time: float, delay: int, params=None):
    plant = load_plant(loop)
    params = params or loop_controller_params(loop)
    return simulate(plant, FatController(params, plant.n, TS), stop_time=stop_time, ts=TS, delay=delay)


def max_diffs(res, ref, n: int) -> dict[str, float]:
    out = {}
    for base in STATE_COLUMNS:
        a, b = res.joint(base, n), ref.joint(base, n)
        assert a.shape == b.shape, base
        out[base] = float(np.max(np.abs(a - b)))
    for name in ("norm_W_D", "norm_W_C", "norm_W_g", "norm_W_eta"):
        out[name] = float(np.max(np.abs(res.columns[name] - ref.columns[name])))
    return out


def assert_same(res, ref, n: int, label: str) -> dict[str, float]:
    """Same time grid; angles within TOL rad, every other column within 1e-9 relative to its range."""
    assert np.array_equal(res.time, ref.time)
    d = max_diffs(res, ref, n)
    print(f"{label}: max |cosim - simulate|: " + ", ".join(f"{k} {v:.3g}" for k, v in d.items()))
    assert d["theta"] <= TOL and d["theta_m"] <= TOL, d
    scale = {k: max(1.0, float(np.max(np.abs(ref.joint(k, n))))) for k in STATE_COLUMNS}
    bad = {k: v for k, v in d.items() if not v <= 1e-9 * scale.get(k, 1.0)}
    assert not bad, bad
    return d


# --------------------------------------------------------------------------------------------- the paper case
def test_paper_case_controller_defaults_are_the_oracle_preset(fmu_dir):
    """The n1 controller FMU's defaults are the parameters the oracle runs (the tuned preset when there is one)."""
    params = loop_controller_params("single_link_rig")
    tuned = MODELS_DIR / "single_link_rig.fat.toml"
    if tuned.exists():
        from fjedr.core.presets import make_controller

        ctrl, _, kind = make_controller("fat", load_plant("single_link_rig"), TS)
        assert kind == "fat" and ctrl.params == params
    s = read_ssd(shipped_ssd("single_link_rig"))
    assert all(not c.parameters for c in s.components.values()), "the paper case runs on the FMU defaults"


def test_paper_case_gauss_seidel_reproduces_simulate(fmu_dir):
    c, p = fmus(fmu_dir, "single_link_rig")
    res = cosim(c, p, stop_time=20.0, step=TS, order="gauss-seidel")
    ref = oracle("single_link_rig", 20.0, delay=0)
    assert res.time.size == 2001
    assert_same(res, ref, 1, "gauss-seidel vs simulate(delay=0)")
    assert res.summary["rms_error"] == ref.summary["rms_error"]
    assert res.summary["command_delay_samples"] == 0


def test_paper_case_jacobi_reproduces_simulate_delay_1(fmu_dir):
    c, p = fmus(fmu_dir, "single_link_rig")
    res = cosim(c, p, stop_time=20.0, step=TS, order="jacobi")
    ref = oracle("single_link_rig", 20.0, delay=1)
    assert_same(res, ref, 1, "jacobi vs simulate(delay=1)")
    assert res.summary["command_delay_samples"] == 1
    # the delay is real: the same run without it is far away
    gs = oracle("single_link_rig", 20.0, delay=0)
    assert np.max(np.abs(res.joint("theta", 1) - gs.joint("theta", 1))) > 1e-3
    # Jacobi: the plant holds u_k-1 over [t_k, t_k+1] (u_-1 = 0)
    u, ua = res.joint("u", 1)[:, 0], res.joint("u_applied", 1)[:, 0]
    assert ua[0] == 0.0 and np.array_equal(ua[1:], np.clip(u[:-1], -12.0, 12.0))


def test_time_grid_from_step_count(fmu_dir):
    c, p = fmus(fmu_dir, "single_link_rig")
    res = cosim(c, p, stop_time=0.3, step=0.1)
    assert np.array_equal(res.time, np.arange(4) * 0.1)  # 0.1 * 3 != 0.1 + 0.1 + 0.1
    assert res.time[3] == 3 * 0.1


def test_result_columns_summary_and_write(fmu_dir, tmp_path):
    c, p = fmus(fmu_dir, "single_link_rig")
    res = cosim(c, p, stop_time=1.0, step=TS)
    for name in ("theta[1]", "theta_meas[1]", "theta_m[1]", "theta_m_meas[1]", "dtheta[1]", "i_a[1]", "u[1]",
                 "u_applied[1]", "theta_d[1]", "e[1]", "u_unsat[1]", "tau_s[1]", "energy", "norm_W_D"):
        assert name in res.columns, name
    # measured = quantised true angle (the rig's 12-bit A/D)
    q = load_plant("single_link_rig").measurement.quantum
    assert np.max(np.abs(res.columns["theta_meas[1]"] - res.columns["theta[1]"])) <= q / 2 + 1e-15
    s = res.summary
    assert s["plant"] == "single_link_rig" and s["order"] == "gauss-seidel" and s["samples"] == 101
    assert s["u_max"] == [12.0]
    out = write_result(res, tmp_path / "run")
    with open(out / "result.csv") as fh:
        header = next(csv.reader(fh))
    assert header[0] == "time" and "theta[1]" in header
    json.loads((out / "summary.json").read_text())


# --------------------------------------------------------------------------------------------- other loops
@pytest.mark.parametrize("loop", [lp for lp in LOOPS if lp != "single_link_rig"])
def test_default_loops_reproduce_simulate(fmu_dir, loop):
    """Every shipped loop (quanser_rotflex with the controller's u_max bound by the SSD)."""
    c, p = fmus(fmu_dir, loop)
    res = cosim(c, p, stop_time=3.0, step=TS)
    ref = oracle(loop, 3.0, delay=0)
    assert_same(res, ref, LOOPS[loop], f"{loop} gauss-seidel")
    assert res.summary["system"] == str(shipped_ssd(loop))


def test_quanser_loop_binds_the_voltage_limit_and_its_own_preset(fmu_dir):
    s = read_ssd(shipped_ssd("quanser_rotflex"))
    bound = s.components["controller"].parameters
    assert bound["u_max[1]"] == 10.0
    own = fmu_parameter_values(loop_controller_params("quanser_rotflex"))
    assert bound and all(own[k] == v for k, v in bound.items())   # the quanser preset, not the rig's
    assert bound["Kb_hat[1]"] == own["Kb_hat[1]"]
    c, p = fmus(fmu_dir, "quanser_rotflex")
    res = cosim(c, p, stop_time=2.0, step=TS)
    assert np.max(np.abs(res.columns["u[1]"])) <= 10.0
    assert res.summary["u_max"] == [10.0]


def test_parameters_argument_overrides_the_ssd(fmu_dir):
    c, p = fmus(fmu_dir, "single_link_rig")
    res = cosim(c, p, stop_time=2.0, step=TS, parameters={"controller": {"K_D[1]": 150.0, "alpha[1]": 8.0}})
    params = dataclasses.replace(loop_controller_params("single_link_rig"), K_D=(150.0,), alpha=(8.0,))
    assert_same(res, oracle("single_link_rig", 2.0, 0, params), 1, "K_D = 150, alpha = 8")
    flat = cosim(c, p, stop_time=2.0, step=TS, parameters={"controller.K_D[1]": 150.0, "controller.alpha[1]": 8.0})
    assert np.array_equal(flat.columns["u[1]"], res.columns["u[1]"])


def test_explicit_connections_and_ssp_archive(fmu_dir, tmp_path):
    c, p = fmus(fmu_dir, "single_link_rig")
    ssp = build_loop_ssp("single_link_rig", fmu_dir, tmp_path / "loop.ssp")
    with zipfile.ZipFile(ssp) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/fjedr_controller_n1.fmu",
                                        "resources/fjedr_plant_single_link_rig.fmu"]
    a = cosim(c, p, stop_time=1.0, step=TS, connections=ssp)
    b = cosim(c, p, stop_time=1.0, step=TS, connections=[("plant", "theta[1]", "controller", "theta[1]"),
                                                         ("plant", "theta_m[1]", "controller", "theta_m[1]"),
                                                         ("controller", "u[1]", "plant", "u[1]")])
    assert np.array_equal(a.columns["theta[1]"], b.columns["theta[1]"])
    # an open loop (no command connection): the plant stays at rest
    c0 = cosim(c, p, stop_time=1.0, step=TS, connections=[("plant", "theta[1]", "controller", "theta[1]")])
    assert np.all(c0.columns["u_applied[1]"] == 0.0) and np.all(c0.columns["theta[1]"] == 0.0)


# --------------------------------------------------------------------------------------------- errors
def test_fmu_error_mid_run_names_fmu_time_and_message(fmu_dir):
    c, p = fmus(fmu_dir, "single_link_rig")
    blow_up = {"plant": {"disturbance.kind": 4, "disturbance.amplitude": 1e308, "disturbance.t0": 0.5}}
    with warnings.catch_warnings(), pytest.raises(CosimError) as err:
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's overflow inside the FMU's integrator
        cosim(c, p, stop_time=1.0, step=TS, parameters=blow_up)
    msg = str(err.value)
    assert "plant FMU fjedr_plant_single_link_rig.fmu" in msg and "fmi2DoStep at t = 0.5 s" in msg
    assert "state is not finite" in msg
    # both instances were freed: the next run works
    assert cosim(c, p, stop_time=0.1, step=TS).time.size == 11


def test_invalid_parameter_fails_at_initialisation(fmu_dir):
    c, p = fmus(fmu_dir, "single_link_rig")
    with pytest.raises(CosimError, match=r"controller FMU fjedr_controller_n1\.fmu.*initialisation.*K_D\[1\] = -1"):
        cosim(c, p, stop_time=0.1, step=TS, parameters={"controller": {"K_D[1]": -1.0}})
    with pytest.raises(CosimError, match="no variable 'nope'"):
        cosim(c, p, stop_time=0.1, step=TS, parameters={"controller.nope": 1.0})


def test_bad_arguments(fmu_dir, tmp_path):
    c, p = fmus(fmu_dir, "single_link_rig")
    with pytest.raises(ValueError, match="whole positive number of steps"):
        cosim(c, p, stop_time=0.105, step=TS)
    with pytest.raises(ValueError, match="order"):
        cosim(c, p, stop_time=0.1, step=TS, order="newton")
    with pytest.raises(CosimError, match="no such file"):
        cosim(tmp_path / "missing.fmu", p, stop_time=0.1, step=TS)
    with pytest.raises(CosimError, match="causality"):
        cosim(c, p, stop_time=0.1, step=TS, connections=[("controller", "theta[1]", "plant", "u[1]")])


# --------------------------------------------------------------------------------------------- command line
def test_cmd_cosim_writes_result_and_prints_one_line(fmu_dir, tmp_path, capsys):
    c, p = fmus(fmu_dir, "single_link_rig")
    args = argparse.Namespace(controller=str(c), plant=str(p), ssd=None, stop_time=1.0, step=TS, order="jacobi",
                              out=str(tmp_path / "out"))
    assert cmd_cosim(args) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and "jacobi" in lines[0] and "rms|e|" in lines[0]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["order"] == "jacobi" and summary["samples"] == 101


def test_cmd_cosim_reports_errors(fmu_dir, tmp_path, capsys):
    _, p = fmus(fmu_dir, "single_link_rig")
    args = argparse.Namespace(controller=str(tmp_path / "nope.fmu"), plant=str(p), ssd=None, stop_time=1.0,
                              step=TS, order="gauss-seidel", out=str(tmp_path / "out"))
    assert cmd_cosim(args) == 1
    assert "no such file" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------- SSP files
@pytest.mark.parametrize("loop", list(LOOPS))
def test_shipped_ssd_matches_the_fmus(fmu_dir, loop):
    """models/ssp/<loop>.ssd is what the built FMUs imply (regenerate: python -m fjedr.fmi.ssp_tool --fmu-dir DIR)."""
    assert shipped_ssd(loop).read_text() == ssd_text(default_loop_system(loop, fmu_dir))


@pytest.mark.parametrize("loop", list(LOOPS))
def test_shipped_ssd_is_valid_ssp_1_0(loop):
    etree = pytest.importorskip("lxml.etree")
    import fmpy

    xsd = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    assert schema.validate(etree.parse(str(shipped_ssd(loop)))), schema.error_log


def test_ssd_round_trip():
    s = read_ssd(shipped_ssd("quanser_rotflex"))
    again = read_ssd_text(ssd_text(s))
    assert again.components.keys() == s.components.keys()
    for name in s.components:
        assert again.components[name].connectors == s.components[name].connectors
        assert again.components[name].parameters == s.components[name].parameters
    assert again.connections == s.connections
    assert (again.stop_time, again.step_size) == (20.0, 0.01)


def read_ssd_text(text: str) -> SystemStructure:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "SystemStructure.ssd"
        path.write_text(text)
        return read_ssd(Path(tmp))


def test_ssd_rejects_a_doubly_driven_input():
    s = read_ssd(shipped_ssd("single_link_rig"))
    s.connections.append(Connection("plant", "theta_m[1]", "controller", "theta[1]"))
    with pytest.raises(ValueError, match="driven twice"):
        s.check()
