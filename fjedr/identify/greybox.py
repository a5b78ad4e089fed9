"""Grey-box estimation of the FJEDR model (eqs. 1-3) from a log: simulation-error fit by multiple shooting.

The unknowns are the identifiable combinations c of :mod:`fjedr.identify.structure`
(as log(c / c_start), so they stay positive) and the state at the start of every
segment (multiple shooting: the log is cut into segments of ``segment`` seconds, each
simulated from its own initial state by the ETDRK4 integrator of fjedr.sim,
:mod:`fjedr.identify.shooting`).  The residuals are

* the output errors (theta, theta_m measured minus simulated) of every sample, each
  channel divided by its noise level sigma_c;
* the continuity gaps x_{s+1}(0) - x_s(end) between segments, weighted so heavily
  (:data:`CONTINUITY_WEIGHT`) that the optimum is that of one simulation through the
  whole log (simulation error), while the shooting keeps the fit away from the local
  minima a single long simulation of a lightly damped arm has.

``scipy.optimize.least_squares`` (trust-region reflective, bounds c_start e^{+-ln 100})
minimises their sum of squares with a Jacobian of batched forward differences, first with
the gaps weighted lightly (:data:`SOFT_CONTINUITY_WEIGHT`: nearly free segments), then at
:data:`CONTINUITY_WEIGHT` from that optimum.  Start
values come from the log itself: an equation-error regression of (1')-(2') on
Savitzky-Golay derivatives of the measured angles (:func:`equation_error_start`); the
noise levels sigma_c are re-estimated from the residuals of a first fit and the fit is
repeated.  The covariance of the estimate is the sandwich H^-1 S H^-1 of that final fit
(H = J^T J, S the Newey-West covariance of the score over the correlated residuals, the
scores summed per phase of the input's period first when the input is periodic, since the
quantisation errors then repeat every period: :func:`covariance`, :func:`input_period`);
the 95 % intervals are c +- 1.96 sd(c).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import least_squares

from ..core.params import ParamError, PlantParams
from ..core.plant import Plant
from .log import Log
from .shooting import plans, simulate_segments, substeps_for
from .structure import Structure

__all__ = ["Fit", "fit", "equation_error_start", "simulate_log", "fit_percent", "correlations", "covariance",
           "correlation_lags", "input_period",
           "CONTINUITY_WEIGHT", "SOFT_CONTINUITY_WEIGHT", "Z95"]

CONTINUITY_WEIGHT = 1e3
"""Weight of a continuity gap (in state scales) relative to the signal-to-noise ratio of the outputs."""

SOFT_CONTINUITY_WEIGHT = 1e-3
"""The same weight in the first solve of :func:`fit`: a gap of one state scale then weighs about as much as
one output sample off by its noise level, so the segments are nearly free and the solve is close to an
equation-error fit (well conditioned); the solves at :data:`CONTINUITY_WEIGHT` start from its optimum.

Started at :data:`CONTINUITY_WEIGHT` from states estimated from the log, the gaps of a wrong start
dominate the cost a million-fold and the trust region crawls along them: on a 20 s 12-bit two-link log,
started at the true combinations, 80 evaluations ended 2400 times above the optimum with errors up to
33 %; with this first solve the fit from the log's own start values reached the optimum (1.5e-4 from the
truth) in 42 evaluations."""

Z95 = 1.959963984540054
"""Two-sided 95 % quantile of the standard normal distribution."""

TOL = 1e-10
"""ftol, xtol and gtol of the least-squares solve."""

PERIOD_TOL = 1e-3
"""Largest rms difference of the input over one period, relative to its rms, for it to count as periodic."""

BOUND = math.log(100.0)
"""The combinations stay within a factor 100 of their start values."""


@dataclasses.dataclass
class Fit:
    """The result of :func:`fit`.

    ``c`` the combinations (structure order), ``sd`` their standard deviations, ``ci``
    (k, 2) the 95 % intervals, ``corr`` their correlation matrix, ``sigma`` the noise level
    per output channel (rad), ``start`` the start values, ``cost``, ``nfev``, ``njev`` of
    the final solve, ``X0`` the initial state of every segment, ``segment_rows`` the sample
    count of a segment, ``period`` the input's period in samples that the covariance allowed
    for (None: the input is not periodic, :func:`input_period`).
    """

    structure: Structure
    c: np.ndarray
    sd: np.ndarray
    ci: np.ndarray
    corr: np.ndarray
    sigma: np.ndarray
    start: np.ndarray
    start_source: list
    X0: np.ndarray
    segment_rows: int
    substeps: int
    cost: float
    nfev: int
    njev: int
    status: str
    period: int | None = None

    def as_dict(self) -> dict:
        return {name: {"value": float(v), "sd": float(s), "ci95": [float(a), float(b)], "unit": unit,
                       "start": float(s0), "start_from": src}
                for name, v, s, (a, b), unit, s0, src in zip(self.structure.names, self.c, self.sd, self.ci,
                                                            self.structure.units, self.start, self.start_source)}


# --------------------------------------------------------------------------- derivatives and start values
def _smooth(y, ts: float, deriv: int, window: int = 15):
    """Savitzky-Golay estimate (cubic, ``window`` samples) of y or its derivative ``deriv`` along axis 0."""
    from scipy.signal import savgol_filter  # here: scipy.signal takes 0.6 s to import, and every fjedr command loads this module

    window = min(window, (y.shape[0] // 2) * 2 - 1)
    return savgol_filter(y, window, 3, deriv=deriv, delta=ts, axis=0)


def _lstsq(A, b):
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    return sol


def equation_error_start(log: Log, st: Structure, nominal: PlantParams, fixed: dict | None = None):
    """Start values of the combinations from the log: least squares of (1')-(2') on smoothed derivatives.

    Returns (c_start, source per entry): an entry that comes out non-positive or not
    finite is replaced by the nominal plant's value (source ``"nominal"``).
    """
    ts, n = log.ts, log.n
    r = nominal.vec("r")
    th, thm = log.theta, log.theta_m
    dth, ddth = _smooth(th, ts, 1), _smooth(th, ts, 2)
    dthm, ddthm = _smooth(thm, ts, 1), _smooth(thm, ts, 2)
    u = _smooth(log.u, ts, 0)
    tw = r * thm - th                                   # spring twist, rad
    cut = slice(10, -10)                                # the filter's edge samples are poor
    if st.kind == "single_link":
        cols = (ddth[cut, 0], np.sin(th[cut, 0]))[:1 + st.gravity]
        link = _lstsq(np.column_stack(cols), tw[cut, 0])
    else:
        q2, d1, d2 = th[:, 1], dth[:, 0], dth[:, 1]
        c2, s2, s1, s12 = np.cos(q2), np.sin(q2), np.sin(th[:, 0]), np.sin(th[:, 0] + q2)
        row1 = np.column_stack((ddth[:, 0], 2 * c2 * ddth[:, 0] + c2 * ddth[:, 1] - s2 * d2 * (2 * d1 + d2),
                                ddth[:, 1], s1, s12))[cut]
        row2 = np.column_stack((c2 * ddth[:, 0] + s2 * d1 * d1, ddth[:, 0] + ddth[:, 1], s12))[cut]
        p1 = _lstsq(row1, tw[cut, 0])                   # (a, b, d, g1, g2) / K1
        p2 = _lstsq(row2, tw[cut, 1])                   # (b, d, g2) / K2
        ratios = p1[[1, 2, 4]] / p2
        ratio = float(np.exp(np.mean(np.log(ratios)))) if np.all(ratios > 0) else float("nan")
        link = np.concatenate((p1, [ratio]))
    motor = [_lstsq(np.column_stack((ddthm[cut, i], dthm[cut, i], r[i] * tw[cut, i])), u[cut, i]) for i in range(n)]
    c = np.concatenate([link] + motor)
    nom = st.combinations(nominal if not fixed else st.plant(st.combinations(nominal), nominal, fixed,
                                                             physical=False))
    ok = np.isfinite(c) & (c > 0)
    c = np.where(ok, c, nom)
    if not _valid(st, c, nominal, fixed):       # e.g. a two-link D(theta) that is not positive definite
        ok[:link.size] = False
        c[:link.size] = nom[:link.size]
    return c, ["log" if k else "nominal" for k in ok]


def _valid(st: Structure, c, nominal: PlantParams, fixed) -> bool:
    """Whether the combinations ``c`` make a plant fjedr can simulate (positive-definite D, finite rates)."""
    try:
        Plant(st.plant(c, nominal, fixed, physical=False))
    except (ParamError, ZeroDivisionError, FloatingPointError):
        return False
    return True


def _initial_states(log: Log, rows, nominal: PlantParams, fixed: dict | None):
    """States at the given rows from the log: angles measured, rates by smoothing, i_a from eq. (3) at rest of La."""
    ts = log.ts
    dth, dthm = _smooth(log.theta, ts, 1), _smooth(log.theta_m, ts, 1)
    Ra = np.asarray((fixed or {}).get("Ra", nominal.vec("Ra")), float)
    Kb = np.asarray((fixed or {}).get("Kb", nominal.vec("Kb")), float)
    ia = (log.u - Kb * dthm) / Ra
    return np.hstack((log.theta, dth, log.theta_m, dthm, ia))[rows]


# --------------------------------------------------------------------------- the fit
class _Problem:
    """Residuals and Jacobian of the multiple-shooting least-squares problem (module docstring)."""

    def __init__(self, log: Log, st: Structure, nominal: PlantParams, fixed, c_start, L: int, m: int):
        self.st, self.nominal, self.fixed, self.c0 = st, nominal, fixed, np.asarray(c_start, float)
        self.ts, self.m, self.L = log.ts, m, L
        n = self.n = log.n
        N = log.u.shape[0]
        self.S = S = max(1, math.ceil(N / L))
        pad = S * L - N
        self.U = np.concatenate((log.u, np.repeat(log.u[-1:], pad, axis=0))).reshape(S, L, n)
        self.Ym = np.concatenate((log.y, np.repeat(log.y[-1:], pad, axis=0))).reshape(S, L, 2 * n)
        self.mask = (np.arange(S * L) < N).reshape(S, L)
        self.rows0 = np.arange(S) * L
        self.X0_init = _initial_states(log, self.rows0, nominal, fixed)
        x_all = _initial_states(log, slice(None), nominal, fixed)
        self.scale = np.maximum(np.std(x_all, axis=0), 1e-6)
        self.y_scale = np.maximum(np.std(log.y, axis=0), 1e-9)
        self.set_sigma(1e-3 * self.y_scale)
        self.k = len(st.names)
        self.size = int(self.mask.sum()) * 2 * n + (S - 1) * 5 * n

    def set_sigma(self, sigma, weight: float = CONTINUITY_WEIGHT):
        """Noise levels of the outputs and the continuity weight (relative to their signal-to-noise ratio)."""
        self.sigma = np.asarray(sigma, float)
        snr = float(np.min(self.y_scale / self.sigma))
        self.w_cont = weight * snr / self.scale

    def split(self, v):
        k = self.k
        return self.c0 * np.exp(v[:k]), self.X0_init + v[k:].reshape(self.S, -1) * self.scale

    def params_of(self, c):
        return self.st.plant(c, self.nominal, self.fixed, physical=False)

    def _residuals(self, Y, X_end, X0):
        out = ((self.Ym - Y) / self.sigma)[self.mask].ravel()
        cont = ((X0[1:] - X_end[:-1]) * self.w_cont).ravel()
        return np.concatenate((out, cont))

    def residual(self, v):
        """The residual vector at v; a trial point without a valid plant (D not positive definite,
        a non-finite run) gets residuals of 1e6 each, so the solver steps back."""
        c, X0 = self.split(v)
        try:
            pl = plans([self.params_of(c)], self.ts, self.m)
        except (ParamError, ZeroDivisionError):
            return np.full(self.size, 1e6)
        with np.errstate(all="ignore"):
            Y, X_end = simulate_segments(pl, X0[None], self.U)
        r = self._residuals(Y[0], X_end[0], X0)
        return r if np.all(np.isfinite(r)) else np.full(self.size, 1e6)

    def jacobian(self, v, h: float = 1e-7):
        """Forward differences: one batched run of 1 + k parameter steps + 5n state steps (all segments at once)."""
        k, n, S = self.k, self.n, self.S
        c, X0 = self.split(v)
        cs = [c] + [c * np.exp(h * e) for e in np.eye(k)]
        p0 = self.params_of(c)
        pl = plans([self.params_of(ci) for ci in cs] + [p0] * (5 * n), self.ts, self.m)
        X = np.repeat(X0[None], 1 + k + 5 * n, axis=0)
        for j in range(5 * n):
            X[1 + k + j, :, j] += h * self.scale[j]
        Y, X_end = simulate_segments(pl, X, self.U)
        r0 = self._residuals(Y[0], X_end[0], X0)
        Jm = np.zeros((r0.size, k + S * 5 * n))
        for i in range(k):
            Jm[:, i] = (self._residuals(Y[1 + i], X_end[1 + i], X0) - r0) / h
        n_out = int(self.mask.sum()) * 2 * n
        seg_of_row = np.repeat(np.arange(S), self.L)[self.mask.ravel()]
        seg_out = np.repeat(seg_of_row, 2 * n)                 # segment of every output residual
        for j in range(5 * n):
            dY = -((Y[1 + k + j] - Y[0]) / self.sigma)[self.mask].ravel() / h
            dXe = (X_end[1 + k + j] - X_end[0]) / h            # (S, 5n)
            for s in range(S):
                col = k + s * 5 * n + j
                Jm[:n_out, col] = np.where(seg_out == s, dY, 0.0)
                if s >= 1:                                     # X0[s] enters gap s-1 with +1
                    Jm[n_out + (s - 1) * 5 * n + j, col] = self.w_cont[j] * self.scale[j]
                if s < S - 1:                                  # X_end[s] enters gap s with -1
                    Jm[n_out + s * 5 * n:n_out + (s + 1) * 5 * n, col] = -dXe[s] * self.w_cont
        return Jm, r0


def fit(log: Log, st: Structure, nominal: PlantParams, fixed: dict | None = None, segment: float = 4.0,
        c_start=None, max_nfev: int = 200) -> Fit:
    """Estimate the combinations of ``st`` from ``log`` (see the module docstring).

    Parameters
    ----------
    log : the fitted log (uniform samples)
    st : the structure of the model kind
    nominal : PlantParams
        Gives the fixed values (Ra, Km, Kb, La, r, u_max, g0, masses) and the fallback start values.
    fixed : dict, optional
        Overrides of the fixed Ra, Km, Kb, La (per-joint arrays).
    segment : float
        Multiple-shooting segment length, s.
    """
    if log.n != st.n:
        raise ParamError(log.source, "n", log.n, f"the log has {log.n} joint(s), kind {st.kind} has {st.n}")
    if c_start is None:
        c0, src = equation_error_start(log, st, nominal, fixed)
    else:
        c0, src = np.asarray(c_start, float), ["given"] * len(st.names)
    L = max(10, int(round(segment / log.ts)))
    m = substeps_for(st.plant(c0, nominal, fixed, physical=False), log.ts)
    prob = _Problem(log, st, nominal, fixed, c0, L, m)
    k = prob.k
    nv = k + prob.S * 5 * st.n
    lo = np.concatenate((np.full(k, -BOUND), np.full(nv - k, -np.inf)))

    def jac(v):
        return prob.jacobian(v)[0]

    counts = []

    def solve(v0):
        out = least_squares(prob.residual, v0, jac=jac, bounds=(lo, -lo), method="trf", x_scale="jac", ftol=TOL,
                            xtol=TOL, gtol=TOL, max_nfev=max_nfev)
        counts.append((out.nfev, out.njev or 0))
        return out

    prob.set_sigma(prob.sigma, SOFT_CONTINUITY_WEIGHT)
    res = solve(np.zeros(nv))           # nearly free segments first (see SOFT_CONTINUITY_WEIGHT)
    prob.set_sigma(prob.sigma)
    for _ in range(2):                  # second pass: noise levels from the first pass's residuals
        res = solve(res.x)
        c, X0 = prob.split(res.x)
        Y, _ = simulate_segments(plans([prob.params_of(c)], log.ts, m), X0[None], prob.U)
        e = (prob.Ym - Y[0])[prob.mask]
        sigma = np.maximum(np.sqrt(np.mean(e ** 2, axis=0)), 1e-12 * prob.y_scale)
        prob.set_sigma(sigma)
    v = res.x
    total_nfev, total_njev = (int(x) for x in np.sum(counts, axis=0))
    Jm, r = prob.jacobian(v)
    n_out = int(prob.mask.sum()) * 2 * st.n
    period = input_period(log.u)
    cov = covariance(Jm, r, n_out, 2 * st.n, nv, period)
    c, X0 = prob.split(v)
    sd_log = np.sqrt(np.maximum(np.diag(cov)[:k], 0.0))
    sd = c * sd_log
    ck = cov[:k, :k]
    corr = ck / np.outer(sd_log, sd_log) if np.all(sd_log > 0) else np.full((k, k), np.nan)
    ci = np.column_stack((c - Z95 * sd, c + Z95 * sd))
    at_bound = np.abs(v[:k]) > BOUND * (1 - 1e-6)
    status = res.message + (f"; at the bound (factor 100 from the start): "
                            f"{', '.join(np.array(st.names)[at_bound])}" if at_bound.any() else "")
    return Fit(st, c, sd, ci, corr, prob.sigma, c0, src, X0, L, m, float(res.cost), total_nfev, total_njev, status,
               period)


def correlation_lags(e, most: int = 200) -> int:
    """Lags (samples) over which the residuals e (N, ny) stay correlated: the first lag where the
    mean |autocorrelation| over the channels falls inside the 95 % band 1.96/sqrt(N), at least the
    Newey-West rule 4 (N/100)^(2/9), at most ``most``."""
    e = np.asarray(e, float) - np.mean(e, axis=0)
    N = e.shape[0]
    r0 = np.maximum(np.sum(e * e, axis=0), 1e-300)
    band = Z95 / math.sqrt(N)
    rule = int(math.ceil(4 * (N / 100) ** (2 / 9)))
    for lag in range(1, min(most, N // 4)):
        if np.mean(np.abs(np.sum(e[:-lag] * e[lag:], axis=0) / r0)) < band:
            return max(rule, lag)
    return max(rule, min(most, N // 4))


def input_period(u, tol: float = PERIOD_TOL) -> int | None:
    """The period (samples) of a periodic input u (N, n), or None.

    The smallest lag P with at least two periods in the log (P <= N/2) at which the input
    repeats: rms(u[P:] - u[:-P]) <= ``tol`` rms(u - mean u), over all joints at once.  A
    periodic experiment (the multisine of ``fjedr excite`` repeats every ``period`` s)
    played by a DAQ repeats exactly; ``tol`` allows for the rounding of a CSV file.
    Lags whose difference only looks small because u is smooth are excluded: P must also
    be a local minimum of the difference, which the lag-1 difference of a smooth signal is
    not.
    """
    u = np.asarray(u, float)
    N = u.shape[0]
    uc = u - u.mean(axis=0)
    ref = float(np.sum(uc * uc)) / N
    if N < 4 or ref <= 0.0:
        return None
    F = np.fft.rfft(uc, 2 * N, axis=0)
    cross = np.fft.irfft(F * np.conj(F), 2 * N, axis=0)[:N].sum(axis=1)        # sum_t uc[t+P] uc[t]
    sq = np.cumsum(np.sum(uc * uc, axis=1))
    P = np.arange(1, N // 2 + 1)
    head = sq[N - 1 - P]                                                       # sum over t < N - P
    tail = sq[-1] - sq[P - 1]                                                  # sum over t >= P
    d = np.maximum(head + tail - 2.0 * cross[P], 0.0) / (N - P)                # mean |u[t+P] - u[t]|^2
    ok = (d <= tol * tol * ref)
    ok[1:-1] &= (d[1:-1] <= d[:-2]) & (d[1:-1] <= d[2:])
    ok[0] = False
    hit = np.flatnonzero(ok)
    return int(P[hit[0]]) if hit.size else None


def covariance(Jm, r, n_out: int, ny: int, nv: int, period: int | None = None):
    """Covariance of the estimate: H^-1 S H^-1 (H = J^T J) with S a Newey-West estimate of the
    covariance of the score J^T r over the correlated output residuals.

    The residuals of a quantised sensor are not white.  The rounding error of a slowly moving
    angle repeats from sample to sample: the Bartlett-weighted sum of the score's
    autocovariances up to :func:`correlation_lags` accounts for that.  And the rounding error
    is a function of the true angle, so when the input is periodic (``period`` samples, see
    :func:`input_period`) the plant's steady response repeats every period and so do its
    rounding errors: samples one, two, ... periods apart carry the same error, and a log of
    three periods holds the quantisation errors of about one.  With ``period`` the scores of
    the samples at the same phase of the period are summed first (one cluster per phase; the
    Newey-West sum then runs over the phases, cyclically), so that correlation enters S.
    The continuity rows enter H only (their residuals are zero at the optimum of the
    constrained problem).
    """
    H_inv = np.linalg.pinv(Jm.T @ Jm)
    r_out = r[:n_out]
    N = n_out // ny
    g = (Jm[:n_out] * r_out[:, None]).reshape(N, ny, nv).sum(axis=1)          # score per sample (N, nv)
    lags = correlation_lags(r_out.reshape(N, ny))
    cyclic = period is not None and 2 * period <= N
    if cyclic:
        phase = np.zeros((period, nv))
        np.add.at(phase, np.arange(N) % period, g)                              # score per phase of the period
        g = phase
        lags = min(lags, period // 2)
    S = g.T @ g
    for lag in range(1, lags + 1):
        G = (np.roll(g, lag, axis=0).T @ g) if cyclic else g[lag:].T @ g[:-lag]
        S += (1.0 - lag / (lags + 1.0)) * (G + G.T)
    scale = N / max(1, N - nv / ny)                                              # small-sample correction
    return scale * H_inv @ S @ H_inv


# --------------------------------------------------------------------------- validation
def simulate_log(p: PlantParams, log: Log, x0=None, fit_rows: int | None = None, m: int | None = None):
    """Simulated outputs (N, 2n) of plant ``p`` driven by the log's voltages, from ``x0``.

    Without ``x0`` the initial state is estimated, as MATLAB's ``compare`` does, by least
    squares of the first ``fit_rows`` samples (default 1 s) with the plant fixed.
    Returns (Y, x0).
    """
    m = m or substeps_for(p, log.ts)
    pl = plans([p], log.ts, m)
    U = log.u[None]
    if x0 is None:
        rows = min(log.u.shape[0], fit_rows or max(50, int(round(1.0 / log.ts))))
        init = _initial_states(log, [0], p, None)[0]
        scale = np.maximum(np.abs(_initial_states(log, slice(None), p, None)).max(axis=0), 1e-6)
        y = log.y[:rows]
        sig = np.maximum(np.std(log.y, axis=0), 1e-12)

        def res(w):
            Y, _ = simulate_segments(pl, (init + w * scale)[None, None], U[:, :rows])
            return ((Y[0, 0] - y) / sig).ravel()

        sol = least_squares(res, np.zeros(init.size), method="lm", xtol=1e-12, ftol=1e-12)
        x0 = init + sol.x * scale
    Y, _ = simulate_segments(pl, np.asarray(x0, float)[None, None], U)
    return Y[0, 0], x0


def fit_percent(y, yhat) -> np.ndarray:
    """fit % = 100 (1 - ||y - yhat|| / ||y - mean(y)||) per column (as MATLAB's ``compare``)."""
    y, yhat = np.asarray(y, float), np.asarray(yhat, float)
    return 100.0 * (1.0 - np.linalg.norm(y - yhat, axis=0) / np.linalg.norm(y - y.mean(axis=0), axis=0))


def correlations(e, u, lags: int = 25) -> dict:
    """Residual analysis: normalised autocorrelation of each residual e (N, ny), lags 0..lags, and
    cross-correlation with each input u (N, nu), lags -lags..lags, with the 95 % band 1.96/sqrt(N).

    For a model that explains the data, both stay inside the band but for about 5 % of the lags.
    """
    e = np.asarray(e, float) - np.mean(e, axis=0)
    u = np.asarray(u, float) - np.mean(u, axis=0)
    N = e.shape[0]
    band = Z95 / math.sqrt(N)
    auto, cross = [], []
    for j in range(e.shape[1]):
        r0 = float(e[:, j] @ e[:, j]) or 1.0
        auto.append([float(e[:N - k, j] @ e[k:, j]) / r0 for k in range(lags + 1)])
        row = []
        for i in range(u.shape[1]):
            ru = float(u[:, i] @ u[:, i]) or 1.0
            norm = math.sqrt(r0 * ru)
            row.append([float((e[k:, j] @ u[:N - k, i]) if k >= 0 else (e[:N + k, j] @ u[-k:, i])) / norm
                        for k in range(-lags, lags + 1)])
        cross.append(row)
    auto, cross = np.array(auto), np.array(cross)
    return {"lags": lags, "band95": band, "autocorrelation": auto.tolist(), "cross_correlation_u": cross.tolist(),
            "auto_outside_band": [float(np.mean(np.abs(a[1:]) > band)) for a in auto],
            "cross_outside_band": [[float(np.mean(np.abs(c) > band)) for c in row] for row in cross]}
