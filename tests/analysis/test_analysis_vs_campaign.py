"""The sampled-loop analysis against the campaign's outcomes, at delay 0 and 1.

A sample that the linearised sampled loop (``fjedr.tune.loop_decay``: the loop at rest
at the reference's extreme and middle angles, weights as states, with the loop's
delay) calls stable with margin must not be one whose run diverges; one it calls
unstable must not be one that tracks.  Checked on samples of the rig's compare study
(seed 1) for the shipped model-free preset and the paper's gains.
"""
import numpy as np
import pytest

from fjedr.core.params import MODELS_DIR, load_toml
from fjedr.campaign.study_file import load_study
from fjedr.analysis.rest import loop_decay
from fjedr.campaign.tuning import run_ratios, training_set

MARGIN = 0.3
"""Decay rate (1/s) above which the analysis calls the loop stable with margin."""
DIVERGED = 5.0
"""A run whose worst ratio to the bounds (max of rms/0.02, max|e|/0.05, sat/0.05) reaches this has diverged
(max|e| >= 0.25 rad over the second half or saturated for a quarter of it)."""


def _agreement(samples: int, presets=("fat", "fat_paper")):
    study = load_study("single_link_rig_compare")
    ts = training_set(study, study.seed, samples)
    out = []
    for name in presets:
        table = load_toml(MODELS_DIR / (f"single_link_rig.{name}.toml" if name == "fat" else f"{name}.toml"))
        for delay in (0, 1):
            ratios, _ = run_ratios(table, ts, delay)
            for i, plant in enumerate(ts.plants):
                d = loop_decay(plant, table, ts=study.ts, delay=delay)
                out.append((name, delay, ts.names[i], d, float(ratios[i])))
    return out


def _check(rows):
    stable_but_diverged = [r for r in rows if r[3] > MARGIN and r[4] >= DIVERGED]
    unstable_but_tracks = [r for r in rows if r[3] < -MARGIN and r[4] <= 1.0]
    assert not stable_but_diverged, stable_but_diverged
    assert not unstable_but_tracks, unstable_but_tracks
    # the check has teeth: both verdicts occur (the paper's gains are unstable, the preset is not)
    assert any(r[3] > MARGIN for r in rows) and any(r[3] < -MARGIN for r in rows)


def test_analysis_agrees_with_the_campaign_on_a_few_samples():
    _check(_agreement(3))


@pytest.mark.slow
def test_analysis_agrees_with_the_campaign_on_the_compare_study():
    rows = _agreement(60)
    _check(rows)
    fat = [r for r in rows if r[0] == "fat"]
    # where the analysis sees no margin, say how often the run still tracked (printed for the README)
    print(f"fat: {sum(r[3] > MARGIN for r in fat)} of {len(fat)} runs stable with margin; "
          f"{sum(r[4] <= 1 for r in fat)} within the bounds")
