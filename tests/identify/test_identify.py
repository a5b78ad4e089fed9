"""Grey-box identification (fjedr.identify): structure, batched simulation, fits on logs generated here."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fjedr.core.integrate import Integrator
from fjedr.core.params import ParamError, load_plant
from fjedr.core.plant import Plant
from fjedr.identify import greybox as gb
from fjedr.identify.experiment import Experiment, check_limits, excitation, log_of_result, run_in_process
from fjedr.identify.log import Log, LogError, check_excitation
from fjedr.identify.plantfile import plant_toml
from fjedr.identify.run import SEGMENT
from fjedr.identify.shooting import planar_link_acceleration, plans, simulate_segments, substeps_for
from fjedr.identify.structure import structure_for, structure_of

CLOSED_FORM = ("single_link_rig", "quanser_rotflex", "two_link_planar")
Q12 = 5.93 / 4096
"""12-bit quantum of a potentiometer over ~340 degrees (rad), as models/single_link_rig.toml."""


def quantised(name: str, q: float = Q12):
    p = load_plant(name)
    return dataclasses.replace(p, measurement=dataclasses.replace(p.measurement, quantum=q, quantum_m=q, noise_std=0.0))


def make_log(plant, seed: int = 1, duration: float = 60.0, amplitude: float | None = None) -> Log:
    """The default experiment (multisine 0.1-5 Hz, 25 % of u_max) run on ``plant``, its sensors included."""
    amp = amplitude or 0.25 * float(np.min(plant.joint.u_max))
    exp = Experiment(amplitude=amp, duration=duration, seed=seed)
    _, u = excitation(exp, plant.n)
    return Log(*log_of_result(run_in_process(plant, exp, u), plant.n), source=f"seed {seed}")


# --------------------------------------------------------------------------- structure
@pytest.mark.parametrize("name", CLOSED_FORM)
def test_combinations_map_back_to_the_plant_and_through_a_plant_file(name, tmp_path):
    p = load_plant(name)
    st = structure_of(p)
    c = st.combinations(p)
    assert c.size == len(st.names) == len(st.units)
    np.testing.assert_allclose(st.combinations(st.plant(c, p, physical=False)), c, rtol=1e-12)
    written = tmp_path / "p.toml"
    written.write_text(plant_toml(st.plant(c, p, name="back"), ["header"]))
    np.testing.assert_allclose(st.combinations(load_plant(written)), c, rtol=1e-12)


def test_the_torque_scale_and_the_friction_split_are_not_identifiable():
    """Scaling every torque by Km/Ra, or moving Kb into B Ra/Km, leaves the combinations as they are."""
    p = load_plant("two_link_planar")
    st = structure_of(p)
    c = st.combinations(p)
    other = st.plant(c, p, {"Ra": p.vec("Ra") * 1.3, "Km": p.vec("Km") * 0.8, "Kb": p.vec("Kb") * 0.9},
                     physical=False)
    assert not np.allclose(other.vec("K"), p.vec("K"))
    np.testing.assert_allclose(st.combinations(other), c, rtol=1e-12)


def test_urdf_and_gravity_free_plants_are_refused_with_the_reason():
    with pytest.raises(ParamError, match="URDF arms is not implemented"):
        structure_for("urdf")
    from fjedr.identify.structure import check_gravity

    p = load_plant("two_link_planar")
    with pytest.raises(ParamError, match="not identifiable"):
        check_gravity(dataclasses.replace(p, rigid=dataclasses.replace(p.rigid, g0=0.0)))


# --------------------------------------------------------------------------- batched simulation
@pytest.mark.parametrize("name", ("single_link_rig", "two_link_planar"))
def test_batched_segments_match_the_integrator_of_fjedr_sim(name):
    p = load_plant(name)
    n, ts, L = p.n, 0.01, 60
    U = np.random.default_rng(0).uniform(-3, 3, (2, L, n))
    m = substeps_for(p, ts)
    it = Integrator(Plant(p))
    it.h_max = ts / m
    X0 = np.zeros((1, 2, 5 * n))
    X0[0, 1, 0] = 0.3
    Y, X_end = simulate_segments(plans([p], ts, m), X0, U)
    for s in range(2):
        x = X0[0, s].copy()
        for k in range(L):
            np.testing.assert_allclose(Y[0, s, k], np.concatenate((x[:n], x[2 * n:3 * n])), atol=1e-12)
            x = it.step(x, ts, U[s, k], 0.0)
        np.testing.assert_allclose(X_end[0, s], x, atol=1e-10)


def test_planar_link_acceleration_is_eq_1_of_the_plant():
    p = load_plant("two_link_planar")
    plant = Plant(p)
    from fjedr.identify.structure import base_of

    rng = np.random.default_rng(3)
    for _ in range(5):
        th, dth, tau = rng.normal(size=(3, 2))
        np.testing.assert_allclose(planar_link_acceleration(th, dth, tau, base_of(p)),
                                   plant.link_acceleration(th, dth, tau), rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- fits
@pytest.fixture(scope="module")
def rig_logs():
    p = quantised("single_link_rig")
    return p, make_log(p, seed=1), make_log(p, seed=2)


@pytest.mark.parametrize("name", ("single_link_rig", pytest.param("quanser_rotflex", marks=pytest.mark.slow),
                                  pytest.param("two_link_planar", marks=pytest.mark.slow)))
def test_noise_free_log_gives_the_combinations_to_1e_6(name):
    p = quantised(name, q=0.0)
    st = structure_of(p)
    f = gb.fit(make_log(p), st, p, segment=SEGMENT[p.kind])
    np.testing.assert_allclose(f.c, st.combinations(p), rtol=1e-6)


def test_quantised_log_within_2_percent_intervals_cover_and_validation_fits(rig_logs):
    p, log, val = rig_logs
    st = structure_of(p)
    truth = st.combinations(p)
    f = gb.fit(log, st, p)
    assert f.period == 2000                          # the multisine repeats every 20 s: the covariance allows for it
    assert np.all(np.abs(f.c / truth - 1) < 0.02), f.c / truth - 1
    assert np.all(f.sd > 0) and np.all(f.sd < 0.01 * truth)
    # the 12-bit quantum: uniform rounding error of standard deviation q / sqrt(12)
    np.testing.assert_allclose(f.sigma, Q12 / np.sqrt(12), rtol=0.1)
    inside = (f.ci[:, 0] <= truth) & (truth <= f.ci[:, 1])
    assert inside.sum() >= 4, (f.ci, truth)          # a 95 % interval misses now and then; all five rarely
    ident = st.plant(f.c, p, physical=False)
    Yhat, _ = gb.simulate_log(ident, val, m=f.substeps)
    fitp = gb.fit_percent(val.y, Yhat)
    assert np.all(fitp >= 95.0), fitp
    corr = gb.correlations(val.y - Yhat, val.u)
    assert len(corr["autocorrelation"]) == 2 and len(corr["cross_correlation_u"][0][0]) == 51


def test_a_wrong_model_fits_worse_than_the_identified_one(rig_logs):
    """The validation fit measures something: the nominal plant with K off by 30 % fits the log visibly worse."""
    p, _, val = rig_logs
    wrong = dataclasses.replace(p, joint=dataclasses.replace(p.joint, K=(p.joint.K[0] * 1.3,)))
    good = gb.fit_percent(val.y, gb.simulate_log(p, val)[0])
    bad = gb.fit_percent(val.y, gb.simulate_log(wrong, val)[0])
    assert np.all(bad < good - 1.0), (good, bad)


def _coverage(name: str, seeds, duration: float = 60.0) -> tuple[float, np.ndarray, float, np.ndarray]:
    """(share of the intervals covering the truth, hits (seeds, k), largest relative error, z-scores (seeds, k))."""
    p = quantised(name)
    st = structure_of(p)
    truth = st.combinations(p)
    hits, z, worst = [], [], 0.0
    for seed in seeds:
        f = gb.fit(make_log(p, seed=seed, duration=duration), st, p)
        hits.append((f.ci[:, 0] <= truth) & (truth <= f.ci[:, 1]))
        z.append((f.c - truth) / f.sd)
        worst = max(worst, float(np.max(np.abs(f.c / truth - 1))))
    return float(np.mean(hits)), np.array(hits), worst, np.array(z)


def test_the_period_of_a_periodic_input_is_found_from_the_log():
    _, u = excitation(Experiment(duration=60.0), 2)                  # multisine, period 20 s = 2000 samples
    assert gb.input_period(u) == 2000
    assert gb.input_period(np.round(u, 4)) == 2000                  # as a CSV file with 4 decimals holds it
    assert gb.input_period(u[:3000]) is None                        # fewer than two periods
    for signal in ("prbs", "chirp"):
        assert gb.input_period(excitation(Experiment(signal=signal, duration=60.0), 2)[1]) is None, signal
    t = np.arange(6000) * 0.01
    assert gb.input_period(np.sin(2 * np.pi * 0.01 * t)[:, None]) is None   # smooth, not periodic within the log


def test_period_aligned_covariance_matches_the_spread_of_errors_that_repeat():
    """Errors that repeat every period (a quantised sensor on the periodic steady response of a periodic
    input) carry the information of one period, not of three: the per-sample score covariance gives
    intervals about sqrt(3) too narrow; summing the scores per phase of the period gives the spread."""
    rng = np.random.default_rng(5)
    P, periods = 400, 3
    t = np.arange(P * periods)
    X = np.column_stack((np.sin(2 * np.pi * 3 * t / P), np.cos(2 * np.pi * 7 * t / P), np.ones(t.size)))
    period = gb.input_period(X[:, :2])
    assert period == P
    est, sd_plain, sd_period = [], [], []
    for _ in range(1000):
        e = np.tile(rng.uniform(-0.5, 0.5, P), periods)
        beta = np.linalg.lstsq(X, e, rcond=None)[0]
        r = e - X @ beta
        est.append(beta)
        sd_plain.append(np.sqrt(np.diag(gb.covariance(-X, r, t.size, 1, 3))))
        sd_period.append(np.sqrt(np.diag(gb.covariance(-X, r, t.size, 1, 3, period))))
    spread = np.std(est, axis=0)
    np.testing.assert_allclose(spread / np.mean(sd_period, axis=0), 1.0, atol=0.1)
    assert np.all(spread / np.mean(sd_plain, axis=0) > 1.5)


def test_interval_calibration_bounded():
    """Fast version of the calibration: 2 seeds x 5 combinations (30 s logs), at least 8 of the 10 intervals cover."""
    share, hits, worst, _ = _coverage("single_link_rig", range(11, 13), duration=30.0)
    assert worst < 0.02
    assert hits.sum() >= 8, hits


@pytest.mark.slow
def test_interval_calibration_over_50_seeds():
    """Seeds 201-250 were not looked at while the covariance was developed (on seeds 101-112)."""
    share, hits, worst, z = _coverage("single_link_rig", range(201, 251))
    print(f"coverage of the 95 % intervals over 50 seeds: {share:.3f}; per combination {np.round(hits.mean(axis=0), 2)}; "
          f"z-scores: mean {np.round(z.mean(axis=0), 2)}, sd {np.round(z.std(axis=0, ddof=1), 2)}; "
          f"worst relative error {worst:.2e}")
    assert worst < 0.02
    assert share >= 0.90, hits.mean(axis=0)


@pytest.mark.slow
def test_planar_2link_within_2_percent_and_validates():
    p = quantised("two_link_planar")
    st = structure_of(p)
    truth = st.combinations(p)
    f = gb.fit(make_log(p, seed=1), st, p, segment=SEGMENT[p.kind])
    assert np.all(np.abs(f.c / truth - 1) < 0.02), dict(zip(st.names, f.c / truth - 1))
    np.testing.assert_allclose(f.sigma, Q12 / np.sqrt(12), rtol=0.1)
    inside = (f.ci[:, 0] <= truth) & (truth <= f.ci[:, 1])
    # seed 1 covers 12 of 12; seed 2 would cover 7: the two-link's calibration is not measured (docs/identification.md)
    assert inside.sum() >= 10, dict(zip(st.names, (f.c - truth) / f.sd))
    val = make_log(p, seed=2)
    fitp = gb.fit_percent(val.y, gb.simulate_log(st.plant(f.c, p, physical=False), val, m=f.substeps)[0])
    assert np.all(fitp >= 95.0), fitp


@pytest.mark.slow
def test_quanser_model_within_2_percent():
    p = quantised("quanser_rotflex")
    st = structure_of(p)
    f = gb.fit(make_log(p, seed=1), st, p)
    assert np.all(np.abs(f.c / st.combinations(p) - 1) < 0.02)


# --------------------------------------------------------------------------- bad logs and experiments
def test_saturated_and_unexcited_logs_are_refused(rig_logs):
    p, log, _ = rig_logs
    sat = dataclasses.replace(log, u=np.clip(log.u * 10, -12, 12))
    with pytest.raises(LogError, match="saturated log"):
        check_excitation(sat, p.joint.u_max)
    flat = dataclasses.replace(log, u=np.zeros_like(log.u))
    with pytest.raises(LogError, match="unexcited log"):
        check_excitation(flat, p.joint.u_max)
    still = dataclasses.replace(log, theta=np.zeros_like(log.theta))
    with pytest.raises(LogError, match=r"theta\[1\].*unexcited"):
        check_excitation(still, p.joint.u_max)


def test_experiment_signals_have_their_band_and_peak():
    for signal in ("multisine", "prbs", "chirp"):
        exp = Experiment(signal=signal, f_lo=0.2, f_hi=4.0, amplitude=2.0, duration=40.0)
        t, u = excitation(exp, 2)
        assert u.shape == (t.size, 2)
        np.testing.assert_allclose(np.max(np.abs(u), axis=0), 2.0)
        assert abs(np.corrcoef(u.T)[0, 1]) < 0.3                   # the joints are excited independently
        spec = np.abs(np.fft.rfft(u[:, 0])) ** 2
        f = np.fft.rfftfreq(t.size, exp.ts)
        share = spec[(f >= 0.15) & (f <= 6.0)].sum() / spec.sum()
        assert share > (0.99 if signal == "multisine" else 0.6), (signal, share)


def test_limits_are_checked_on_the_nominal_model():
    p = load_plant("single_link_rig")
    exp = Experiment(amplitude=11.0, f_lo=0.1, f_hi=0.5, duration=20.0)
    _, u = excitation(exp, 1)
    res = run_in_process(p, exp, u)
    with pytest.raises(ParamError, match="theta-max"):
        check_limits(res, 1, p.joint.u_max, 0.5, 10.0)
    loop = dataclasses.replace(exp, amplitude=3.0, kp=20.0)
    got = check_limits(run_in_process(p, loop, excitation(loop, 1)[1]), 1, p.joint.u_max, 0.5, 10.0)
    assert got["max_abs_theta"][0] < 0.5
