"""Campaigns on a real dask.distributed LocalCluster: records in order, failures recorded, not fatal."""
import csv
import json

import pytest

from fjedr.campaign import BOUNDS, Case, robustness_cases, run_campaign, violations, write_campaign
from fjedr.params import MODELS_DIR, load_plant


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_robustness_cases_are_seeded_and_complete():
    plant = load_plant("single_link_rig")
    cases = robustness_cases(plant, count=3, rel=0.2, disturbance=0.1, seed=5)
    assert [c.name for c in cases] == ["nominal", "perturbed_5", "perturbed_6", "perturbed_7", "disturbance_1.2V"]
    assert cases[0].plant == plant
    again = robustness_cases(plant, count=3, rel=0.2, disturbance=0.1, seed=5)
    assert cases[1].plant == again[1].plant and cases[1].plant != cases[2].plant
    for c in cases[1:4]:
        ratio = c.plant.joint.K[0] / plant.joint.K[0]
        assert 0.8 <= ratio <= 1.2 and ratio != 1.0
    assert all(c.controller == str(MODELS_DIR / "single_link_rig.fat.toml") for c in cases)
    assert cases[-1].plant.disturbance.kind == "constant" and cases[-1].plant.disturbance.amplitude == pytest.approx(1.2)


def test_failed_run_is_recorded_and_the_campaign_goes_on(client, tmp_path):
    plant = load_plant("single_link_rig")
    cases = [Case("nominal", plant, "baseline", stop_time=1.0),
             Case("missing_preset", plant, str(tmp_path / "no_such_gains.toml"), stop_time=1.0),
             *robustness_cases(plant, "baseline", count=1, disturbance=0.0, stop_time=1.0)[1:]]
    records = run_campaign(cases, client=client, progress=False)
    assert [r["name"] for r in records] == ["nominal", "missing_preset", "perturbed_1"]
    assert [r["status"] for r in records] == ["ok", "failed", "ok"]
    assert "no_such_gains.toml" in records[1]["error"] and "ParamError" in records[1]["error"]
    assert records[0]["summary"]["samples"] == 101 and records[0]["summary"]["finite"]
    # the perturbed plant really is another plant: another trajectory
    assert records[0]["summary"]["rms_error"] != records[2]["summary"]["rms_error"]

    out = write_campaign(records, tmp_path / "c", relax=2.0)
    rows = list(csv.DictReader(open(out / "campaign.csv")))
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"] and rows[1]["error"]
    data = json.loads((out / "campaign.json").read_text())
    assert data["relax"] == 2.0 and len(data["records"]) == 3


def test_violations_name_the_bound_and_the_value():
    good = {"finite": True, "rms_error": [0.01], "max_abs_error": [0.03], "saturation_fraction_after_2s": [0.0],
            "max_abs_u": [12.0], "u_max": [12.0], "max_weight_norm": {"W_g": 3.0}}
    assert violations(good) == []
    bad = dict(good, rms_error=[0.03], max_weight_norm={"W_g": 5e3})
    v = violations(bad)
    assert v[0] == f"rms_error = 0.03 > {BOUNDS['rms_error']:.4g}" and "weight norm" in v[1]
    assert violations(bad, relax=2.0) == [v[1]]
    assert violations(dict(good, max_abs_u=[12.5])) == ["max_abs_u[1] = 12.5 V > u_max = 12 V"]
    assert violations(dict(good, finite=False)) == ["states not finite (the run diverged)"]
