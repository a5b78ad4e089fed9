"""Numbers quoted in README.md and docs/*.md are those the current code produces.

Each :class:`Quote` names a file, the quoted text with ``{field:format}`` placeholders
where the numbers stand, and the computation (:data:`SOURCES`) that gives the fields.
The test formats the text with the computed values, at the printed precision, and
requires it in the file (whitespace, including line breaks, is normalised).  A number
that changes with the code therefore fails here until the docs are updated.

To add a number: put a ``Quote`` in :data:`QUOTES` (and a source if none computes it
yet; a source is a function of no arguments returning a dict of fields, cached).
Sources that take minutes are marked ``slow`` (``pytest -m slow``); the non-slow ones
run the 20 s single-link experiments of the README (about 20 s of CPU in all).

Numbers that are not checked here are printed by the command shown next to them
(benchmark timings, which vary with the machine) or are inputs (model parameters,
bounds of the acceptance).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from fmu_fixtures import fmu_dir  # noqa: F401

REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Quote:
    file: str
    text: str
    source: str
    slow: bool = False


# ------------------------------------------------------------------------------------------------ sources
@functools.lru_cache(maxsize=None)
def _analysis(plant: str, controller: str):
    """``fjedr analyze --plant P --controller C`` (20 s, Ts = 10 ms, 50 points): (analysis, run)."""
    from fjedr.analysis import analyze
    from fjedr.core.params import load_plant

    return analyze(load_plant(plant), controller, stop_time=20.0, ts=0.01, points=50, return_result=True)


def _pct(x) -> float:
    return 100.0 * float(x)


def _run_fields(plant: str, controller: str) -> dict:
    """Per-joint run metrics (j1_rms, j1_max, j1_umax, j1_sat in %, ...) and the analysis' worst values."""
    a, res = _analysis(plant, controller)
    s = res.summary
    out = {}
    for i in range(len(s["rms_error"])):
        out.update({f"j{i + 1}_rms": s["rms_error"][i], f"j{i + 1}_max": s["max_abs_error"][i],
                    f"j{i + 1}_umax": s["max_abs_u"][i], f"j{i + 1}_sat": _pct(s["saturation_fraction_after_2s"][i])})
    out["sat_all"] = _pct(max(s["saturation_fraction"]))
    w = a["worst"]
    out.update(rho=w["spectral_radius"], max_re=w["max_real_eig"], verdict=a["verdict"],
               dm_ms=1e3 * w["dm_sampled"] if w.get("dm_sampled") is not None else math.nan)
    unstable = [p["t"] for p in a["points"] if p["spectral_radius"] is not None and p["spectral_radius"] >= 1]
    out["t_unstable"] = unstable[0] if unstable else math.nan
    return out


def _verdict_lines(plant: str, controller: str) -> dict:
    from fjedr.report.analysis_report import verdict_lines

    return {"lines": "\n".join(verdict_lines(_analysis(plant, controller)[0]))}


def _sup10(x: float, digits: int = 2) -> str:
    """3.8·10⁴ style (as the README prints powers of ten)."""
    e = int(math.floor(math.log10(abs(x))))
    sup = str(e).translate(str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹"))
    return f"{x / 10 ** e:.{digits - 1}f}·10{sup}"


def _paper_s_loop() -> dict:
    """K_D/D_i of the paper's gains on the rig (D_i = D/(rK), eq. 12) against pi/Ts."""
    from fjedr.core.params import load_plant
    from fjedr.core.presets import make_controller
    from fjedr.core.rigid import make_rigid

    plant = load_plant("single_link_rig")
    D_i = float(make_rigid(plant).D(np.zeros(1))[0, 0]) / (plant.joint.r[0] * plant.joint.K[0])
    K_D = float(make_controller("paper", plant, 0.01)[0].params.K_D[0])
    return {"D_i": D_i, "D_i_sup": _sup10(D_i), "ratio": K_D / D_i, "ratio_sup": _sup10(K_D / D_i),
            "nyquist": math.pi / 0.01}


def _metrics(summaries: list[dict], prefix: str) -> dict:
    """Worst over ``summaries`` per joint: {prefix}j1_rms, {prefix}j1_max, {prefix}j1_sat (%), ... and {prefix}all_*."""
    out = {}
    for key, name in (("rms_error", "rms"), ("max_abs_error", "max"), ("saturation_fraction_after_2s", "sat")):
        worst = np.max([s[key] for s in summaries], axis=0)
        scale = 100.0 if name == "sat" else 1.0
        for i, v in enumerate(worst):
            out[f"{prefix}j{i + 1}_{name}"] = scale * float(v)
        out[f"{prefix}all_{name}"] = scale * float(worst.max())
    return out


@functools.lru_cache(maxsize=None)
def _nominal(plant: str, controller: str = "fat") -> dict:
    """``fjedr simulate --plant P --controller C`` at delay 0 (fields d0_...) and delay 1 (d1_...)."""
    from fjedr.core.params import load_plant
    from fjedr.core.presets import make_controller
    from fjedr.sim.loop import simulate

    p = load_plant(plant)
    out = {}
    for delay in (0, 1):
        ctrl = make_controller(controller, p, 0.01)[0]
        out.update(_metrics([simulate(p, ctrl, stop_time=20.0, ts=0.01, delay=delay).summary], f"d{delay}_"))
    out["sat"] = max(out["d0_all_sat"], out["d1_all_sat"])
    return out


TWO_LINK_PRESETS = {"shipped": "two_link_planar", "observer": "tuning/two_link_planar.observer",
                    "joint": "tuning/two_link_planar.observer_joint"}
"""The two_link_planar presets of docs/robustness.md's |theta/phi| table (file stems under models/)."""


@functools.lru_cache(maxsize=None)
def _two_link_disturbance_gain() -> dict:
    """``fjedr.analysis.rest.disturbance_gain`` at 0.3, 1, 2.2, 3 Hz and ``loop_decay`` at delay 0 / 1, nominal two-link arm."""
    from fjedr.core.params import MODELS_DIR, load_plant, load_toml
    from fjedr.analysis.rest import disturbance_gain, loop_decay

    plant = load_plant("two_link_planar")
    out = {}
    for key, stem in TWO_LINK_PRESETS.items():
        table = dict(load_toml(MODELS_DIR / f"{stem}.fat.toml"))
        g = disturbance_gain(plant, table, [0.3, 1.0, 2.2, 3.0])
        for i, f in enumerate(("f03", "f1", "f22", "f3")):
            for j in range(2):
                out[f"{key}_{f}_j{j + 1}"] = float(g[i, j])
        for d in (0, 1):
            out[f"{key}_decay{d}"] = loop_decay(plant, table, delay=d)
    return out


@functools.lru_cache(maxsize=None)
def _robustness(plant: str, count: int = 20) -> dict:
    """``fjedr campaign --plant P --delay 0|1``: the worst of the nominal plant, ``count`` seeded +-20 % plants
    and the nominal plant with a constant phi = 10 % u_max (fields d0_..., d1_...)."""
    from fjedr.campaign import run_local
    from fjedr.campaign.study_file import robustness_study

    out = {}
    for delay in (0, 1):
        recs = run_local(robustness_study(plant, "fat", samples=count, rel=0.2, delay=delay))
        assert all(r["summary"] is not None for r in recs), [r.get("reason") for r in recs]
        out.update(_metrics([r["summary"] for r in recs], f"d{delay}_"))
    out["sat"] = max(out["d0_all_sat"], out["d1_all_sat"])
    return out


@functools.lru_cache(maxsize=None)
def _compare_counts(plant: str) -> dict:
    """``fjedr campaign <plant>_compare [--delay 1] [--seed 2]``: the model-free preset's runs within the bounds."""
    import dataclasses as dc

    from fjedr.campaign.study_file import load_study
    from fjedr.campaign.tuning import run_ratios, training_set
    from fjedr.core.params import MODELS_DIR, load_toml

    study = load_study(f"{plant}_compare")
    table = load_toml(MODELS_DIR / f"{plant}.fat.toml")
    out = {}
    for seed in (1, 2):
        ts = training_set(dc.replace(study, controllers=(("fat", "fat"),)), seed, study.samples_count)
        for delay in (0, 1):
            m, _ = run_ratios(table, ts, delay)
            out[f"d{delay}s{seed}"] = int((m <= 1.0).sum())
            out[f"p{delay}s{seed}"] = 100.0 * float((m <= 1.0).mean())
    return out


def _ablate_rows() -> dict:
    """``fjedr ablate --plant single_link_rig``: the shipped preset and its observer variants, nominal and with phi."""
    from fjedr.core.params import MODELS_DIR, load_plant, load_toml
    from fjedr.report.ablate import disturbed, run_variant

    plant = load_plant("single_link_rig")
    table = load_toml(MODELS_DIR / "single_link_rig.fat.toml")
    out = {}
    for tag, t, delay in (("s0", table, 0), ("s1", table, 1), ("nm", {**table, "Tm_hat": 0.0}, 0),
                          ("no", {**table, "tau_eta": 0.0, "Tm_hat": 0.0}, 0)):
        for sfx, pl in (("", plant), ("_phi", disturbed(plant))):
            sm = run_variant(pl, t, delay)
            out[f"{tag}{sfx}_rms"], out[f"{tag}{sfx}_max"] = sm["rms_error"][0], sm["max_abs_error"][0]
    return out


SOURCES = {
    "rig compare": lambda: _compare_counts("single_link_rig"),
    "quanser compare": lambda: _compare_counts("quanser_rotflex"),
    "rig ablate": _ablate_rows,
    "rig tuned": lambda: _run_fields("single_link_rig", "fat"),
    "rig paper": lambda: _run_fields("single_link_rig", "paper"),
    "rig paper verdict": lambda: _verdict_lines("single_link_rig", "paper"),
    "rig paper S-loop": _paper_s_loop,
    "rig priors": lambda: _nominal("single_link_rig", "fat_priors"),
    "rig nominal": lambda: _nominal("single_link_rig"),
    "quanser nominal": lambda: _nominal("quanser_rotflex"),
    "two_link nominal": lambda: _nominal("two_link_planar"),
    "arm3 nominal": lambda: _nominal("arm3"),
    "rig robustness": lambda: _robustness("single_link_rig"),
    "quanser robustness": lambda: _robustness("quanser_rotflex"),
    "two_link robustness": lambda: _robustness("two_link_planar"),
    "two_link disturbance gain": _two_link_disturbance_gain,
    "arm3 robustness, seeds 1-4": lambda: _robustness("arm3", count=4),
}

# ------------------------------------------------------------------------------------------------ quotes
_D = "{d0_j1_rms:.4f} / {d0_j1_max:.4f} · {d1_j1_rms:.4f} / {d1_j1_max:.4f}"   # one joint, delay 0 · delay 1
_TWO = ("rms j1/j2 {d0_j1_rms:.4f}/{d0_j2_rms:.4f}, max j1/j2 {d0_j1_max:.4f}/{d0_j2_max:.4f} · "
        "{d1_j1_rms:.4f}/{d1_j2_rms:.4f}, {d1_j1_max:.4f}/{d1_j2_max:.4f}")
_TWO_ROBUST = ("rms j1/j2 {d0_j1_rms:.4f}/{d0_j2_rms:.4f}, max j1/j2 {d0_j1_max:.4f}/{d0_j2_max:.4f} · "
               "rms {d1_j1_rms:.4f}/{d1_j2_rms:.4f}, max {d1_j1_max:.4f}/{d1_j2_max:.4f}")
_THREE = ("rms {d0_j1_rms:.4f}/{d0_j2_rms:.4f}/{d0_j3_rms:.4f}, max {d0_j1_max:.4f}/{d0_j2_max:.4f}/{d0_j3_max:.4f} · "
          "rms {d1_j1_rms:.4f}/{d1_j2_rms:.4f}/{d1_j3_rms:.4f}, max {d1_j1_max:.4f}/{d1_j2_max:.4f}/{d1_j3_max:.4f}")

QUOTES = (
    # README (its results table) and docs/results.md: the experiment of section 5 (fjedr reproduce)
    Quote("README.md", "| tuned, model-free (`models/single_link_rig.fat.toml`) | zero | {j1_rms:.4f} | {j1_max:.4f} | "
          "{j1_umax:.2f} | {j1_sat:.1f} % | sampled loop at Ts = 10 ms stable along the trajectory (max spectral "
          "radius {rho:.4f}) |", "rig tuned"),
    Quote("README.md", "| paper (eqs. 39–40, `models/fat_paper.toml`) | zero | {j1_rms:.4f} | {j1_max:.4f} | "
          "{j1_umax:.2f} | {j1_sat:.0f} % | unstable from t = {t_unstable:g} s: spectral radius {rho:.1f}, at samples "
          "where the command saturates |", "rig paper"),
    Quote("README.md", "| g_hat0, eta_hat0 from the nominal model | {d0_j1_rms:.4f} | {d0_j1_max:.4f} | – | "
          "{d0_j1_sat:.1f} % | – |", "rig priors"),
    Quote("docs/results.md", "the S-loop pole K_D/D_i is about {ratio_sup} rad/s (D_i = D/(rK) = {D_i_sup} s² for the "
          "rig's plausible values), far above the Nyquist frequency π/Ts = {nyquist:.0f} rad/s", "rig paper S-loop"),
    Quote("docs/results.md", "(rms {j1_rms:.2f} rad)", "rig paper"),
    # docs/results.md (moved from the README): all tuned presets, nominal and robustness, delay 0 · delay 1
    Quote("docs/results.md", "| `single_link_rig` (paper's) | off | " + _D + " |", "rig nominal"),
    Quote("docs/results.md", "| `quanser_rotflex` (paper's) | on (`regressor = \"desired\"`) | " + _D + " |",
          "quanser nominal"),
    Quote("docs/results.md", "| joint 2 (`\"desired\"`) | " + _TWO + " |", "two_link nominal", slow=True),
    Quote("docs/results.md", "checked like the others) | off | " + _THREE + " |", "arm3 nominal", slow=True),
    Quote("docs/results.md", "| " + _D.replace("j1_", "all_") + " | {sat:.0f} % |\n| `quanser_rotflex`", "rig robustness",
          slow=True),
    Quote("docs/results.md", _D.replace("j1_", "all_") + " | {sat:.0f} % |\n| `two_link_planar`", "quanser robustness",
          slow=True),
    Quote("docs/results.md", "| " + _TWO_ROBUST + " | {sat:.0f} % |", "two_link robustness", slow=True),
    Quote("docs/results.md", "seeds 1–4 only: " + _THREE, "arm3 robustness, seeds 1-4", slow=True),
    # docs/analysis.md
    Quote("docs/analysis.md", "{lines}", "rig paper verdict"),
    Quote("docs/analysis.md", "the verdict is \"{verdict}\", the continuous model's max Re(eig) is {max_re:.3g} 1/s, "
          "and the run has rms|e| {j1_rms:.4f} rad, max|e| {j1_max:.4f} rad over 10-20 s with {sat_all:.1f} % of the "
          "samples saturated", "rig tuned"),
    Quote("docs/analysis.md", "K_D/D_i = {ratio:.1e} rad/s far above pi/Ts = {nyquist:.0f} rad/s", "rig paper S-loop"),
    Quote("docs/analysis.md", "and a spectral radius of {rho:.1f}", "rig paper"),
    # docs/robustness.md: the compare studies (slow) and the observer's ablation
    Quote("docs/robustness.md", "| `fat` (model-free, η observer) | {d0s1} / 201 ({p0s1:.1f} %) | {d1s1} / 201 ({p1s1:.1f} %) | "
          "{d0s2} / 201 ({p0s2:.1f} %) | {d1s2} / 201 ({p1s2:.1f} %) |", "rig compare", slow=True),
    Quote("docs/robustness.md", "`fat` {p0s1:.1f} % / {p1s1:.1f} % (seed 1, delay 0 / 1), {p0s2:.1f} % / {p1s2:.1f} % (seed 2)",
          "quanser compare", slow=True),
    Quote("docs/robustness.md", "| as shipped | 0 | {s0_rms:.4f} / {s0_max:.4f} | yes | {s0_phi_rms:.4f} / {s0_phi_max:.4f} | yes |",
          "rig ablate"),
    Quote("docs/robustness.md", "| as shipped | 1 | {s1_rms:.4f} / {s1_max:.4f} | yes | {s1_phi_rms:.4f} / {s1_phi_max:.4f} | yes |",
          "rig ablate"),
    Quote("docs/robustness.md", "| no motor model (`Tm_hat = 0`) | 0 | {nm_rms:.4f} / {nm_max:.4f} | no | "
          "{nm_phi_rms:.4f} / {nm_phi_max:.4f} | no |", "rig ablate"),
    Quote("docs/robustness.md", "| no η observer (`tau_eta = 0`) | 0 | {no_rms:.4f} / {no_max:.4f} | yes | "
          "{no_phi_rms:.4f} / {no_phi_max:.4f} | no |", "rig ablate"),
    Quote("docs/robustness.md", "| shipped, no observer | {shipped_f03_j1:.4f} / {shipped_f03_j2:.4f} | {shipped_f1_j1:.4f} / {shipped_f1_j2:.4f} | {shipped_f22_j1:.4f} / {shipped_f22_j2:.4f} | {shipped_f3_j1:.4f} / {shipped_f3_j2:.4f} |", "two_link disturbance gain", slow=True),
    Quote("docs/robustness.md", "| η observer | {observer_f03_j1:.4f} / {observer_f03_j2:.4f} | {observer_f1_j1:.4f} / {observer_f1_j2:.4f} | {observer_f22_j1:.4f} / {observer_f22_j2:.4f} | {observer_f3_j1:.4f} / {observer_f3_j2:.4f} |", "two_link disturbance gain", slow=True),
    Quote("docs/robustness.md", "| η observer, per-joint gains | {joint_f03_j1:.4f} / {joint_f03_j2:.4f} | {joint_f1_j1:.4f} / {joint_f1_j2:.4f} | {joint_f22_j1:.4f} / {joint_f22_j2:.4f} | {joint_f3_j1:.4f} / {joint_f3_j2:.4f} |", "two_link disturbance gain", slow=True),
    Quote("docs/robustness.md", "| all within | {shipped_decay0:.2f} / {shipped_decay1:.2f} |", "two_link disturbance gain",
          slow=True),
    Quote("docs/robustness.md", "| seeds 6, 9 fail at delay 1 | {observer_decay0:.2f} / {observer_decay1:.2f} |",
          "two_link disturbance gain", slow=True),
    Quote("docs/robustness.md", "| all within | {joint_decay0:.2f} / {joint_decay1:.2f} |", "two_link disturbance gain",
          slow=True),
    # docs/cosim.md
    Quote("docs/cosim.md", "({j1_rms:.4f} / {j1_max:.4f} rad on the paper case)", "rig tuned"),
)
QUOTES += tuple(replace(q, file="docs/results.md") for q in QUOTES if q.file == "README.md")
"""docs/results.md repeats the README's results table: both copies are checked."""


def _norm(text: str) -> str:
    return " ".join(text.split())


@functools.lru_cache(maxsize=None)
def _fields(source: str) -> dict:
    return SOURCES[source]()


@pytest.mark.parametrize("quote", [pytest.param(q, marks=[pytest.mark.slow] if q.slow else [],
                                                id=f"{q.file}:{q.source}:{k}") for k, q in enumerate(QUOTES)])
def test_quoted_numbers_are_current(quote):
    expected = quote.text.format(**_fields(quote.source))
    doc = (REPO / quote.file).read_text(encoding="utf-8")
    assert _norm(expected) in _norm(doc), f"{quote.file} should say (from the current code):\n{expected}"


def test_every_quote_has_a_source_and_a_file():
    assert {q.source for q in QUOTES} <= set(SOURCES)
    assert all((REPO / q.file).is_file() for q in QUOTES)
    from string import Formatter

    assert all(any(f for _, f, _, _ in Formatter().parse(q.text)) for q in QUOTES), "a quote without a number"


# ------------------------------------------------------------------------------------------------ doc examples
def _python_blocks(md: str) -> list[str]:
    text = (REPO / md).read_text(encoding="utf-8")
    return [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]


def test_cosim_doc_python_example_runs(fmu_dir, tmp_path):
    """docs/cosim.md's Python example, as written, from a directory laid out as the repository after build-fmu."""
    import os
    import shutil
    import subprocess
    import sys

    from fjedr.fmi.ssp import build_loop_ssp

    pytest.importorskip("libcosimpy")
    (block,) = _python_blocks("docs/cosim.md")
    build = tmp_path / "build" / "fmu"
    build.mkdir(parents=True)
    for f in fmu_dir.glob("*.fmu"):
        shutil.copy(f, build / f.name)
    build_loop_ssp("single_link_rig", build, build / "fjedr_loop_single_link_rig.ssp")
    (tmp_path / "models").symlink_to(REPO / "models")
    code = block + "\nprint(res.summary['finite'], lib.summary['finite'], con.summary['finite'])\n"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.split()[-3:] == ["True", "True", "True"]
