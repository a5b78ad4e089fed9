"""Time plots of one or more runs, overlaid: ``fjedr plot RESULT... [--out DIR] [--format ...]``.

A RESULT is a run directory (``result.csv`` + ``summary.json``, as every engine
writes them, :mod:`fjedr.core.result_schema`) or the ``result.csv`` itself.  Figures:

* ``tracking``: theta[i] (true link angle) and theta_d[i] per joint;
* ``error``: e(t) = theta - theta_d at the controller's samples, in mrad, linear and
  as |e| on a log scale (a 6 mrad error stays visible next to a 1.5 rad one);
* ``voltage``: u[i] with +-u_max and the saturated samples shaded, one panel per run
  and joint, with a zoomed inset where the command chatters between the limits;
* ``motor``: theta_m[i] (true motor angle, motor side) and theta_md[i];
* ``weights``: the Frobenius norms of the FAT weights (runs without them are left out).

The drawing helpers (:func:`saturated_segments`, :func:`shade_saturation`,
:func:`chatter_window`, :func:`voltage_axes`, :func:`error_axes`) are also used by the
paper figures of ``fjedr reproduce`` (:mod:`fjedr.report.figures`).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..analysis.linearize import segments_of
from ..core.params import ParamError, joint_vector
from ..sim.loop import Result, controller_rows

__all__ = ["read_result", "saturated_segments", "shade_saturation", "chatter_window", "voltage_axes",
           "error_axes", "plot_runs", "pyplot", "joints", "FORMATS"]

FORMATS = ("png", "svg", "pdf")
SAT_COLOR = "#f4b183"
SAT_LABEL = "|u_unsat| > u_max (saturated)"


def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


# ------------------------------------------------------------------------------------------------ reading
def read_result(path: str | Path) -> Result:
    """A run written by :func:`fjedr.sim.loop.write_result`: a directory or its ``result.csv``.

    ``summary`` is the directory's ``summary.json`` when there is one (u_max, ts, labels).
    Raises :class:`fjedr.core.params.ParamError` (file, what, rule) for a missing or malformed file.
    """
    p = Path(path)
    csv_path = p / "result.csv" if p.is_dir() else p
    if not csv_path.is_file():
        raise ParamError(str(p), "RESULT", str(p), "must be a run directory holding result.csv, or a result.csv")
    with open(csv_path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:1] != ["time"]:
        raise ParamError(str(csv_path), "header", ",".join(rows[0][:3]) if rows else "", "first column must be 'time'")
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:]], float)
    except ValueError as exc:
        raise ParamError(str(csv_path), "row", str(exc), "every value must be a number") from None
    if data.ndim != 2 or data.shape[0] < 2 or data.shape[1] != len(rows[0]):
        raise ParamError(str(csv_path), "rows", str(data.shape[0]), f"need >= 2 rows of {len(rows[0])} values")
    summary_path = csv_path.parent / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return Result(data[:, 0], {name: data[:, j] for j, name in enumerate(rows[0][1:], start=1)}, summary)


def joints(res: Result) -> int:
    """Number of joints of a run (columns theta[1..n])."""
    n = 0
    while f"theta[{n + 1}]" in res.columns:
        n += 1
    return n


def _u_max(res: Result, n: int):
    u = res.summary.get("u_max")
    return None if u is None else joint_vector(u, n)


def _controller_mask(res: Result) -> np.ndarray:
    ts = res.summary.get("controller_ts") or res.summary.get("ts")
    return controller_rows(res.time, ts) if ts else np.ones(res.time.size, bool)


# ------------------------------------------------------------------------------------------------ helpers
def _finish_axes(ax, ylabel: str) -> None:
    """The y label, a light grid and the legend of one panel of the overlay figures."""
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def saturated_segments(t: np.ndarray, u_unsat: np.ndarray, u_max: float) -> list[tuple[float, float]]:
    """Time intervals [t_a, t_b) over which the unclipped command exceeded u_max (one sample = one row)."""
    over = np.abs(np.asarray(u_unsat, float)) > u_max * (1 + 1e-12)
    return [(a, b) for a, b in segments_of(t, over)]


def shade_saturation(ax, segments, label: bool | str = True) -> None:
    """Shade the saturated intervals ``[(t_a, t_b), ...]`` of a time axis, labelled once (``label``: text or bool)."""
    text = SAT_LABEL if label is True else (label or None)
    for i, (a, b) in enumerate(segments):
        ax.axvspan(a, b, color=SAT_COLOR, alpha=0.45, lw=0, label=text if i == 0 else None)


def chatter_window(t: np.ndarray, u: np.ndarray, u_max: float, width: float = 0.4,
                   min_share: float = 0.05) -> tuple[float, float] | None:
    """A ``width``-s window where the command jumps by more than u_max between samples most often.

    Returns None when fewer than ``min_share`` of the samples of the best window jump
    like that (no chatter worth a zoomed inset).
    """
    u = np.asarray(u, float)
    if t.size < 4:
        return None
    jumps = np.abs(np.diff(u)) > u_max
    dt = float(np.median(np.diff(t)))
    m = max(2, int(round(width / dt)))
    if jumps.size < m:
        return None
    density = np.convolve(jumps.astype(float), np.ones(m), mode="valid") / m
    k = int(np.argmax(density[density.size // 2:]) + density.size // 2)  # prefer the steady part of the run
    if density[k] < min_share:
        return None
    return float(t[k]), float(t[k] + m * dt)


def voltage_axes(ax, t, u, u_unsat, u_max, *, label: str, color="C0") -> None:
    """u(t) with the +-u_max lines, the saturated samples shaded and, where it chatters, a zoomed inset."""
    shade_saturation(ax, saturated_segments(t, u_unsat, u_max) if u_max is not None else [])
    ax.plot(t, u, color=color, lw=0.8, label=label)
    if u_max is not None:
        for s in (1, -1):
            ax.axhline(s * u_max, color="red", lw=0.8, ls=":", label=f"+-u_max = {u_max:g} V" if s > 0 else None)
        win = chatter_window(t, u, u_max)
        if win is not None:
            sel = (t >= win[0]) & (t <= win[1])
            ins = ax.inset_axes([0.62, 0.08, 0.36, 0.42])
            ins.step(t[sel], u[sel], where="post", color=color, lw=0.9, marker=".", ms=3)
            for s in (1, -1):
                ins.axhline(s * u_max, color="red", lw=0.6, ls=":")
            ins.set_xlim(*win)
            ins.set_title(f"zoom {win[0]:.2f}-{win[1]:.2f} s", fontsize=7)
            ins.tick_params(labelsize=6)
            ax.indicate_inset_zoom(ins, edgecolor="grey")
    ax.set_ylabel("u [V]")
    ax.grid(True, alpha=0.3)


def error_axes(ax_lin, ax_log, t, e, *, label: str, color="C0") -> None:
    """e(t) in mrad on ``ax_lin``, scaled to the error over the second half of the run; |e| on a log scale on ``ax_log``.

    Either axis may be None.  The second half is where the summary's rms/max|e| are
    taken; several calls on the same axes widen the linear scale to the largest such
    error of the runs drawn, and the larger start-up and learning transient is
    clipped, which the axis says.
    """
    if ax_lin is not None:
        ax_lin.plot(t, 1e3 * e, color=color, lw=0.9, label=label)
        steady = np.abs(e[t >= 0.5 * t[-1]])
        zoom = max(getattr(ax_lin, "_fjedr_zoom", 0.0), 1.3e3 * float(steady.max()) if steady.size else 0.0)
        if zoom > 0 and 1e3 * np.max(np.abs(e)) > zoom:
            ax_lin._fjedr_zoom = zoom
            ax_lin.set_ylim(-zoom, zoom)
            if not getattr(ax_lin, "_fjedr_clip_note", False):
                ax_lin.text(0.01, 0.03, "scaled to the second half of the run: the transient is clipped",
                            transform=ax_lin.transAxes, fontsize=7, color="grey")
                ax_lin._fjedr_clip_note = True
        ax_lin.set_ylabel("e = theta - theta_d [mrad]")
        ax_lin.grid(True, alpha=0.3)
    if ax_log is not None:
        ax_log.semilogy(t, np.maximum(np.abs(e), 1e-7), color=color, lw=0.8, label=label)
        ax_log.set_ylabel("|e| [rad]")
        ax_log.grid(True, which="both", alpha=0.3)


# ------------------------------------------------------------------------------------------------ figures
def _finish(fig, out: Path, stem: str, formats) -> list[Path]:
    """Lay out ``fig``, write it as ``out/stem.<fmt>`` for every format, close it; the paths written."""
    fig.tight_layout()
    paths = []
    for fmt in formats:
        path = out / f"{stem}.{fmt}"
        fig.savefig(path, dpi=110)
        paths.append(path)
    pyplot().close(fig)
    return paths


def plot_runs(runs: list[tuple[str, Result]], out_dir: str | Path, formats=("png", "svg")) -> list[Path]:
    """Overlay the runs ``[(label, result), ...]``; write each figure in every format into ``out_dir``.

    Returns the paths written.  Runs may differ in length; they must have the same
    number of joints.
    """
    if not runs:
        raise ValueError("plot_runs: no runs")
    n = _joints_of(runs)
    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, figure in (("tracking", _tracking_figure), ("error", _error_figure), ("voltage", _voltage_figure),
                         ("motor", _motor_figure)):
        written += _finish(figure(plt, runs, n), out, name, formats)
    fig = _weights_figure(plt, runs)
    if fig is not None:
        written += _finish(fig, out, "weights", formats)
    return written


def _joints_of(runs: list[tuple[str, Result]]) -> int:
    """The runs' common number of joints; a ParamError if it differs or the columns to plot are missing."""
    ns = {label: joints(r) for label, r in runs}
    n = max(ns.values())
    if n == 0 or len(set(ns.values())) != 1:
        raise ParamError(", ".join(ns), "joints", str(ns), "every RESULT needs columns theta[1..n], same n")
    bad = [f"{lab}: {', '.join(sorted(need))}" for lab, r in runs
           for need in [{f"{b}[1]" for b in ("theta_d", "u")} - set(r.columns)] if need]
    if bad:
        raise ParamError(bad[0].split(":")[0], "columns", bad[0].split(": ")[1], "missing in result.csv")
    return n


def _joint_figure(plt, rows: int, height: float):
    """A figure of ``rows`` panels one above the other, sharing the time axis."""
    fig, axs = plt.subplots(rows, 1, figsize=(8, height * rows + 0.8), sharex=True, squeeze=False)
    return fig, axs[:, 0]


def _tracking_figure(plt, runs: list, n: int):
    """Link angle theta (true) of every run and the reference theta_d, per joint."""
    fig, axs = _joint_figure(plt, n, 2.4)
    for j, ax in enumerate(axs):
        for c, (label, r) in enumerate(runs):
            ax.plot(r.time, r.columns[f"theta[{j + 1}]"], color=f"C{c}", lw=1.0, label=f"{label}: theta[{j + 1}]")
        ax.plot(runs[0][1].time, runs[0][1].columns[f"theta_d[{j + 1}]"], "k--", lw=0.9, label=f"theta_d[{j + 1}]")
        _finish_axes(ax, "angle [rad]")
    axs[0].set_title("Link angle theta (true) and reference theta_d")
    axs[-1].set_xlabel("time [s]")
    return fig


def _error_figure(plt, runs: list, n: int):
    """Tracking error of every run at the controller's samples, with its second-half statistics."""
    fig, axs = _joint_figure(plt, 2 * n, 2.2)
    for j in range(n):
        for c, (label, r) in enumerate(runs):
            m = _controller_mask(r)
            e = (r.columns[f"theta[{j + 1}]"] - r.columns[f"theta_d[{j + 1}]"])[m]
            tail = r.time[m] >= 0.5 * r.time[-1]
            stats = f"{label}: rms {np.sqrt(np.mean(e[tail] ** 2)):.4f}, max {np.max(np.abs(e[tail])):.4f} rad (2nd half)"
            error_axes(axs[2 * j], axs[2 * j + 1], r.time[m], e, label=stats, color=f"C{c}")
        axs[2 * j].set_title(f"Tracking error, joint {j + 1} (at the controller's samples)", fontsize=9)
        axs[2 * j].legend(fontsize=7, loc="best")
    axs[-1].set_xlabel("time [s]")
    return fig


def _voltage_figure(plt, runs: list, n: int):
    """The command u of every run, one panel per run and joint (shading is per run)."""
    fig, axs = _joint_figure(plt, len(runs) * n, 2.3)
    for c, (label, r) in enumerate(runs):
        um = _u_max(r, n)
        for j in range(n):
            ax = axs[c * n + j]
            u = r.columns[f"u[{j + 1}]"]
            uu = r.columns.get(f"u_unsat[{j + 1}]", u)
            voltage_axes(ax, r.time, u, uu, None if um is None else float(um[j]), label=f"{label}: u[{j + 1}]",
                         color=f"C{c}")
            ax.legend(fontsize=7, loc="upper left")
    axs[0].set_title("Command u to the amplifier")
    axs[-1].set_xlabel("time [s]")
    return fig


def _motor_figure(plt, runs: list, n: int):
    """Motor angle theta_m of every run and its desired value theta_md, per joint."""
    fig, axs = _joint_figure(plt, n, 2.4)
    for j, ax in enumerate(axs):
        th_m = np.concatenate([r.columns[f"theta_m[{j + 1}]"] for _, r in runs])
        lo, hi = float(th_m.min()), float(th_m.max())
        pad = 0.15 * max(hi - lo, 1e-6)
        for c, (label, r) in enumerate(runs):
            ax.plot(r.time, r.columns[f"theta_m[{j + 1}]"], color=f"C{c}", lw=1.0, label=f"{label}: theta_m[{j + 1}]")
            md = r.columns.get(f"theta_md[{j + 1}]")
            if md is not None:
                off = " (off scale: clipped)" if md.min() < lo - pad or md.max() > hi + pad else ""
                ax.plot(r.time, md, color=f"C{c}", ls="--", lw=0.8, label=f"{label}: theta_md[{j + 1}]{off}")
        ax.set_ylim(lo - pad, hi + pad)
        _finish_axes(ax, "motor angle [rad]")
    axs[0].set_title("Motor angle theta_m (true, motor side) and its desired value theta_md, eq. (13)")
    axs[-1].set_xlabel("time [s]")
    return fig


def _weights_figure(plt, runs: list):
    """Frobenius norms of the weights of the runs that have them (None if none has)."""
    names = ("norm_W_D", "norm_W_C", "norm_W_g", "norm_W_eta")
    with_w = [(label, r) for label, r in runs if all(k in r.columns for k in names)]
    if not with_w:
        return None
    fig, axs = plt.subplots(2, 2, figsize=(9, 5.5), sharex=True)
    for ax, name in zip(axs.ravel(), names):
        for c, (label, r) in enumerate(runs):
            if name in r.columns:
                ax.plot(r.time, r.columns[name], color=f"C{c}", lw=1.0, label=label)
        ax.set_title(f"|{name[5:]}|_F", fontsize=9)
        ax.grid(True, alpha=0.3)
    axs[0, 0].legend(fontsize=7, loc="best")
    for ax in axs[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("Frobenius norms of the weights (after each sample's update)", fontsize=10)
    return fig
