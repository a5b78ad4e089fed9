"""The linearised discrete controller step (fjedr.analysis.stepmap): its equations, and the weight modes it removes."""
from __future__ import annotations


import numpy as np

import fjedr.analysis as an
from fjedr.core.baseline import BaselineController, load_baseline
from fjedr.core.params import load_plant
from fjedr.sim.loop import simulate


def test_discrete_baseline_step_map_matches_its_equations():
    """Hand-written Jacobian of the P-PI cascade step (module docstring of fjedr.core.baseline)."""
    ts, tau, kp, kv, Ti, r = 0.01, 0.02, 4.0, 1.5, 0.2, 0.5
    ctrl = BaselineController(load_baseline({"kp": kp, "kv": kv, "Ti": Ti, "tau_v": tau}, 1), 1, ts, [r], [100.0])
    ctrl.step(0.0, [0.1], [0.2])
    ctrl.step(0.01, [0.11], [0.25])
    state = ctrl.get_state()
    jac = an.discrete_controller_jacobian(ctrl, state, 0.02, np.array([0.12]), np.array([0.3]))
    # controller state c: the integrator, the previous motor angle, the derivative memory
    keys = [path[-1] for path, _ in jac["spec"]]
    assert len(keys) == 3 and keys[0] == "x_I"
    perm = [0, 1, 2]                          # this test's order: [x_I, theta_m_prev, dtheta_m memory]
    a = 1.0 / (tau + ts)
    # y_new = a (tau y + theta_m - theta_m_prev); w = r y_new; ew = w_ref - w; u = kv ew + x_I
    dy = np.array([0.0, -a, a * tau])        # d y_new / d c
    dew = -r * dy
    H_c = kv * dew + np.array([1.0, 0.0, 0.0])
    F_c = np.vstack([np.array([1.0, 0.0, 0.0]) + ts * kv / Ti * dew, [0.0, 0.0, 0.0], dy])
    dew_y = np.array([-kp, -r * a])          # d ew / d [theta, theta_m]
    H_y = kv * dew_y
    F_y = np.vstack([ts * kv / Ti * dew_y, [0.0, 1.0], [0.0, a]])
    if "prev" not in keys[1]:                 # the state dict may list the two memories the other way
        perm = [0, 2, 1]
    H_c, F_c, F_y = H_c[perm], F_c[np.ix_(perm, perm)], F_y[perm]
    np.testing.assert_allclose(jac["H_c"], [H_c], atol=1e-8)
    np.testing.assert_allclose(jac["F_c"], F_c, atol=1e-8)
    np.testing.assert_allclose(jac["H_y"], [H_y], atol=1e-8)
    np.testing.assert_allclose(jac["F_y"], F_y, atol=1e-8)
    assert ctrl.get_state() == state                  # left as found


def test_weight_modes_removed_exactly():
    """With sigma > 0 the removed sampled modes sit at 1 - Ts sigma / q; the rest is unchanged."""
    from fjedr.core.controller import FatController
    from fjedr.core.fat_params import load_controller

    p = load_plant("single_link_rig")
    prm = load_controller({"K_D": 2.0, "alpha": 5.0, "sigma_D": 0.5, "sigma_C": 0.5, "sigma_g": 0.2,
                           "sigma_eta": 1.0, "Q_D": 10.0, "Q_C": 10.0, "Q_g": 1.0, "Q_eta": 10.0},
                          1, r=p.joint.r, u_max=p.joint.u_max)
    ctrl = FatController(prm, 1, 0.01)
    rec = an.linearize.Recorder(ctrl, [120])
    simulate(p, rec, stop_time=2.0, ts=0.01)
    r = rec.records[120]
    jac = an.discrete_controller_jacobian(ctrl, r["state"], r["t"], r["theta"], r["theta_m"], weights="adaptive")
    g = ctrl.gains
    z = np.sin(g.kw * r["t"] + g.phase)
    z[0] = 1.0
    Fr, _, _, _, removed = an.reduce_weight_modes(jac["F_c"], jac["F_y"], jac["H_c"], jac["W_slice"], z)
    expect = sorted([1 - 0.01 * 0.5 / 10] * 8 + [1 - 0.01 * 0.2 / 1] * 4 + [1 - 0.01 * 1.0 / 10] * 4)
    np.testing.assert_allclose(sorted(removed), expect, atol=1e-7)
    full = np.sort_complex(np.linalg.eigvals(jac["F_c"]))
    both = np.sort_complex(np.concatenate((np.linalg.eigvals(Fr), removed)))
    np.testing.assert_allclose(full, both, atol=1e-6)
