"""The verdict of an analysis: frozen-time stability along the run, tracking of the run, and why, in numbers."""
from __future__ import annotations

import math

import numpy as np

from ..core.acceptance import BOUNDS


TRACK_RMS, TRACK_MAX = BOUNDS["rms_error"], BOUNDS["max_abs_error"]
"""Tracking bounds (rad) on rms|e| and max|e| over the run's second half (10-20 s of the paper's run)."""


def run_tracks(summary: dict) -> bool:
    return bool(summary.get("finite", False) and max(summary.get("rms_error", [math.inf])) <= TRACK_RMS
                and max(summary.get("max_abs_error", [math.inf])) <= TRACK_MAX)


def verdict_reasons(out: dict, ctrl, kind: str, ts: float) -> list[str]:
    """Why the loop behaves as it does, in numbers: saturation, the S-loop pole, the spectral radius."""
    reasons = []
    frac = out["saturation"]["fraction"]
    if frac > 0.05:
        reasons.append(f"the unclipped command exceeds u_max in {frac:.1%} of the samples: there the loop runs at "
                       f"the voltage limit and the linear models do not hold")
    if kind == "fat" and out.get("paper_conditions"):
        lo = out["paper_conditions"]["D_i_range"][0]
        if lo > 0:
            pole = float(np.max(ctrl.gains.K_D)) / lo
            nyq = math.pi / ts
            if pole > nyq:
                reasons.append(f"the S-loop pole K_D/D_i = {pole:.3g} rad/s (K_D = {float(np.max(ctrl.gains.K_D)):.3g} s, "
                               f"D_i = D/(rK) >= {lo:.3g} s^2) lies above the Nyquist frequency pi/Ts = {nyq:.3g} rad/s: "
                               f"a loop sampled at Ts = {ts * 1e3:g} ms cannot realise it")
    if out["verdict_class"] == "unstable":
        w = out["worst"]
        where = ""
        if out["saturation"]["points_saturated"] == len(out["points"]):
            where = ", every analysis point saturated"
        elif w.get("unsaturated_spectral_radius") is not None:
            where = f"; {w['unsaturated_spectral_radius']:.3g} at the unsaturated points"
        reasons.append(f"the sampled loop's spectral radius reaches {w['spectral_radius']:.3g} at t = "
                       f"{w['t_max_spectral_radius']:.3g} s{where}")
    r = out["run"]
    if not r["tracks"]:
        reasons.append(f"the run does not track: rms|e| {max(r['rms_error']):.3g} rad, max|e| "
                       f"{max(r['max_abs_error']):.3g} rad over the second half (bounds {TRACK_RMS:g}, {TRACK_MAX:g})")
    return reasons


def stayed_stable(summary: dict) -> bool:
    """Heuristic for "the run stayed stable": finite, and |e| over the second half below 0.25 rad."""
    return bool(summary.get("finite", False) and max(summary.get("max_abs_error", [math.inf])) < 0.25)


LTV_RATE_LIMIT = 0.05
"""Finite-time Lyapunov exponent (1/s) over the run's second half above which perturbations are said to grow."""


def ltv_verdict(lt: dict) -> str:
    r = lt["lyapunov_rate_second_half"]
    if r > LTV_RATE_LIMIT:
        return (f"linearised sampled loop along the trajectory: perturbations grow, largest finite-time Lyapunov "
                f"exponent {r:.3g} 1/s over the second half (x{lt['total_growth_second_half']:.3g})")
    return (f"linearised sampled loop along the trajectory: perturbations do not grow, largest finite-time Lyapunov "
            f"exponent {r:.3g} 1/s over the second half (limit {LTV_RATE_LIMIT:g} 1/s)")


def closest_to_zero(vals):
    """The value of smallest magnitude (worst gain margin in dB, up or down); inf if none."""
    vals = list(vals)
    return min(vals, key=abs) if vals else math.inf


GROWTH_LIMIT = 2.0
"""Frozen-time growth factor over a segment above which the verdict says "unstable"."""


def loop_verdict(tt, vals, sat_pts, ts: float, sampled: bool, delay: int = 0):
    """Verdict text and class ("stable", "marginal", "unstable") from values along the run.

    ``vals`` are spectral radii (sampled) or max real parts (1/s, continuous).  Each
    analysis point stands for the time up to the next one.  Over every contiguous
    segment of unstable points the frozen-time growth factor is
    exp(sum rate * duration) with rate = ln(rho)/Ts or Re(eig); a segment whose
    growth stays below :data:`GROWTH_LIMIT` is a slow frozen-time mode of a
    time-varying loop ("marginal"), not a loop instability.
    """
    tt, vals = np.asarray(tt, float), np.asarray(vals, float)
    bad = vals >= 1.0 if sampled else vals >= 0.0
    rate = np.log(np.maximum(vals, 1e-300)) / ts if sampled else vals
    dur = np.diff(tt, append=tt[-1] + (tt[-1] - tt[-2] if tt.size > 1 else ts))
    what = (f"sampled loop at Ts = {ts * 1e3:g} ms" + (f" with {delay} sample of command delay" if delay else "")
            if sampled else "continuous model")
    worst_txt = (f"max spectral radius {vals.max():.4g}" if sampled else f"max Re(eig) {vals.max():.3g} 1/s")
    if not bad.any():
        return f"{what} stable along the trajectory ({worst_txt})", "stable", 1.0
    segs, k = [], 0
    while k < bad.size:
        if bad[k]:
            j = k
            while j + 1 < bad.size and bad[j + 1]:
                j += 1
            segs.append((k, j, float(np.exp(min(np.sum(rate[k:j + 1] * dur[k:j + 1]), 700.0)))))
            k = j + 1
        else:
            k += 1
    growth = max(g_ for *_, g_ in segs)
    first = segs[0][0]
    note = ""
    bad_sat = sat_pts[bad]
    if bad_sat.all():
        note = " (only at saturated samples, where the linear model does not hold)"
    elif bad_sat.any():
        note = f" ({int(bad_sat.sum())} of {int(bad.sum())} such points saturated)"
    if growth < GROWTH_LIMIT:
        a, b = segs[0][0], segs[-1][1]
        tc = (1.0 / rate[bad].max()) if rate[bad].max() > 0 else math.inf
        return (f"{what} stable along the trajectory except a slow frozen-time mode at t = {tt[a]:.3g}-"
                f"{tt[b] + dur[b]:.3g} s ({worst_txt}, time constant {tc:.3g} s, growth at most x{growth:.3g} "
                f"over a segment){note}"), "marginal", growth
    if sampled:
        txt = f"sampled loop unstable at Ts = {ts * 1e3:g} ms from t = {tt[first]:.3g} s: spectral radius {vals.max():.3g}"
    else:
        txt = f"continuous model unstable from t = {tt[first]:.3g} s: max Re(eig) {vals.max():.3g} 1/s"
    return txt + note, "unstable", growth
