"""The same closed loops run by masters that are not fjedr's: libcosim and an fmucontainer FMU.

* **libcosim** (libcosimpy 0.0.6) loads the loop's ``.ssp`` archive itself, applies its
  parameter bindings and runs its fixed-step algorithm, which is Jacobi: every FMU
  steps with the values transferred after the previous step.  It must reproduce
  ``simulate(delay=1)``.  Run in a fresh Python process (:func:`fjedr.fmi.external.run_libcosim`),
  so that no FMU instance made by another test shares its interpreter.
* **fmucontainer** (fmu-manipulation-toolbox 2.0) assembles controller + plant into one
  container FMU from a JSON description derived from the SSD (links, start values =
  the SSD's parameter bindings); the plain ``fmpy simulate --output-interval 0.01``
  command runs it.  The default (parallel) container is Jacobi -> ``simulate(delay=1)``;
  a ``sequential`` container steps the controller, then the plant, with the value
  just computed -> ``simulate(delay=0)``.

Sample k of each master's record is laid out as row k of ``simulate`` (see
``fjedr.fmi.external._external_result``); every row must agree to 1e-9 rad.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from fmu_fixtures import fmu_dir  # noqa: F401
from masters import TS, libcosim, oracle

from fjedr.fmi.external import build_container, run_container
from fjedr.sim.loop import Result
from fjedr.fmi.ssp import LOOPS, build_loop_ssp, loop_controller_params, loop_fmu_names, pack_ssp, read_ssd, shipped_ssd

TOL = 1e-9
COMPARED = ("theta", "theta_m", "dtheta_m", "i_a", "u", "u_applied", "theta_d", "e", "eta_hat")


def diffs(res: Result, ref: Result, n: int) -> dict[str, float]:
    assert res.time.shape == ref.time.shape and np.allclose(res.time, ref.time, rtol=0, atol=1e-12)
    return {b: float(np.max(np.abs(res.joint(b, n) - ref.joint(b, n)))) for b in COMPARED}


def assert_matches(res: Result, ref: Result, n: int, label: str) -> None:
    d = diffs(res, ref, n)
    print(f"{label}: max |master - simulate|: " + ", ".join(f"{k} {v:.3g}" for k, v in d.items()))
    assert d["theta"] <= TOL and d["theta_m"] <= TOL, d
    scale = {b: max(1.0, float(np.max(np.abs(ref.joint(b, n))))) for b in COMPARED}
    assert all(d[b] <= 1e-9 * scale[b] for b in COMPARED), d


# --------------------------------------------------------------------------------------------- libcosim
def test_libcosim_paper_case_is_jacobi(fmu_dir, tmp_path):
    ssp = build_loop_ssp("single_link_rig", fmu_dir, tmp_path / "fjedr_loop_single_link_rig.ssp")
    res = libcosim(ssp, 20.0, tmp_path / "lc")
    assert_matches(res, oracle("single_link_rig", 20.0, delay=1), 1, "libcosim vs simulate(delay=1)")
    gs = oracle("single_link_rig", 20.0, delay=0)
    assert diffs(res, gs, 1)["theta"] > 1e-3, "libcosim is not Gauss-Seidel: it must differ from delay=0"


def test_libcosim_applies_ssp_parameter_bindings(fmu_dir, tmp_path):
    """A binding that the FMU defaults do not have (K_D = 150, alpha = 8) changes the run exactly as in simulate."""
    s = read_ssd(shipped_ssd("single_link_rig"))
    s.components["controller"].parameters.update({"K_D[1]": 150.0, "alpha[1]": 8.0})
    c, p = loop_fmu_names("single_link_rig")
    ssp = pack_ssp(s, {f"resources/{c}": fmu_dir / c, f"resources/{p}": fmu_dir / p}, tmp_path / "bound.ssp")
    res = libcosim(ssp, 3.0, tmp_path / "lc")
    params = dataclasses.replace(loop_controller_params("single_link_rig"), K_D=(150.0,), alpha=(8.0,))
    assert_matches(res, oracle("single_link_rig", 3.0, delay=1, params=params), 1, "libcosim, bound K_D/alpha")
    assert diffs(res, oracle("single_link_rig", 3.0, delay=1), 1)["u"] > 1e-3


@pytest.mark.parametrize("loop", ["quanser_rotflex", "two_link_planar", "arm3"])
def test_libcosim_default_loops(fmu_dir, tmp_path, loop):
    ssp = build_loop_ssp(loop, fmu_dir, tmp_path / f"fjedr_loop_{loop}.ssp")
    res = libcosim(ssp, 2.0, tmp_path / "lc")
    assert_matches(res, oracle(loop, 2.0, delay=1), LOOPS[loop], f"libcosim {loop}")


# --------------------------------------------------------------------------------------------- fmucontainer
@pytest.mark.parametrize("order,delay", [("jacobi", 1), ("gauss-seidel", 0)])
def test_container_paper_case_under_fmpy_simulate(fmu_dir, tmp_path, order, delay):
    fmu = build_container(shipped_ssd("single_link_rig"), fmu_dir, tmp_path / f"loop_{order}.fmu", order=order)
    res = run_container(fmu, 20.0, TS, order=order)
    assert_matches(res, oracle("single_link_rig", 20.0, delay=delay), 1,
                   f"fmucontainer ({order}) under fmpy simulate vs simulate(delay={delay})")


def test_container_carries_the_ssd_bindings_as_start_values(fmu_dir, tmp_path):
    fmu = build_container(shipped_ssd("quanser_rotflex"), fmu_dir, tmp_path / "quanser.fmu", order="gauss-seidel")
    res = run_container(fmu, 2.0, TS, order="gauss-seidel")
    assert_matches(res, oracle("quanser_rotflex", 2.0, delay=0), 1, "fmucontainer quanser_rotflex (u_max bound)")


def test_container_fmu_validates_but_for_the_toolbox_initial_unknowns(fmu_dir, tmp_path):
    """fmpy's validation finds one problem, made by fmucontainer 2.0 itself: it lists its outputs, declared
    initial="exact", in ModelStructure/InitialUnknowns.  ``fmpy simulate`` runs the container regardless."""
    from fmpy.validation import validate_fmu

    fmu = build_container(shipped_ssd("two_link_planar"), fmu_dir, tmp_path / "planar.fmu", order="jacobi")
    problems = validate_fmu(str(fmu))
    assert all("InitialUnknowns" in p for p in problems), problems
    res = run_container(fmu, 1.0, TS, order="jacobi")
    assert_matches(res, oracle("two_link_planar", 1.0, delay=1), 2, "fmucontainer two_link_planar")
