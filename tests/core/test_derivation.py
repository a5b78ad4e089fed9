"""What docs/derivation.md states about the discrete loop, checked against the shipped presets.

Section 6: the dtheta_md filter of each shipped preset (gain and phase lag at the
reference frequency, as tabulated there), and V_tracking along runs of the 10 ms
loop with saturation: ultimately bounded, no upward drift, at delay 0 and 1.
"""
import math
import re
from pathlib import Path

import numpy as np
import pytest

from fjedr.core.fat_laws import filtered_derivative_response
from fjedr.core.params import MODELS_DIR, load_plant, load_toml
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate

DOC = Path(__file__).resolve().parents[2] / "docs" / "derivation.md"
TUNED = sorted(p.name.removesuffix(".fat.toml") for p in MODELS_DIR.glob("*.fat.toml"))
OMEGA = 0.4 * math.pi


def test_filtered_derivative_response_limits():
    # tau = 0: the backward difference, a half-sample lag with gain ~1
    h = filtered_derivative_response(0.0, 0.01, OMEGA)
    assert abs(h) == pytest.approx(1.0, abs=1e-4)
    assert -np.angle(h) == pytest.approx(OMEGA * 0.01 / 2, rel=1e-3)
    # tau >> Ts: the first-order lag 1 / (1 + j omega tau)
    h = filtered_derivative_response(5.0, 1e-5, OMEGA)
    assert h == pytest.approx(1.0 / (1.0 + 1j * OMEGA * 5.0), rel=1e-4)


def _doc_filter_rows() -> dict:
    rows = {}
    for m in re.finditer(r"^\s*\| (\w+)(?: \(\w+\))? \| ([\d.]+) \| ([\d.]+) \| ([\d.]+)° \|$", DOC.read_text(), re.M):
        rows[m.group(1)] = tuple(float(m.group(i)) for i in (2, 3, 4))
    return rows


@pytest.mark.parametrize("model", TUNED + ["paper"])
def test_the_dtheta_md_filter_table_matches_the_shipped_presets(model):
    path = MODELS_DIR / ("fat_paper.toml" if model == "paper" else f"{model}.fat.toml")
    tau = float(load_toml(path).get("tau_md", 0.0))
    tau_doc, gain_doc, lag_doc = _doc_filter_rows()[model]
    h = filtered_derivative_response(tau, 0.01, OMEGA)
    assert tau == tau_doc
    assert round(abs(h), 3) == gain_doc
    assert round(-math.degrees(np.angle(h)), 1) == lag_doc


def v_tracking(model: str, spec: str, delay: int):
    plant = load_plant(model)
    ctrl, _, _ = make_controller(spec, plant, 0.01)
    res = simulate(plant, ctrl, stop_time=20.0, ts=0.01, delay=delay)
    return res.time, res.columns["V_tracking"]


def _cases():
    return [pytest.param(m, d, marks=[pytest.mark.slow] if m == "arm3" else [])
            for m in TUNED for d in (0, 1)]


@pytest.mark.parametrize("model, delay", _cases())
def test_V_tracking_is_ultimately_small_and_does_not_drift(model, delay):
    """Section 6, measured: max V over 10-20 s <= 1 % of the start-up max; mean over 15-20 s <= 1.5 x 10-15 s."""
    t, V = v_tracking(model, "fat", delay)
    assert np.all(np.isfinite(V))
    assert V[t >= 10.0].max() <= 1e-2 * V[t <= 2.0].max()
    assert V[t >= 15.0].mean() <= 1.5 * V[(t >= 10.0) & (t < 15.0)].mean()


def test_the_same_check_fails_for_the_paper_gains_on_the_rig():
    """The check can fail: with the paper's gains V_tracking grows beyond its start-up maximum."""
    t, V = v_tracking("single_link_rig", "paper", 0)
    assert V[t >= 10.0].max() > V[t <= 2.0].max()
