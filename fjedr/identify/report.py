"""The identification report: ``identification.json`` and ``report.html`` with measured-vs-simulated plots."""
from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np

from ..core.atomic import strict_json, write_text
from ..report.plot import pyplot

__all__ = ["write_report"]

_CSS = """body{font-family:system-ui,Helvetica,Arial,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45} table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right} th{background:#f3f3f3} td.l,th.l{text-align:left}
img{max-width:100%;height:auto;display:block;margin:.6em 0} .small{font-size:.85em;color:#555}"""


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _figures(val: dict, n: int) -> dict[str, str]:
    """Measured vs simulated outputs of the validation data, and the residual correlations (PNG, base64)."""

    plt = pyplot()
    t, y, yhat = np.asarray(val["time"]), np.asarray(val["y"]), np.asarray(val["yhat"])
    names = [f"theta[{i + 1}]" for i in range(n)] + [f"theta_m[{i + 1}]" for i in range(n)]
    figs = {}
    fig, axes = plt.subplots(2 * n, 1, figsize=(9, 2.2 * 2 * n), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, y[:, j], lw=0.8, label="measured")
        ax.plot(t, yhat[:, j], lw=0.8, ls="--", label=f"simulated (fit {val['fit_percent'][j]:.2f} %)")
        ax.set_ylabel(f"{names[j]} [rad]")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("validation data: measured and simulated (identified plant, initial state estimated)")
    fig.tight_layout()
    figs["outputs"] = _png(fig)
    plt.close(fig)
    corr = val["residuals"]
    lags, band = corr["lags"], corr["band95"]
    fig, axes = plt.subplots(2 * n, 2, figsize=(10, 2.2 * 2 * n), squeeze=False)
    for j in range(2 * n):
        ax = axes[j, 0]
        ax.stem(np.arange(lags + 1), corr["autocorrelation"][j], basefmt=" ")
        ax.axhspan(-band, band, color="#ddd")
        ax.set_ylabel(f"e {names[j]}")
        ax.set_title("autocorrelation of the residual" if j == 0 else "", fontsize=9)
        ax = axes[j, 1]
        for i, cc in enumerate(corr["cross_correlation_u"][j]):
            ax.plot(np.arange(-lags, lags + 1), cc, marker=".", lw=0.6, label=f"u[{i + 1}]")
        ax.axhspan(-band, band, color="#ddd")
        ax.set_title("cross-correlation residual / input" if j == 0 else "", fontsize=9)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("lag [samples]")
    axes[-1, 1].set_xlabel("lag [samples]")
    fig.tight_layout()
    figs["residuals"] = _png(fig)
    plt.close(fig)
    return figs


def write_report(result: dict, out_dir) -> Path:
    """Write ``identification.json`` (everything but the time series) and ``report.html`` into ``out_dir``.

    ``result``: the dictionary of :func:`fjedr.identify.run.run_identify`; its ``validation``
    entry holds the time series plotted (``time``, ``y``, ``yhat``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    val = result["validation"]
    data = {k: v for k, v in result.items() if k != "validation"}
    data["validation"] = {k: v for k, v in val.items() if k not in ("time", "y", "yhat")}
    clean, _ = strict_json(data)
    write_text(out / "identification.json", json.dumps(clean, indent=1, allow_nan=False) + "\n")
    imgs = _figures(val, result["n"])
    e = html.escape
    rows = "".join(
        f"<tr><td class=l>{e(k)}</td><td>{v['value']:.6g}</td><td>{v['sd']:.3g}</td><td>{v['ci95'][0]:.6g} &ndash; "
        f"{v['ci95'][1]:.6g}</td><td class=l>{e(v['unit'])}</td><td>{v['start']:.4g} ({e(v['start_from'])})</td></tr>"
        for k, v in result["combinations"].items())
    names = [f"theta[{i + 1}]" for i in range(result["n"])] + [f"theta_m[{i + 1}]" for i in range(result["n"])]
    fit_rows = "".join(f"<tr><td class=l>{e(nm)}</td><td>{fp:.3f}</td><td>{a:.0%}</td><td>{max(c):.0%}</td></tr>"
                       for nm, fp, a, c in zip(names, val["fit_percent"], val["residuals"]["auto_outside_band"],
                                               val["residuals"]["cross_outside_band"]))
    fixed = "".join(f"<li>{e(k)} = {e(str(v))}</li>" for k, v in result["fixed"].items())
    unid = "".join(f"<li>{e(x)}</li>" for x in result["not_identifiable"])
    plant = "".join(f"<tr><td class=l>{e(k)}</td><td class=l>{e(str(v))}</td></tr>" for k, v in result["plant"].items())
    page = f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>identification of {e(result['log'])}</title>
<style>{_CSS}</style></head><body>
<h1>Grey-box identification: {e(result['name'])}</h1>
<p>Log <code>{e(result['log'])}</code>, kind {e(result['kind'])}, {result['samples_fitted']} samples fitted at
Ts = {result['ts']:g} s; validation: {e(val['source'])}. Plant file: <code>{e(result['plant_file'])}</code>.</p>
<h2>Identified combinations (95 % intervals from the least-squares Jacobian)</h2>
<table><tr><th class=l>combination</th><th>value</th><th>sd</th><th>95 % interval</th><th class=l>unit</th>
<th>start (from)</th></tr>{rows}</table>
<p class=small>Solver: {e(result['solver']['status'])}; {result['solver']['nfev']} residual and
{result['solver']['njev']} Jacobian evaluations, {result['solver']['seconds']:.1f} s; noise levels per channel
{', '.join(f'{s:.3g}' for s in result['sigma'])} rad.</p>
<h2>Not identifiable from these signals, fixed by convention</h2><ul>{unid}</ul>
<p>Fixed values:</p><ul>{fixed}</ul>
<h2>Validation</h2>
<table><tr><th class=l>output</th><th>fit %</th><th>autocorr. lags outside 95 % band</th>
<th>cross-corr. lags outside band (worst input)</th></tr>{fit_rows}</table>
<img src="data:image/png;base64,{imgs['outputs']}" alt="measured and simulated outputs">
<img src="data:image/png;base64,{imgs['residuals']}" alt="residual correlations">
<h2>Written plant</h2><table>{plant}</table>
</body></html>
"""
    path = out / "report.html"
    write_text(path, page)
    return path
