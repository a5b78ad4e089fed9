"""Cross-check of the python-control plant linearisation against finite differences of the plant FMUs.

Criterion (fjedr.analysis.fmu_check.fmu_linearization_check): entry-wise relative disagreement
<= 1e-4 in Phi and Gamma of the step over Ts = 10 ms, entries below 1e-5 of the
matrix's largest entry compared against that floor (FMU_CHECK_FLOOR).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from fmu_fixtures import fmu_dir, plant_model_names  # noqa: F401

import fjedr.analysis as an
from fjedr.core.params import load_plant
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate

MODELS = plant_model_names()
TS = 0.01
K_RUN = 150          # the state 1.5 s into a baseline run from rest


def _fmu(fmu_dir, stem):
    return fmu_dir / f"fjedr_plant_{stem}.fmu"


def _run_state(p, k=K_RUN):
    ctrl, _, _ = make_controller("baseline", p, TS)
    res = simulate(p, ctrl, stop_time=(k + 1) * TS, ts=TS)
    n = p.n
    X = np.column_stack([res.joint(b, n) for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")])
    return X[k], res.joint("u_applied", n)[k]


def test_criterion_constants():
    assert an.FMU_CHECK_RTOL == 1e-4 and an.FMU_CHECK_FLOOR == 1e-5
    e = an.entrywise_relative_error(np.array([[1.0, 1e-9], [0.0, 2.0]]), np.array([[1.0 + 1e-5, 1e-9 + 1e-15],
                                                                                  [2e-10, 2.0]]))
    # 1e-5 relative on the big entry; the tiny ones are measured against 1e-5 * 2 = 2e-5
    assert e["max"] == pytest.approx(1e-5) and e["entry"] == [0, 0] and e["matrix_max_abs"] == 2.0


@pytest.mark.parametrize("stem", MODELS)
def test_linearisation_matches_fmu_at_rest(fmu_dir, stem):
    """At rest the step does not move the state: the ZOH at the point is the step's Jacobian."""
    p = load_plant(stem)
    n = p.n
    r = an.fmu_linearization_check(p, _fmu(fmu_dir, stem), np.zeros(5 * n), np.zeros(n), t=0.0, dt=TS,
                                  frozen_only=True)
    assert r["params_mismatch"] == []
    for m in ("Phi", "Gamma"):
        assert r["frozen_vs_fmu"][m]["max"] <= an.FMU_CHECK_RTOL, (m, r["frozen_vs_fmu"][m])
    assert r["passes"] and r["max_rel"] <= 1e-4


@pytest.mark.parametrize("stem", MODELS)
def test_linearisation_matches_fmu_at_a_state_from_a_run(fmu_dir, stem):
    p = load_plant(stem)
    x, u = _run_state(p)
    assert np.max(np.abs(x[: p.n])) > 0.05                  # the arm is moving away from rest
    r = an.fmu_linearization_check(p, _fmu(fmu_dir, stem), x, u, t=K_RUN * TS, dt=TS)
    chk = r["along_vs_fmu_fine"]
    for m in ("Phi", "Gamma"):
        assert chk[m]["max"] <= an.FMU_CHECK_RTOL, (m, chk[m])
    assert r["passes"]
    # the frozen-point model of the analysis is reported, and is a first-order approximation of the step
    for m in ("Phi", "Gamma"):
        assert np.isfinite(r["frozen_vs_fmu"][m]["max"]) and r["frozen_vs_fmu"][m]["max"] < 0.2
    import json

    json.dumps(an.to_jsonable(r), allow_nan=False)


def test_check_detects_a_wrong_plant(fmu_dir):
    """A 2 % stiffer spring in the linear model fails the check by far (and is flagged as a mismatch)."""
    p = load_plant("single_link_rig")
    wrong = dataclasses.replace(p, joint=dataclasses.replace(p.joint, K=tuple(1.02 * k for k in p.joint.K)))
    x, u = _run_state(p)
    r = an.fmu_linearization_check(wrong, _fmu(fmu_dir, "single_link_rig"), x, u, t=K_RUN * TS, dt=TS)
    assert r["params_mismatch"] and r["params_mismatch"][0].startswith("joint.K")
    assert not r["passes"] and r["max_rel"] > 1e-3


def test_step_jacobian_refuses_a_saturated_command(fmu_dir):
    p = load_plant("single_link_rig")
    with pytest.raises(ValueError, match="u_max"):
        an.fmu_step_jacobian(_fmu(fmu_dir, "single_link_rig"), np.zeros(5), np.array(p.joint.u_max), TS)


def test_fmu_state_is_set_exactly(fmu_dir):
    """The state handed to the FMU through its serialised state is the one it steps from."""
    p = load_plant("two_link_planar")
    x, u = _run_state(p)
    from fjedr.core.integrate import Integrator
    from fjedr.core.plant import Plant, make_disturbance

    with an.PlantFmu(_fmu(fmu_dir, "two_link_planar")) as fm:
        got = fm.step(x, u, K_RUN * TS, TS)
    want = Integrator(Plant(p)).step(x, TS, u, make_disturbance(p.disturbance, 2)(K_RUN * TS))
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


def test_analyze_includes_the_fmu_check(fmu_dir, tmp_path):
    from fjedr.report.analysis_report import write_report

    a, res = an.analyze("single_link_rig", "baseline", stop_time=3.0, points=6, fmu_dir=fmu_dir, fmu_points=2,
                       return_result=True)
    fc = a["fmu_check"]
    assert fc["passes"] and fc["max_rel"] <= an.FMU_CHECK_RTOL
    assert [c["where"] for c in fc["checks"]] == ["rest", "run", "run"]
    text = write_report(a, res, tmp_path).read_text(encoding="utf-8")
    assert "Cross-check of the plant linearisation against the plant FMU" in text
    # an FMU directory without this plant's FMU: skipped, with the reason
    b = an.analyze("single_link_rig", "baseline", stop_time=1.0, points=3, fmu_dir=tmp_path)
    assert "no plant FMU fjedr_plant_single_link_rig.fmu" in b["fmu_check"]["skipped"]
