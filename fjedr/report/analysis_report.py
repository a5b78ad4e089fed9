"""Figures and the HTML report of a linearised analysis (:func:`fjedr.analysis.analyze`).

:func:`write_report` writes into ``out_dir``:

* ``report.html`` -- self-contained (figures embedded as base64 PNG, no external
  scripts, styles or fonts), readable offline;
* ``analysis.json`` -- the analysis as strict JSON (non-finite numbers become
  ``null``: an infinite margin, or a margin of a loop that is not stable);
* ``fig_*.png`` -- the same figures as files.

Every time plot shades the samples where the unclipped command exceeds u_max
(the linear models do not hold there).
"""
from __future__ import annotations

import base64
import html
import io
import json
import math
from pathlib import Path

import numpy as np

from ..analysis import to_jsonable
from ..core.atomic import write_bytes, write_text
from .plot import pyplot as _plt, shade_saturation
from ..analysis.frequency import worst_point_responses

__all__ = ["write_report", "figures", "verdict_lines", "run_stability"]

_SAT_LABEL = "|u| > u_max (linear model not valid)"


def _shade(ax, segments, label=True):
    shade_saturation(ax, segments, _SAT_LABEL if label else False)


def _col(points, key):
    return np.array([np.nan if p.get(key) is None else p[key] for p in points], float)


def _time_figure(plt, t, y, segs, label, ylabel, title, *, limit, color):
    """One quantity along the run, saturated segments shaded, its stability limit as a line."""
    fig, ax = plt.subplots(figsize=(8, 3.2))
    _shade(ax, segs)
    ax.plot(t, y, "o-", ms=3, color=color, label=label)
    ax.axhline(limit, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def figures(analysis: dict, run_result=None) -> dict:
    """Matplotlib figures of an analysis: name -> Figure.

    ``eigs`` (max Re(eig) of the continuous model), ``rho`` (spectral radius of the
    sampled loop), ``margins`` (gain, phase, delay margins and Ms, continuous and
    sampled), ``bode`` (L at the Bode points), ``poles`` (eigenvalue maps, s- and
    z-plane, colour = time), ``nyquist`` and ``sensitivity`` (L, |S|, |T| at the
    point of the largest spectral radius), and with a run ``run`` (tracking and
    command).
    """
    plt = _plt()
    pts = analysis["points"]
    t = _col(pts, "t")
    segs = analysis["saturation"]["segments"]
    ts = analysis["ts"]
    figs = {}

    figs["eigs"] = _time_figure(plt, t, _col(pts, "max_real_eig"), segs, "max Re(eig), continuous model",
                                "max Re(eig) [1/s]", "Frozen-time closed-loop eigenvalues (continuous model)",
                                limit=0.0, color="C0")
    figs["rho"] = _time_figure(plt, t, _col(pts, "spectral_radius"), segs,
                               f"spectral radius, sampled loop (Ts = {ts * 1e3:g} ms)", "spectral radius",
                               "Sampled-data loop: ZOH plant with the discrete controller step", limit=1.0,
                               color="C3")

    figs["margins"] = _margins_figure(plt, pts, t, segs, ts)
    bode = analysis.get("bode") or []
    if bode:
        figs["bode"] = _bode_figure(plt, bode, ts)

    figs.update(_pole_figures(plt, analysis))
    figs.update(_frequency_figures(plt, analysis))

    if run_result is not None:
        figs["run"] = _run_figure(plt, run_result, analysis["n"], segs)
    return figs


def _margins_figure(plt, pts: list, t: np.ndarray, segs: list, ts: float):
    """Gain, phase and delay margins and Ms along the run, continuous model and sampled loop."""
    fig, axs = plt.subplots(2, 2, figsize=(9, 5.5), sharex=True)
    gm_ct = 20 * np.log10(_col(pts, "gm"))
    gm_dt = 20 * np.log10(_col(pts, "gm_sampled"))
    specs = [
        (axs[0, 0], gm_ct, gm_dt, "gain margin [dB]", None),
        (axs[0, 1], _col(pts, "pm"), _col(pts, "pm_sampled"), "phase margin [deg]", None),
        (axs[1, 0], 1e3 * _col(pts, "dm"), 1e3 * _col(pts, "dm_sampled"), "delay margin [ms]", 1e3 * ts / 2),
        (axs[1, 1], _col(pts, "Ms"), _col(pts, "Ms_sampled"), "sensitivity peak Ms", None),
    ]
    for i, (ax, a, b, lab, ref) in enumerate(specs):
        _shade(ax, segs, label=(i == 0))
        ax.plot(t, a, "o-", ms=3, label="continuous model")
        ax.plot(t, b, "s--", ms=3, label="sampled loop")
        if ref is not None:
            ax.axhline(ref, color="k", lw=0.8, ls=":", label="Ts/2 (ZOH lag)")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    for ax in axs[1]:
        ax.set_xlabel("t [s]")
    axs[0, 0].legend(loc="best", fontsize=7)
    axs[1, 0].legend(loc="best", fontsize=7)
    fig.suptitle("Loop broken at the plant voltage input (missing points: loop not stable there)", fontsize=10)
    fig.tight_layout()
    return fig


def _bode_figure(plt, bode: list, ts: float):
    """L = -K P at the Bode points, continuous and sampled."""
    fig, axs = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for i, b in enumerate(bode):
        lab = f"t = {b['t']:.3g} s" + (" (saturated)" if b.get("saturated") else "")
        for j in range(len(b["mag"])):
            jl = f", joint {j + 1}" if len(b["mag"]) > 1 else ""
            w = np.asarray(b["omega"])
            axs[0].semilogx(w, 20 * np.log10(np.asarray(b["mag"][j])), color=f"C{i}",
                            label=lab + jl + " continuous")
            axs[1].semilogx(w, np.asarray(b["phase_deg"][j]), color=f"C{i}")
            wd = np.asarray(b["omega_sampled"])
            axs[0].semilogx(wd, 20 * np.log10(np.asarray(b["mag_sampled"][j])), color=f"C{i}", ls="--",
                            label=lab + jl + " sampled")
            axs[1].semilogx(wd, np.asarray(b["phase_deg_sampled"][j]), color=f"C{i}", ls="--")
    axs[0].axhline(0.0, color="k", lw=0.8)
    for k in range(-3, 3):
        axs[1].axhline(-180.0 + 360.0 * k, color="k", lw=0.5, ls=":")
    axs[1].set_ylim(*_phase_limits(bode))
    axs[0].axvline(math.pi / ts, color="grey", lw=0.8, ls=":")
    axs[1].axvline(math.pi / ts, color="grey", lw=0.8, ls=":")
    axs[0].set_ylabel("|L| [dB]")
    axs[1].set_ylabel("arg L [deg]")
    axs[1].set_xlabel("omega [rad/s]  (dotted: Nyquist frequency pi/Ts)")
    axs[0].set_title("Loop transfer L = -K P at the plant voltage input (loop-at-a-time diagonal)")
    axs[0].legend(loc="best", fontsize=7)
    for ax in axs:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def _run_figure(plt, run_result, n: int, segs: list):
    """The analysed run: tracking and command, saturated segments shaded."""
    tr = run_result.time
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for j in range(n):
        _shade(axs[0], segs, label=(j == 0))
        axs[0].plot(tr, run_result.columns[f"theta[{j + 1}]"], color=f"C{j}", label=f"theta[{j + 1}]")
        if f"theta_d[{j + 1}]" in run_result.columns:
            axs[0].plot(tr, run_result.columns[f"theta_d[{j + 1}]"], color=f"C{j}", ls="--",
                        label=f"theta_d[{j + 1}]")
        _shade(axs[1], segs, label=False)
        key = f"u_unsat[{j + 1}]" if f"u_unsat[{j + 1}]" in run_result.columns else f"u[{j + 1}]"
        uu = run_result.columns[key]
        axs[1].plot(tr, run_result.columns[f"u_applied[{j + 1}]"], color=f"C{j}", label=f"u_applied[{j + 1}]")
        umax = float(np.max(np.abs(run_result.columns[f"u_applied[{j + 1}]"])))
        lim = max(umax, 1e-9)
        if np.max(np.abs(uu)) > lim * (1 + 1e-9):
            axs[1].plot(tr, np.clip(uu, -3 * lim, 3 * lim), color=f"C{j}", ls=":", lw=0.8,
                        label=f"{key} (clipped to +-3 u_max for display)")
    axs[0].set_ylabel("angle [rad]")
    axs[1].set_ylabel("voltage [V]")
    axs[1].set_xlabel("t [s]")
    axs[0].set_title("The analysed run")
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return fig


def _pole_figures(plt, analysis: dict) -> dict:
    """``poles``: closed-loop eigenvalues at every point, s-plane and z-plane, colour = time, x = saturated."""
    pts = [p for p in analysis["points"] if p.get("eigs")]
    if not pts:
        return {}
    import matplotlib.colors as mcolors

    t0, t1 = pts[0]["t"], max(pts[-1]["t"], pts[0]["t"] + 1e-9)
    norm = mcolors.Normalize(t0, t1)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.4))
    for ax, key in zip(axs, ("eigs", "eigs_sampled")):
        for sat, marker in ((False, "o"), (True, "x")):
            sel = [p for p in pts if p["saturated"] == sat]
            if not sel:
                continue
            e = np.array([v for p in sel for v in p[key]], float).reshape(-1, 2)
            c = np.concatenate([np.full(len(p[key]), p["t"]) for p in sel])
            sc = ax.scatter(e[:, 0], e[:, 1], c=c, cmap="viridis", norm=norm, s=12, marker=marker,
                            label="saturated sample" if sat else "unsaturated sample")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axs[0].axvline(0.0, color="k", lw=0.8)
    axs[0].set_xscale("symlog", linthresh=1.0)
    axs[0].set_xlabel("Re(s) [1/s] (symlog)")
    axs[0].set_ylabel("Im(s) [rad/s]")
    axs[0].set_title("Continuous model, frozen time", fontsize=9)
    th = np.linspace(0, 2 * np.pi, 400)
    axs[1].plot(np.cos(th), np.sin(th), "k", lw=0.8)
    axs[1].set_aspect("equal", adjustable="datalim")
    axs[1].set_xlabel("Re(z)")
    axs[1].set_ylabel("Im(z)")
    axs[1].set_title(f"Sampled loop (Ts = {analysis['ts'] * 1e3:g} ms), unit circle", fontsize=9)
    fig.colorbar(sc, ax=axs, label="t [s]", shrink=0.9)
    fig.suptitle("Closed-loop eigenvalues along the run (colour = time of the analysis point)", fontsize=10)
    return {"poles": fig}


def _frequency_figures(plt, analysis: dict) -> dict:
    """``nyquist`` and ``sensitivity`` (|S|, |T|) of L at the point of the largest spectral radius."""

    r = worst_point_responses(analysis)
    if r is None:
        return {}
    n = analysis["n"]
    where = f"at t = {r['t']:.3g} s (largest spectral radius)"
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    for which, style in (("continuous", "-"), ("sampled", "--")):
        L = r[which]["L"]
        for j in range(n):
            z = L[:, j, j]
            jl = f" L[{j + 1},{j + 1}]" if n > 1 else ""
            line, = ax.plot(z.real, z.imag, style, color=f"C{j}", lw=1.0, label=f"{which}{jl}")
            ax.plot(z.real, -z.imag, style, color=line.get_color(), lw=0.5, alpha=0.5)
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="grey", lw=0.6, ls=":", label="|L| = 1")
    ax.plot([-1], [0], "r+", ms=12, mew=2, label="-1")
    ax.set_xlim(-3, 3)
    ax.set_ylim(-3, 3)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    ax.set_title(f"Nyquist plot of L = -K P {where}\n(zoomed to |Re|, |Im| <= 3; thin: negative frequencies)",
                 fontsize=9)
    fig.tight_layout()
    out = {"nyquist": fig}

    fig, ax = plt.subplots(figsize=(8, 4))
    for which, style in (("continuous", "-"), ("sampled", "--")):
        w, S, T = (r[which][k] for k in ("omega", "S", "T"))
        ax.semilogx(w, 20 * np.log10(S), style, color="C0", label=f"|S| {which} (peak {S.max():.3g})")
        ax.semilogx(w, 20 * np.log10(T), style, color="C1", label=f"|T| {which} (peak {T.max():.3g})")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axvline(math.pi / r["ts"], color="grey", lw=0.8, ls=":")
    ax.set_xlabel("omega [rad/s]  (dotted: Nyquist frequency pi/Ts)")
    ax.set_ylabel("[dB]" + (" (largest singular value)" if n > 1 else ""))
    ax.set_title(f"S = (I + L)^-1 and T = I - S at the plant voltage input, {where}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    out["sensitivity"] = fig
    return out


def _phase_limits(bode):
    vals = []
    for b in bode:
        for key in ("phase_deg", "phase_deg_sampled"):
            for arr in b[key]:
                a = np.asarray(arr, float)
                vals.append(a[np.isfinite(a)])
    v = np.concatenate(vals) if vals else np.array([-180.0])
    lo, hi = np.percentile(v, [1, 99]) if v.size else (-360, 0)
    return float(min(lo, -190.0) - 10), float(max(hi, -170.0) + 10)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def _fmt(x, spec="{:.4g}", unit=""):
    if x is None:
        return "&ndash;"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float, np.floating)):
        x = float(x)
        if math.isnan(x):
            return "&ndash;"
        if math.isinf(x):
            return "&infin;"
        return spec.format(x) + (f" {unit}" if unit else "")
    return html.escape(str(x))


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;max-width:1000px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.5em;margin-bottom:.2em} h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em} td,th{border:1px solid #ccc;padding:.25em .6em;
text-align:right} th{background:#f3f3f3} td.l,th.l{text-align:left}
.verdict{font-size:1.1em;padding:.6em .9em;border-radius:4px;margin:.8em 0}
.stable{background:#e2f0d9} .marginal{background:#fff2cc} .unstable{background:#f8cbad}
img{max-width:100%;height:auto;display:block;margin:.6em 0} .small{font-size:.85em;color:#555}
tr.sat td{background:#fbe5d6}
"""


def write_report(analysis: dict, run_result, out_dir) -> Path:
    """Write ``report.html``, ``analysis.json`` and ``fig_*.png`` into ``out_dir``.

    Parameters
    ----------
    analysis : dict
        From :func:`fjedr.analysis.analyze`.
    run_result : fjedr.sim.loop.Result or None
        The analysed run (``analyze(..., return_result=True)``); adds the run figure.
    out_dir : str or Path
        Created if missing.

    Returns
    -------
    Path of ``report.html``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = to_jsonable(analysis)
    write_text(out / "analysis.json", json.dumps(data, indent=1, allow_nan=False) + "\n")
    plt = _plt()
    figs = figures(analysis, run_result)
    imgs = {}
    for name, fig in figs.items():
        png = _png(fig)
        write_bytes(out / f"fig_{name}.png", png)
        imgs[name] = base64.b64encode(png).decode("ascii")
        plt.close(fig)
    path = out / "report.html"
    write_text(path, _html(analysis, imgs))
    return path


def _img(imgs, name, alt):
    if name not in imgs:
        return ""
    return f'<img src="data:image/png;base64,{imgs[name]}" alt="{html.escape(alt)}">'


def _html(a: dict, imgs: dict) -> str:
    e = html.escape
    w = a["worst"]
    sat = a["saturation"]
    cls = a.get("verdict_class", "stable")
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>Linearised analysis: {e(a['plant'])} / {e(str(a['controller']))}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>Linearised checks of the closed loop: {e(a['plant'])} / {e(str(a['controller']))}</h1>",
        f"<p class='small'>n = {a['n']} joint(s), controller kind {e(a['controller_kind'])}, "
        f"Ts = {a['ts'] * 1e3:g} ms, run of {a['stop_time']:g} s, {len(a['points'])} analysis points, "
        f"{a.get('delay', 0)} sample(s) of command delay in the run and the sampled loop.</p>",
        f"<div class='verdict {cls}'><b>Verdict:</b> {e(a['verdict'])}</div>",
        *(["<p>Why:</p><ul>"] + [f"<li>{e(x)}</li>" for x in a.get("verdict_reasons") or []] + ["</ul>"]
          if a.get("verdict_reasons") else []),
        f"<p>Continuous model: {e(a['verdict_continuous'])}.<br>"
        f"Run: {e(run_stability(a['run']))}; "
        f"the verdict {'agrees' if a['run']['agrees_with_verdict'] else '<b>disagrees</b>'} with it; "
        + (f"tracking {'within' if a['run']['tracks'] else '<b>outside</b>'} the bounds "
           f"({e(a['run']['tracking_rule'])}). " if "tracks" in a["run"] else "") +
        f"Saturated samples: {sat['fraction']:.1%} of the run ({sat['points_saturated']} of "
        f"{len(a['points'])} analysis points).</p>",
        "<h2>Worst values along the trajectory</h2><table>",
        "<tr><th class='l'></th><th>continuous model</th><th>sampled loop</th></tr>",
        f"<tr><td class='l'>max Re(eig) [1/s] / spectral radius</td><td>{_fmt(w['max_real_eig'])}</td>"
        f"<td>{_fmt(w['spectral_radius'])} (t = {_fmt(w['t_max_spectral_radius'], '{:.3g}')} s)</td></tr>",
        f"<tr><td class='l'>gain margin [dB]</td><td>{_fmt(w['gm_db'], '{:.3g}')}</td>"
        f"<td>{_fmt(w['gm_db_sampled'], '{:.3g}')}</td></tr>",
        f"<tr><td class='l'>phase margin [deg]</td><td>{_fmt(w['pm'], '{:.3g}')}</td>"
        f"<td>{_fmt(w['pm_sampled'], '{:.3g}')}</td></tr>",
        f"<tr><td class='l'>delay margin [ms]</td><td>{_fmt(None if w['dm'] is None else 1e3 * w['dm'], '{:.3g}')}</td>"
        f"<td>{_fmt(None if w['dm_sampled'] is None else 1e3 * w['dm_sampled'], '{:.3g}')}</td></tr>",
        f"<tr><td class='l'>sensitivity peak Ms</td><td>{_fmt(w['Ms'], '{:.3g}')}</td>"
        f"<td>{_fmt(w['Ms_sampled'], '{:.3g}')}</td></tr>",
        "</table>",
        "<p class='small'>Margins are those of the loop broken at the plant voltage input, L = -K P "
        "(loop-at-a-time for n &gt; 1); they are left out at points where that loop is not stable. "
        f"The continuous model ignores the zero-order hold, a lag of Ts/2 = {a['ts'] * 500:g} ms, which its "
        "delay margin must exceed.</p>",
        "<h2>Eigenvalues and spectral radius</h2>",
        _img(imgs, "eigs", "max real part of the closed-loop eigenvalues vs time"),
        _img(imgs, "rho", "spectral radius of the sampled loop vs time"),
        "<h2>Margins</h2>", _img(imgs, "margins", "gain, phase and delay margins and Ms vs time"),
        "<h2>Bode plots of L</h2>", _img(imgs, "bode", "Bode plots of the loop transfer at three times"),
        "<h2>Pole maps</h2>", _img(imgs, "poles", "closed-loop eigenvalues in the s- and z-plane, colour = time"),
        "<h2>Nyquist plot and sensitivities at the worst point</h2>",
        _img(imgs, "nyquist", "Nyquist plot of the loop transfer at the point of the largest spectral radius"),
        _img(imgs, "sensitivity", "magnitude of S and T at the point of the largest spectral radius"),
    ]
    if "run" in imgs:
        parts += ["<h2>The run</h2>", _img(imgs, "run", "tracking and command of the run")]
    parts += _paper_html(a)
    parts += _fmu_html(a)
    m = a["model"]
    parts += ["<h2>Modelling choices</h2><ul>"]
    for k, v in m.items():
        parts.append(f"<li><b>{e(k)}</b>: {e(json.dumps(to_jsonable(v)) if not isinstance(v, str) else v)}</li>")
    parts.append("</ul>")
    parts += ["<h2>Per point</h2><details><summary>table of all analysis points</summary><table>",
              "<tr><th>t [s]</th><th>max Re(eig)</th><th>spectral radius</th><th>GM [dB]</th><th>PM [deg]</th>"
              "<th>DM [ms]</th><th>Ms</th><th>GM sampled [dB]</th><th>PM sampled</th><th>DM sampled [ms]</th>"
              "<th>Ms sampled</th><th>saturated</th></tr>"]
    for p in a["points"]:
        gmd = (20 * math.log10(p["gm_sampled"]) if p["gm_sampled"] is not None and np.isfinite(p["gm_sampled"])
               and p["gm_sampled"] > 0 else p["gm_sampled"])
        parts.append(
            f"<tr class='{'sat' if p['saturated'] else ''}'><td>{p['t']:.3g}</td><td>{_fmt(p['max_real_eig'])}</td>"
            f"<td>{_fmt(p['spectral_radius'])}</td><td>{_fmt(p['gm_db'], '{:.3g}')}</td>"
            f"<td>{_fmt(p['pm'], '{:.3g}')}</td><td>{_fmt(1e3 * p['dm'], '{:.3g}')}</td><td>{_fmt(p['Ms'], '{:.3g}')}</td>"
            f"<td>{_fmt(gmd, '{:.3g}')}</td><td>{_fmt(p['pm_sampled'], '{:.3g}')}</td>"
            f"<td>{_fmt(1e3 * p['dm_sampled'], '{:.3g}')}</td><td>{_fmt(p['Ms_sampled'], '{:.3g}')}</td>"
            f"<td>{'yes' if p['saturated'] else ''}</td></tr>")
    parts.append("</table></details>")
    tm = a.get("timing_s", {})
    parts.append(f"<p class='small'>Analysis time {_fmt(tm.get('total'), '{:.3g}')} s (run "
                 f"{_fmt(tm.get('run'), '{:.3g}')} s). Data: analysis.json next to this file.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _fmu_html(a: dict) -> list[str]:
    e = html.escape
    fc = a.get("fmu_check")
    if not fc:
        return []
    out = ["<h2>Cross-check of the plant linearisation against the plant FMU</h2>"]
    if fc.get("skipped"):
        return out + [f"<p>Skipped: {e(fc['skipped'])}.</p>"]
    cls = "stable" if fc["passes"] else "unstable"
    out.append(f"<div class='verdict {cls}'>FMU {e(Path(fc['fmu']).name)}: largest entry-wise relative "
               f"disagreement {fc['max_rel']:.3g} (tolerance {fc['tolerance']:g}, floor {fc['floor']:g} max|J|): "
               f"{'agrees' if fc['passes'] else '<b>disagrees</b>'}.</div>")
    out.append("<table><tr><th>where</th><th>t [s]</th><th>check: Phi</th><th>check: Gamma</th>"
               "<th>frozen ZOH vs one doStep: Phi</th><th>Gamma</th><th>FMU Ts step vs fine: Phi</th>"
               "<th>Gamma</th></tr>")
    for c in fc["checks"]:
        chk = c.get("along_vs_fmu_fine", c["frozen_vs_fmu"])
        fine = c.get("fmu_vs_fmu_fine")
        out.append(
            f"<tr><td class='l'>{e(c['where'])}</td><td>{c['t']:.3g}</td><td>{_fmt(chk['Phi']['max'], '{:.2e}')}</td>"
            f"<td>{_fmt(chk['Gamma']['max'], '{:.2e}')}</td><td>{_fmt(c['frozen_vs_fmu']['Phi']['max'], '{:.2e}')}</td>"
            f"<td>{_fmt(c['frozen_vs_fmu']['Gamma']['max'], '{:.2e}')}</td>"
            f"<td>{_fmt(None if fine is None else fine['Phi']['max'], '{:.2e}')}</td>"
            f"<td>{_fmt(None if fine is None else fine['Gamma']['max'], '{:.2e}')}</td></tr>")
    out.append("</table>")
    if fc.get("points_note"):
        out.append(f"<p>{e(fc['points_note'])}.</p>")
    out.append(f"<p class='small'>Check: {e(fc['criterion'])}. At rest the step does not move the state, so the "
               "ZOH at the point is the step's Jacobian. Away from rest the ZOH at the sample's state (the "
               "analysis's sampled plant) differs from the step's Jacobian by how much the linearisation changes "
               "along the {a['ts'] * 1e3:g} ms step: that column measures the frozen-point approximation, not an error of the "
               "linearisation. The last columns are the FMU integrator's own discretisation error at Ts.</p>")
    return out


def _paper_html(a: dict) -> list[str]:
    e = html.escape
    pc = a.get("paper_conditions")
    if not pc:
        return ["<h2>The paper's conditions</h2>",
                f"<p>{e(a.get('paper_conditions_note', 'not applicable'))}.</p>"]
    ap = pc["approximation"]
    rows = [
        ("P of (27) positive definite, condition (28)", _fmt(pc["P_positive_definite"])
         + f" (K_D Kb_hat alpha = {', '.join(f'{x:.4g}' for x in pc['condition_28']['K_D*Kb_hat*alpha'])})"),
        ("lambda_min(P)", _fmt(pc["lambda_min_P"])),
        ("lambda_min(A), lambda_max(A) over the run", f"{_fmt(pc['lambda_min_A'])}, {_fmt(pc['lambda_max_A'])}"),
        ("delta of (32)", _fmt(pc["delta"])),
        ("sup |eps_1| (residual of (14))", _fmt(ap["sup_eps_1"])),
        ("sup |eps_eta| [V]", _fmt(ap["sup_eps_eta"])),
        ("R^2 of the best fit of eta on z(t)", _fmt(ap["eta_fit_r2"], "{:.3f}")),
        ("ultimate bound (38) on |[S; e_theta]|", _fmt(pc["bound_38"])),
        ("reached in the run (max over the second half)", _fmt(pc["run_ultimate_norm_S_e_theta"])),
    ]
    out = ["<h2>The paper's conditions for these gains and this plant</h2><table>"]
    out += [f"<tr><td class='l'>{e(k)}</td><td class='l'>{v}</td></tr>" for k, v in rows]
    out.append("</table>")
    if pc.get("bound_38_note"):
        out.append(f"<p>{e(pc['bound_38_note'])}.</p>")
    out.append(f"<p class='small'>{e(ap['method'])}; eps_1 = -(eps_D dv + eps_C v + eps_g).</p>")
    out.append("<h3>Assumptions the run violates</h3><ul>")
    out += [f"<li><b>{e(v['what'])}</b>: {e(v['detail'])}</li>" for v in pc["violations"]]
    out.append("</ul>")
    return out


def run_stability(run: dict) -> str:
    """Whether the analysed run counts as stable, with the number that decides it against the rule.

    "stable: max|e| 0.0125 rad over the second half meets the rule (...)" or "not stable:
    max|e| 1.57 rad ... breaks the rule (...)"; a run with non-finite states says so.
    """
    rule = run["stable_rule"]
    if not run.get("finite", True):
        return f"not stable: the states are not finite (rule for a stable run: {rule})"
    got = f"max|e| {max(run['max_abs_error']):.3g} rad over the second half"
    return f"stable: {got} meets the rule ({rule})" if run["stable"] else \
        f"not stable: {got} breaks the rule ({rule})"


def verdict_lines(a: dict) -> list[str]:
    """A few lines that say what the analysis found (printed by :func:`fjedr.cli.analyze.cmd_analyze`)."""
    r = a["run"]
    lines = [a["verdict"], a["verdict_continuous"]]
    lines.append(f"run: rms|e| {max(r['rms_error']):.3g} rad, max|e| {max(r['max_abs_error']):.3g} rad over the "
                 f"second half, saturated {max(r['saturation_fraction']):.1%} of the samples: "
                 f"{'tracks' if r.get('tracks') else 'does not track'} ({r.get('tracking_rule', '')}); "
                 f"{run_stability(r)}; the verdict {'agrees' if r['agrees_with_verdict'] else 'DISAGREES'}")
    lines += [f"  because {x}" for x in a.get("verdict_reasons") or []]
    fc = a.get("fmu_check")
    if fc:
        if fc.get("skipped"):
            lines.append(f"FMU cross-check skipped: {fc['skipped']}")
        else:
            lines.append(f"FMU cross-check ({Path(fc['fmu']).name}): linearisation vs FMU step Jacobian, largest "
                         f"entry-wise relative disagreement {fc['max_rel']:.3g} (tolerance {fc['tolerance']:g}): "
                         f"{'agrees' if fc['passes'] else 'DISAGREES'}; frozen-point ZOH vs one doStep "
                         f"{fc['frozen_point_max_rel']:.3g}")
    return lines
