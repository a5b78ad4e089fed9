"""Time plots of a run: the counterparts of the paper's Figs. 4-10, plus the tracking error e(t).

The voltage figure shades the saturated samples and zooms into the command where
it chatters between the limits; ``error`` shows e(t) = theta - theta_d at the
controller's samples (mrad, and |e| on a log scale), which the angle plot of Fig. 4
cannot resolve.  The helpers are those of ``fjedr plot`` (:mod:`fjedr.report.plot`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.atomic import atomic_open
from ..core.params import joint_vector
from .plot import error_axes, pyplot, voltage_axes
from ..sim.loop import Result, controller_rows

__all__ = ["paper_figures", "FIGURES"]

# (file stem, paper figure (None: not in the paper), title, columns, y label)
FIGURES = (
    ("fig4_tracking", 4, "Output tracking: link angle and reference", ("theta", "theta_d"), "angle [rad]"),
    ("error", None, "Tracking error e = theta - theta_d at the controller's samples", ("theta_d",), None),
    ("fig5_S", 5, "Filtered tracking error S = de + Lambda e, eq. (7)", ("S",), "S [rad/s]"),
    ("fig6_voltage", 6, "Control signal (command to the amplifier)", ("u",), "voltage [V]"),
    ("fig7_D_hat", 7, "Approximation of D_i (D_hat)", ("D_hat",), "D_hat [s^2]"),
    ("fig8_C_hat", 8, "Approximation of C_i (C_hat)", ("C_hat",), "C_hat [s]"),
    ("fig9_g_hat", 9, "Approximation of g_i (g_hat)", ("g_hat",), "g_hat [rad]"),
    ("fig10_eta_hat", 10, "Approximation of eta (eta_hat)", ("eta_hat",), "eta_hat [V]"),
)


def _series(res: Result, name: str):
    """All columns of a diagnostic: ``name[...]`` in order."""
    return [(k, v) for k, v in res.columns.items() if k == name or k.startswith(name + "[")]


def _title(label: str, title: str, num) -> str:
    return f"{label}: {title}" + (f" (cf. paper Fig. {num})" if num else "")


def paper_figures(res: Result, out_dir: str | Path, label: str, u_max, formats=("png",)) -> list[Path]:
    """Write the figures of the run ``res`` (one file per figure and format); returns the paths written.

    Figures whose signals the controller does not have (e.g. D_hat for the baseline)
    are skipped.  ``u_max`` (V, scalar or per joint) gives the +-u_max lines and the
    saturation shading of the voltage plot.
    """
    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = len(_series(res, "theta_d"))
    u_max = joint_vector(u_max, max(n, 1))
    written = []
    for stem, num, title, cols, ylabel in FIGURES:
        series = [s for c in cols for s in _series(res, c)]
        if not series:
            continue
        if stem == "error":
            fig, axs = plt.subplots(2, 1, figsize=(7.0, 5.0), dpi=110, sharex=True)
            ts = res.summary.get("controller_ts") or res.summary.get("ts")
            m = controller_rows(res.time, ts) if ts else np.ones(res.time.size, bool)
            for j in range(n):
                e = (res.columns[f"theta[{j + 1}]"] - res.columns[f"theta_d[{j + 1}]"])[m]
                error_axes(axs[0], axs[1], res.time[m], e, label=f"e[{j + 1}]", color=f"C{j}")
            axs[0].set_title(_title(label, title, num), fontsize=10)
            axs[0].legend(fontsize=8, loc="best")
            axs[1].set_xlabel("time [s]")
        elif stem == "fig6_voltage":
            fig, axs = plt.subplots(n, 1, figsize=(7.0, 3.6 + 2.0 * (n - 1)), dpi=110, sharex=True, squeeze=False)
            for j in range(n):
                u = res.columns[f"u[{j + 1}]"]
                voltage_axes(axs[j, 0], res.time, u, res.columns.get(f"u_unsat[{j + 1}]", u), float(u_max[j]),
                             label=f"u[{j + 1}]", color=f"C{j}")
                axs[j, 0].legend(fontsize=8, loc="upper left")
            axs[0, 0].set_title(_title(label, title, num), fontsize=10)
            axs[-1, 0].set_xlabel("time [s]")
        else:
            fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=110)
            for name, y in series:
                ax.plot(res.time, y, "--" if name.startswith("theta_d") else "-", lw=1.2, label=name)
            ax.set_title(_title(label, title, num), fontsize=10)
            ax.set_xlabel("time [s]")
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
            if len(series) <= 9:
                ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        for fmt in formats:
            path = out / f"{label}_{stem}.{fmt}"
            with atomic_open(path, "wb") as fh:
                fig.savefig(fh, format=fmt)
            written.append(path)
        plt.close(fig)
    return written
