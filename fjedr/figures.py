"""Time plots of a run: the counterparts of the paper's Figs. 4-10."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_open
from .sim import Result

__all__ = ["paper_figures", "FIGURES"]

# (file stem, paper figure, title, columns, y label)
FIGURES = (
    ("fig4_tracking", 4, "Output tracking: link angle and reference", ("theta", "theta_d"), "angle [rad]"),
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


def paper_figures(res: Result, out_dir: str | Path, label: str, u_max) -> list[Path]:
    """Write one PNG per paper figure for the run ``res``; returns the paths written.

    Figures whose signals the controller does not have (e.g. D_hat for the baseline)
    are skipped.  The voltage plot shows the +-u_max lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, num, title, cols, ylabel in FIGURES:
        series = [s for c in cols for s in _series(res, c)]
        if not series:
            continue
        fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=110)
        for name, y in series:
            style = "--" if name.startswith("theta_d") else "-"
            ax.plot(res.time, y, style, lw=1.2, label=name)
        if stem == "fig6_voltage":
            for um in np.atleast_1d(u_max):
                ax.axhline(um, color="red", lw=0.8, ls=":")
                ax.axhline(-um, color="red", lw=0.8, ls=":", label=f"+-u_max = {um:g} V")
        ax.set_title(f"{label}: {title} (cf. paper Fig. {num})", fontsize=10)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if len(series) <= 9:
            ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        path = out / f"{label}_{stem}.png"
        with atomic_open(path, "wb") as fh:
            fig.savefig(fh, format="png")
        plt.close(fig)
        written.append(path)
    return written
