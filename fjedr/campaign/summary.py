"""What a campaign writes from its results store: summary.json, campaign.csv, figures, index.html.

Per controller: the number of runs per status and the median, 95th percentile and
worst of the rms error, max error and saturation share after 2 s (worst joint of
each run, over the finished runs), with the worst run's sample.  The most
influential uncertain quantities are ranked by the absolute Spearman rank
correlation of their sampled value with the rms error (over the finished runs
of every controller, the largest of the controllers' values).
"""
from __future__ import annotations

import csv
import html
import json
from pathlib import Path

import numpy as np

from ..core.atomic import strict_json, write_text
from ..core.acceptance import BOUNDS
from .store import METRIC_COLUMNS

__all__ = ["controller_statistics", "influence", "write_outputs"]


def _finished(rows):
    return [r for r in rows if r["status"] in ("ok", "violation") and r["rms_error"] is not None]


def controller_statistics(rows: list[dict], labels: list[str]) -> dict:
    """Per controller: counts per status, and median / p95 / worst of each metric (rad, rad, share, V)."""
    out = {}
    for label in labels:
        mine = [r for r in rows if r["controller"] == label]
        fin = _finished(mine)
        st = {"runs": len(mine), **{s: sum(r["status"] == s for r in mine)
                                    for s in ("ok", "violation", "failed", "timeout", "lost")}}
        st["failures"] = st["failed"] + st["timeout"] + st["lost"]
        for key in METRIC_COLUMNS:
            vals = np.array([r[key] for r in fin], float)
            if vals.size:
                worst = fin[int(np.argmax(vals))]
                st[key] = {"median": float(np.median(vals)), "p95": float(np.percentile(vals, 95)),
                           "worst": float(vals.max()), "worst_sample": worst["sample_name"]}
            else:
                st[key] = None
        out[label] = st
    return out


def influence(rows: list[dict], dims: list[str], labels: list[str]) -> list[tuple[str, float]]:
    """Uncertain quantities ranked by max over controllers of |Spearman rho| (value vs rms error)."""
    from scipy.stats import spearmanr

    score = {}
    for d in dims:
        best = 0.0
        for label in labels:
            fin = [r for r in _finished(rows) if r["controller"] == label and isinstance(r["sampled"].get(d),
                                                                                       (int, float))]
            x = np.array([r["sampled"][d] for r in fin], float)
            y = np.array([r["rms_error"] for r in fin], float)
            if x.size >= 3 and np.ptp(x) > 0 and np.ptp(y) > 0:
                rho = spearmanr(x, y).statistic
                if np.isfinite(rho):
                    best = max(best, abs(float(rho)))
        score[d] = best
    return sorted(score.items(), key=lambda kv: -kv[1])


def _axes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(6, 3.6))


def _save(fig, ax, path) -> None:
    import matplotlib.pyplot as plt

    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ecdf_figure(rows, labels, key, xlabel, path, bound):
    fig, ax = _axes()
    for label in labels:
        v = np.sort([r[key] for r in _finished(rows) if r["controller"] == label])
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=f"{label} ({v.size} runs)")
    ax.axvline(bound, color="k", ls="--", lw=0.8, label="bound x relax")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("share of runs <= x")
    if key == "rms_error":
        ax.set_xscale("log")
    _save(fig, ax, path)


def _scatter_figure(rows, labels, dim, path, bound):
    fig, ax = _axes()
    for label in labels:
        fin = [r for r in _finished(rows) if r["controller"] == label and isinstance(r["sampled"].get(dim),
                                                                                   (int, float))]
        ax.plot([r["sampled"][dim] for r in fin], [r["rms_error"] for r in fin], ".", ms=3, label=label)
    ax.axhline(bound, color="k", ls="--", lw=0.8)
    ax.set_xlabel(dim)
    ax.set_ylabel("rms |e| over 10-20 s [rad]")
    ax.set_yscale("log")
    _save(fig, ax, path)


def _csv_text(rows, dims) -> str:
    import io

    buf = io.StringIO()
    fields = ["sample", "sample_name", "controller", "status", *METRIC_COLUMNS, *dims, "reason", "engine",
              "wall_time_s"]
    w = csv.DictWriter(buf, fieldnames=fields, restval="", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({**r, **r["sampled"]})
    return buf.getvalue()


def write_outputs(study, rows: list[dict], out: str | Path, figures: bool = True) -> dict:
    """Write summary.json, campaign.csv, the figures and index.html into ``out``; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    labels = [label for label, _ in study.controllers]
    dims = [d.name for d in study.dims]
    stats = controller_statistics(rows, labels)
    ranked = influence(rows, dims, labels) if dims else []
    summary = {
        "study": study.name, "source": study.source, "fingerprint": study.fingerprint(),
        "plant": study.plant_table["name"], "controllers": dict(study.controllers),
        "sampling": study.sampling, "seed": study.seed, "samples": len(study.samples()),
        "stop_time": study.stop_time, "ts": study.ts, "delay": study.delay,
        "bounds": BOUNDS, "relax": study.relax, "runs": len(rows),
        "units": {"rms_error": "rad", "max_abs_error": "rad", "saturation_fraction_after_2s": "1",
                  "max_abs_u": "V"},
        "per_controller": stats,
        "influence_spearman_abs_rho_vs_rms_error": [[d, s] for d, s in ranked],
    }
    write_text(out / "summary.json", json.dumps(strict_json(summary)[0], indent=1, allow_nan=False) + "\n")
    write_text(out / "campaign.csv", _csv_text(rows, dims))
    figs = []
    if figures and _finished(rows):
        fdir = out / "figures"
        fdir.mkdir(exist_ok=True)
        _ecdf_figure(rows, labels, "rms_error", "rms |e| over 10-20 s [rad] (worst joint)", fdir / "ecdf_rms_error.png",
                     study.relax * BOUNDS["rms_error"])
        _ecdf_figure(rows, labels, "saturation_fraction_after_2s", "share of samples saturated after 2 s",
                     fdir / "ecdf_saturation.png", study.relax * BOUNDS["saturation_fraction_after_2s"])
        figs = ["figures/ecdf_rms_error.png", "figures/ecdf_saturation.png"]
        for d, _ in ranked[:3]:
            name = "error_vs_" + "".join(c if c.isalnum() else "_" for c in d) + ".png"
            _scatter_figure(rows, labels, d, fdir / name, study.relax * BOUNDS["rms_error"])
            figs.append(f"figures/{name}")
    write_text(out / "index.html", _html(summary, figs))
    return summary


def _fmt(x, pct=False):
    if x is None:
        return "-"
    return f"{100 * x:.1f} %" if pct else f"{x:.4g}"


def _html(summary: dict, figs: list[str]) -> str:
    e = html.escape
    head = ("<tr><th>controller</th><th>runs</th><th>ok</th><th>violation</th><th>failed / timeout / lost</th>"
            "<th>rms |e| median / p95 / worst [rad]</th><th>max |e| worst [rad]</th>"
            "<th>saturated after 2 s: median / worst</th><th>worst sample</th></tr>")
    body = []
    for label, st in summary["per_controller"].items():
        rms, mx, sat = st["rms_error"], st["max_abs_error"], st["saturation_fraction_after_2s"]
        body.append(
            f"<tr><td>{e(label)}</td><td>{st['runs']}</td><td>{st['ok']}</td><td>{st['violation']}</td>"
            f"<td>{st['failed']} / {st['timeout']} / {st['lost']}</td>"
            f"<td>{_fmt(rms and rms['median'])} / {_fmt(rms and rms['p95'])} / {_fmt(rms and rms['worst'])}</td>"
            f"<td>{_fmt(mx and mx['worst'])}</td>"
            f"<td>{_fmt(sat and sat['median'], True)} / {_fmt(sat and sat['worst'], True)}</td>"
            f"<td>{e(str(rms and rms['worst_sample']))}</td></tr>")
    infl = "".join(f"<li>{e(d)}: |rho| = {s:.2f}</li>" for d, s in summary["influence_spearman_abs_rho_vs_rms_error"][:8])
    imgs = "".join(f'<figure><img src="{e(f)}" alt="{e(f)}"></figure>' for f in figs)
    bounds = ", ".join(f"{k} <= {v * summary['relax']:g}" for k, v in summary["bounds"].items())
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{e(summary['study'])}</title>"
            "<style>body{font-family:sans-serif;max-width:70em;margin:auto}table{border-collapse:collapse}"
            "td,th{border:1px solid #ccc;padding:3px 6px}img{max-width:100%}</style></head><body>"
            f"<h1>Campaign {e(summary['study'])}</h1><p>plant {e(summary['plant'])}, {summary['samples']} samples "
            f"({e(summary['sampling'])}, seed {summary['seed']}), {summary['runs']} runs of {summary['stop_time']:g} s "
            f"at Ts = {summary['ts']:g} s; bounds (worst joint, errors over the second half): {e(bounds)}</p>"
            f"<table>{head}{''.join(body)}</table><h2>Most influential uncertain quantities</h2>"
            f"<p>|Spearman rank correlation| of the sampled value with the rms error</p><ul>{infl}</ul>{imgs}"
            "</body></html>\n")
