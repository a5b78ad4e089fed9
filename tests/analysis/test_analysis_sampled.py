"""The sampled-data loop (fjedr.analysis.sampled) predicts the nonlinear loop."""
from __future__ import annotations

import dataclasses

import control as ct
import numpy as np

import fjedr.analysis as an
from fjedr.core.baseline import BaselineController, load_baseline
from fjedr.core.integrate import Integrator
from fjedr.core.params import load_plant
from fjedr.core.plant import Plant
from fjedr.sim.loop import simulate


def _no_quantisation(p):
    return dataclasses.replace(p, measurement=dataclasses.replace(p.measurement, quantum=0.0, noise_std=0.0))


def test_sampled_linearisation_predicts_the_nonlinear_loop():
    """Product of the loop matrices M_k vs the propagated difference of two nonlinear runs."""
    p = _no_quantisation(load_plant("single_link_rig"))
    n, ts, k0, m = 1, 0.01, 300, 40
    ctrl = BaselineController(load_baseline({}, n), n, ts, p.joint.r, p.joint.u_max)
    rec = an.linearize.Recorder(ctrl, range(k0, k0 + m))
    res = simulate(p, rec, stop_time=5.0, ts=ts)
    X = np.column_stack([res.joint(b, n) for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")])
    UA = res.joint("u_applied", n)
    psys = an.plant_nlsys(p)
    Mprod = None
    for k in range(k0, k0 + m):
        lin = ct.linearize(psys, X[k], np.concatenate((UA[k], np.zeros(n))))
        sd = an.sampled_loop(ctrl, rec.records[k], np.asarray(lin.A), np.asarray(lin.B)[:, :n],
                            np.asarray(lin.C)[:2 * n], ts)
        Mprod = sd["M"] if Mprod is None else sd["M"] @ Mprod
    integ = Integrator(Plant(p))
    state0 = rec.records[k0]["state"]
    c0, spec = an.flatten_state(state0)

    def run(x, c):
        ctrl.set_state(an.stepmap._unflatten_into(state0, spec, c))
        for k in range(k0, k0 + m):
            u = ctrl.step(k * ts, x[:n], x[2 * n:3 * n])
            x = integ.step(x, ts, u)
        return np.concatenate((x, an.flatten_state(ctrl.get_state())[0]))

    rng = np.random.default_rng(7)
    dx, dc = 1e-5 * rng.standard_normal(5 * n), 1e-5 * rng.standard_normal(c0.size)
    diff = 0.5 * (run(X[k0] + dx, c0 + dc) - run(X[k0] - dx, c0 - dc))
    pred = Mprod @ np.concatenate((dx, dc))
    assert np.max(np.abs(diff - pred)) <= 0.02 * np.max(np.abs(diff))
