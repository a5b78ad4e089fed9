"""The FMU engine of campaigns: fjedr's own FMUs through fjedr.fmi.cosim, the same rows as the in-process loop."""
import pytest

from fmu_fixtures import fmu_dir  # noqa: F401  (session fixture: every FMU built once)

from fjedr.campaign.runs import run_chunk
from fjedr.campaign.study_file import study_from_table


def test_fmu_engine_rows_equal_the_in_process_rows(fmu_dir):  # noqa: F811
    t = {"name": "fmu", "seed": 2, "samples": 2, "controllers": ["fat", "baseline"],
         "plant": {"model": "single_link_rig", "fmu": str(fmu_dir / "fjedr_plant_single_link_rig.fmu"),
                   "controller_fmu": str(fmu_dir / "fjedr_controller_n1.fmu")},
         "run": {"stop_time": 1.0, "relax": 10.0},
         "uncertain": [{"quantity": ["joint.K", "joint.Ra", "rigid.m"], "rel": 0.2},
                       {"quantity": "measurement.quantum", "dist": "choice", "values": [1.45e-3, 3.6e-4]}]}
    study = study_from_table(t, file="fmu.toml")
    jobs = [(s, "fat") for s in study.samples()]
    fmu, inproc = run_chunk(study, jobs, "fmu"), run_chunk(study, jobs, "perrun")
    assert [r["engine"] for r in fmu] == ["fmu"] * 3
    for a, b in zip(fmu, inproc):
        assert a["status"] == b["status"] == "ok", a["reason"]
        for key in ("rms_error", "max_abs_error", "max_abs_u"):
            assert a["summary"][key] == pytest.approx(b["summary"][key], rel=1e-12, abs=1e-15)
    # the baseline is not an FMU: recorded as failed with the reason, not fatal
    rec = run_chunk(study, [(study.samples()[0], "baseline")], "fmu")[0]
    assert rec["status"] == "failed" and "FAT controller FMU" in rec["reason"]
