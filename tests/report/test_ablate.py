"""``fjedr ablate``: the variants, a real run on the rig, the written files, bad input."""
import argparse
import csv
import json

import numpy as np
import pytest

from fjedr.cli import ablate as ablate_cli
from fjedr.report import ablate as A
from fjedr.core.acceptance import violations
from fjedr.core.params import MODELS_DIR, ParamError, load_plant, load_toml
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate


def run_ablate(*argv) -> int:
    ap = argparse.ArgumentParser()
    ablate_cli.add_ablate_arguments(ap)
    return ablate_cli.cmd_ablate(ap.parse_args(list(argv)))


def test_variants_change_only_what_their_label_says():
    plant = load_plant("two_link_planar")
    table = load_toml(MODELS_DIR / "two_link_planar.fat.toml")
    v = dict(A.variants(table, plant))
    assert v["as shipped"] == table
    assert all(v["frozen adaptation"][k] == A.FROZEN_Q for k in ("Q_D", "Q_C", "Q_g", "Q_eta"))
    only_g = v["only g learns"]
    assert only_g["Q_g"] == table["Q_g"] and only_g["Q_eta"] == only_g["Q_D"] == only_g["Q_C"] == A.FROZEN_Q
    assert v["no D/C learning"]["Q_g"] == table["Q_g"] and v["no D/C learning"]["Q_D"] == A.FROZEN_Q
    assert v["paper regressor (dv, v)"] == {**table, "regressor": "measured"}   # the preset uses "desired"
    assert v["with model priors"] == str(MODELS_DIR / "two_link_planar.fat_priors.toml")
    assert v["paper gains"] == "paper" and v["baseline"] == "baseline" and v["lqg (model-based peer)"] == "lqg"
    assert all(v["zero priors"][k] == 0.0 for k in A.PRIOR_KEYS)


def test_ablate_on_the_rig_writes_the_table(tmp_path, capsys):
    out = tmp_path / "abl"
    assert run_ablate("--plant", "single_link_rig", "--delay", "0", "--out", str(out)) == 0
    printed = capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "ablation.csv")))
    labels = [r["variant"] for r in rows]
    assert labels[0] == "as shipped" and "frozen adaptation" in labels and labels[-2:] == [
        "baseline", "lqg (model-based peer)"]
    assert "with model priors" in labels and "paper gains" in labels
    assert all(r["delay"] == "0" for r in rows)
    # the "as shipped" row is the preset's own run
    plant = load_plant("single_link_rig")
    s = simulate(plant, make_controller("fat", plant, 0.01)[0], 20.0, 0.01).summary
    shipped = rows[0]
    assert float(shipped["rms_error[1]"]) == pytest.approx(s["rms_error"][0], rel=1e-12)
    assert shipped["meets_bounds"] == str(not violations(s))
    # frozen adaptation of a zero-prior preset: no weight moves measurably
    frozen = rows[labels.index("frozen adaptation")]
    assert float(frozen["max_weight_norm"]) < 1e-9    # Q = 1e12: rates ~1e-12 of a unit Q (learning: ~1)
    # the paper gains do not meet the bounds on the rig, and the table says so
    assert rows[labels.index("paper gains")]["meets_bounds"] == "False"
    # the model-based peer meets them nominally
    assert rows[labels.index("lqg (model-based peer)")]["meets_bounds"] == "True"
    data = json.loads((out / "ablation.json").read_text())
    assert data["plant"] == "single_link_rig" and len(data["rows"]) == len(rows)
    md = (out / "ablation.md").read_text()
    assert md.count("\n") == len(rows) + 2 and md in printed


def test_bad_input_is_a_param_error(tmp_path):
    with pytest.raises(ParamError, match="--controller"):
        run_ablate("--controller", "paper", "--out", str(tmp_path))
    with pytest.raises(ParamError, match="--delay"):
        run_ablate("--delay", "2", "--out", str(tmp_path))
    with pytest.raises(ParamError, match="--stop-time"):
        run_ablate("--stop-time", "1.005", "--ts", "0.01", "--out", str(tmp_path))


def test_markdown_table_marks_diverged_runs():
    row = A._row("x", 1, {"finite": False}, 2)
    assert row["violations"] == "diverged" and not row["meets_bounds"]
    assert "| x | 1 | nan/nan | nan/nan | nan/nan | nan | no |" in A.markdown_table([row])
