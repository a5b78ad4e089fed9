"""fjedr.core.atomic: a file is either the old complete one or the new complete one.

Regression of issue 11: SIGINT while ``simulate`` rewrote its output left a truncated
``result.csv`` next to the previous run's ``summary.json``.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from fjedr.sim import loop as sim
from fjedr.core.atomic import atomic_open, strict_json, write_json, write_text


def test_interrupted_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    p = write_text(tmp_path / "a.txt", "old\n")
    with pytest.raises(KeyboardInterrupt):
        with atomic_open(p) as fh:
            fh.write("new, half")
            raise KeyboardInterrupt
    assert p.read_text() == "old\n" and sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]


def test_interrupted_write_result_never_pairs_a_table_with_another_runs_summary(tmp_path, monkeypatch):
    t = np.arange(3) * 0.01
    old = sim.Result(t, {"theta[1]": np.zeros(3)}, {"run": "old"})
    sim.write_result(old, tmp_path)
    old_csv = (tmp_path / "result.csv").read_bytes()

    class Interrupting:
        def __init__(self, fh):
            self.rows = 0

        def writerow(self, row):
            self.rows += 1
            if self.rows == 3:
                raise KeyboardInterrupt

    monkeypatch.setattr(sim.csv, "writer", Interrupting)
    new = sim.Result(t, {"theta[1]": np.ones(3)}, {"run": "new"})
    with pytest.raises(KeyboardInterrupt):
        sim.write_result(new, tmp_path)
    assert (tmp_path / "result.csv").read_bytes() == old_csv  # the old table, complete
    assert json.loads((tmp_path / "summary.json").read_text())["run"] == "old"  # with its own summary
    assert sorted(x.name for x in tmp_path.iterdir()) == ["result.csv", "summary.json"]


def test_strict_json_replaces_non_finite_values_and_names_them(tmp_path):
    obj, bad = strict_json({"a": [1.0, float("inf")], "b": {"c": np.float64("nan")}, "d": np.int64(3)})
    assert obj == {"a": [1.0, None], "b": {"c": None}, "d": 3} and bad == ["a[1]", "b.c"]
    with pytest.raises(ValueError):
        write_json(tmp_path / "s.json", {"x": float("nan")})  # never Infinity/NaN in a .json file
    assert not any(tmp_path.iterdir())


def test_write_json_is_parseable(tmp_path):
    obj, _ = strict_json({"x": [np.inf, 2.0]})
    write_json(tmp_path / "s.json", obj)
    assert json.loads((tmp_path / "s.json").read_text()) == {"x": [None, 2.0]}
