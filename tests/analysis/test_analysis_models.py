"""python-control models of plant and controllers (fjedr.analysis.models), against hand-derived results and the integrator."""
from __future__ import annotations


import control as ct
import numpy as np
import pytest

import fjedr.analysis as an
from fjedr.core.baseline import BaselineController, load_baseline
from fjedr.core.integrate import Integrator, jacobian
from fjedr.core.params import load_plant
from fjedr.core.plant import Plant
from fjedr.sim.loop import simulate


def _gravity_stiffness_and_inertia(p):
    """dg/dtheta(0) and D(0), written from the parameters (closed forms), or by Pinocchio for URDF."""
    r = p.rigid
    if p.kind == "single_link":
        return np.array([[r.m * r.g0 * r.lc]]), np.array([[r.I + r.m * r.lc ** 2]])
    if p.kind == "planar_2link":
        a = r.I1 + r.I2 + r.m1 * r.lc1 ** 2 + r.m2 * (r.l1 ** 2 + r.lc2 ** 2)
        b = r.m2 * r.l1 * r.lc2
        d = r.I2 + r.m2 * r.lc2 ** 2
        g1 = r.g0 * (r.m1 * r.lc1 + r.m2 * r.l1)
        g2 = r.g0 * r.m2 * r.lc2
        return np.array([[g1 + g2, g2], [g2, g2]]), np.array([[a + 2 * b, d + b], [d + b, d]])
    import pinocchio as pin  # URDF arms: analytic derivatives from Pinocchio, not finite differences

    model = pin.buildModelFromUrdf(r.urdf)
    model.gravity.linear = np.array([0.0, 0.0, -r.g0])
    data = model.createData()
    q = np.zeros(model.nq)
    G = np.array(pin.computeGeneralizedGravityDerivatives(model, data, q))
    M = np.array(pin.crba(model, data, q))
    return G, np.triu(M) + np.triu(M, 1).T


def _hand_A_B(p):
    """A, B of eqs. (1)-(3) linearised at rest (theta = theta_m = 0, no current)."""
    n = p.n
    K, J, Bm, r, Km, Kb, La, Ra = (np.diag(p.vec(k)) for k in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra"))
    G, D0 = _gravity_stiffness_and_inertia(p)
    Di = np.linalg.inv(D0)
    Ji = np.linalg.inv(J)
    I, Z = np.eye(n), np.zeros((n, n))
    A = np.block([
        [Z, I, Z, Z, Z],
        [-Di @ (K + G), Z, Di @ K @ r, Z, Z],
        [Z, Z, Z, I, Z],
        [Ji @ r @ K, Z, -Ji @ r @ r @ K, -Ji @ Bm, Ji @ Km],
        [Z, Z, Z, -np.linalg.inv(La) @ Kb, -np.linalg.inv(La) @ Ra],
    ])
    B = np.vstack([Z, Z, Z, Z, np.linalg.inv(La)])
    return A, B


def test_plant_linearisation_at_rest_matches_hand_derived(model_name):
    p = load_plant(model_name)
    n = p.n
    sys = an.plant_nlsys(p)
    assert sys.state_labels[:n] == [f"theta[{i + 1}]" for i in range(n)]
    assert sys.input_labels == [f"u[{i + 1}]" for i in range(n)] + [f"phi[{i + 1}]" for i in range(n)]
    lin = ct.linearize(sys, np.zeros(5 * n), np.zeros(2 * n))
    A, B = _hand_A_B(p)
    scale = np.abs(A).max(axis=1, keepdims=True) + 1e-300
    np.testing.assert_allclose(np.asarray(lin.A) / scale, A / scale, atol=2e-6)
    np.testing.assert_allclose(np.asarray(lin.B)[:, :n], B, rtol=1e-9, atol=1e-9 * np.abs(B).max())
    np.testing.assert_allclose(np.asarray(lin.B)[:, n:], -B, rtol=1e-9, atol=1e-9 * np.abs(B).max())
    C = np.zeros((3 * n, 5 * n))
    C[:n, :n] = np.eye(n)
    C[n:2 * n, 2 * n:3 * n] = np.eye(n)
    C[2 * n:, n:2 * n] = np.eye(n)
    np.testing.assert_allclose(np.asarray(lin.C), C, atol=1e-9)
    np.testing.assert_allclose(np.asarray(lin.D), 0.0, atol=1e-12)


def test_nlsys_plant_responds_like_the_integrator(model_name):
    """input_output_response of the nlsys vs fjedr.core.integrate, same piecewise-constant voltage."""
    p = load_plant(model_name)
    n = p.n
    plant = Plant(p)
    integ = Integrator(plant)
    sys = an.plant_nlsys(p)
    rng = np.random.default_rng(3)
    dt, steps = 0.01, 30
    U = 0.05 * rng.standard_normal((steps, n))       # small signal, V
    x_i = np.zeros(5 * n)
    x_c = np.zeros(5 * n)
    worst = 0.0
    for k in range(steps):
        x_i = integ.step(x_i, dt, U[k])
        uu = np.concatenate((U[k], np.zeros(n)))
        resp = ct.input_output_response(sys, [k * dt, (k + 1) * dt], np.column_stack([uu, uu]), x_c,
                                        solve_ivp_method="LSODA", solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-13})
        x_c = np.asarray(resp.states)[:, -1]
        worst = max(worst, np.max(np.abs(x_i[:n] - x_c[:n])), np.max(np.abs(x_i[2 * n:3 * n] - x_c[2 * n:3 * n])))
    assert np.max(np.abs(x_c[:n])) > 1e-4          # the test moved the arm
    assert worst <= 1e-6


def test_zoh_of_the_linearised_plant_is_the_integrator_step_jacobian():
    p = load_plant("single_link_rig")
    n = p.n
    integ = Integrator(Plant(p))
    lin = ct.linearize(an.plant_nlsys(p), np.zeros(5 * n), np.zeros(2 * n))
    Pd = ct.sample_system(ct.ss(lin.A, np.asarray(lin.B)[:, :n], lin.C, 0), 0.01, method="zoh")
    Jx = jacobian(lambda x: integ.step(x, 0.01, np.zeros(n)), np.zeros(5 * n), eps=1e-7)
    Ju = jacobian(lambda u: integ.step(np.zeros(5 * n), 0.01, u), np.zeros(n), eps=1e-7)
    np.testing.assert_allclose(np.asarray(Pd.A), Jx, atol=1e-6 * np.abs(Jx).max())
    np.testing.assert_allclose(np.asarray(Pd.B), Ju, atol=1e-6 * np.abs(Ju).max())


def test_signal_names_connect_plant_and_controller():
    p = load_plant("two_link_planar")
    ctrl = BaselineController(load_baseline({}, 2), 2, 0.01,
                              p.joint.r, p.joint.u_max)
    loop = an.closed_loop(an.plant_nlsys(p), an.controller_nlsys(ctrl))
    assert loop.nstates == 10 + 4
    assert loop.input_labels == ["phi[1]", "phi[2]", "d_u[1]", "d_u[2]"]
    assert {"u[2]", "u_ctrl[2]", "theta_m[1]"} <= set(loop.output_labels)
    with_ref = an.closed_loop(an.plant_nlsys(p), an.controller_nlsys(ctrl, reference_input=True))
    assert with_ref.input_labels[-2:] == ["r[1]", "r[2]"]


def _baseline_rig():
    p = load_plant("single_link_rig")
    return p, BaselineController(load_baseline({}, 1), 1, 0.01, p.joint.r, p.joint.u_max)


def test_break_point_closes_the_loop_it_cuts():
    """Linearised: u = K P u + d_u, so the closed loop from d_u to u is (1 - K P)^-1 of the open loop."""
    p, ctrl = _baseline_rig()
    psys, csys = an.plant_nlsys(p), an.controller_nlsys(ctrl, reference_input=True)
    x = np.zeros(psys.nstates + csys.nstates)
    t = 1.3                                              # a time where the reference moves
    cl = ct.linearize(an.closed_loop(psys, csys), x, np.zeros(3), t=t, copy_names=True)
    ol = ct.linearize(an.open_loop(psys, csys), x, np.zeros(3), t=t, copy_names=True)
    i_du, i_u = cl.input_labels.index("d_u[1]"), ol.input_labels.index("u[1]")
    o_u, o_uc = cl.output_labels.index("u[1]"), ol.output_labels.index("u_ctrl[1]")
    for s in (0.3j, 2j, 30j, 1 + 5j):
        kp = ol(s)[o_uc, i_u]
        assert cl(s)[o_u, i_du] == pytest.approx(1.0 / (1.0 - kp), rel=1e-6)


def test_reference_input_enters_like_the_reference():
    """Baseline: theta enters only through theta_d - theta, so r and theta have opposite columns."""
    p, ctrl = _baseline_rig()
    csys = an.controller_nlsys(ctrl, reference_input=True)
    k = ct.linearize(csys, np.zeros(csys.nstates), np.zeros(3), t=0.7, copy_names=True)
    i_th, i_r = k.input_labels.index("theta[1]"), k.input_labels.index("r[1]")
    B, D = np.asarray(k.B), np.asarray(k.D)
    assert np.abs(D[:, i_r]).max() > 0
    np.testing.assert_allclose(B[:, i_r], -B[:, i_th], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(D[:, i_r], -D[:, i_th], rtol=1e-6, atol=1e-9)


def test_continuous_controller_reproduces_the_discrete_command_at_the_point():
    p = load_plant("single_link_rig")
    from fjedr.core.controller import FatController
    from fjedr.core.fat_params import load_controller

    fat = FatController(load_controller({"tau_v": 0.02, "tau_md": 0.01, "K_D": 2.0, "alpha": 5.0},
                                        1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01)
    base = BaselineController(load_baseline({"tau_v": 0.02}, 1), 1, 0.01, p.joint.r, p.joint.u_max)
    for ctrl in (fat, base):
        rec = an.linearize.Recorder(ctrl, [150])
        simulate(p, rec, stop_time=2.0, ts=0.01)
        r = rec.records[150]
        for weights in (("frozen", "adaptive") if ctrl is fat else ("frozen",)):
            sys = an.controller_nlsys(ctrl, weights=weights)
            xc, params = an.controller_op(ctrl, r["state"], r["diag"], r["theta"], weights)
            u = sys.output(r["t"], xc, np.concatenate((r["theta"], r["theta_m"])), params=params)
            np.testing.assert_allclose(u, r["diag"]["u_unsat"], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("regressor", ["measured", "desired"])
def test_continuous_fat_model_follows_the_regressor_option(regressor):
    """With D/C learnt, the continuous controller's command at a point equals the discrete one for either regressor."""
    p = load_plant("single_link_rig")
    from fjedr.core.controller import FatController
    from fjedr.core.fat_params import load_controller

    table = {"tau_v": 0.02, "tau_md": 0.01, "K_D": 2.0, "alpha": 5.0, "Q_D": 0.3, "Q_C": 0.3, "regressor": regressor}
    fat = FatController(load_controller(table, 1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01)
    rec = an.linearize.Recorder(fat, [150])
    simulate(p, rec, stop_time=2.0, ts=0.01)
    r = rec.records[150]
    assert np.abs(np.asarray(r["diag"]["D_hat"])).max() > 1e-6  # D is being learnt: the regressor matters
    sys = an.controller_nlsys(fat, weights="adaptive")
    xc, params = an.controller_op(fat, r["state"], r["diag"], r["theta"], "adaptive")
    u = sys.output(r["t"], xc, np.concatenate((r["theta"], r["theta_m"])), params=params)
    np.testing.assert_allclose(u, r["diag"]["u_unsat"], rtol=1e-9, atol=1e-9)


def test_continuous_fat_model_with_the_eta_observer_reproduces_the_discrete_command():
    """docs/derivation.md section 9: the observer and lead filters as continuous states (w = x - tau_eq y);
    at a recorded sample the model's output is the discrete step's unclipped command."""
    import dataclasses

    from fjedr.core.controller import FatController
    from fjedr.core.fat_params import load_controller
    from fjedr.sim.loop import simulate

    p = load_plant("single_link_rig")
    p = dataclasses.replace(p, disturbance=dataclasses.replace(p.disturbance, kind="sinusoid", amplitude=1.0))
    ctrl = FatController(load_controller({"tau_eta": 0.03, "Tm_hat": 0.07, "tau_lead": 0.006, "alpha": 20.0,
                                          "K_D": 0.2, "Lambda": 8.0, "tau_v": 0.03, "tau_md": 0.03, "Q_g": 6.0},
                                         1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01)
    rec = an.linearize.Recorder(ctrl, [150])
    simulate(p, rec, stop_time=2.0, ts=0.01)
    r = rec.records[150]
    assert abs(float(r["diag"]["eta_obs"][0])) > 0.1   # the observer is at work
    for weights in ("frozen", "adaptive"):
        sys = an.controller_nlsys(ctrl, weights=weights)
        assert sys.nstates == 2 + 4 + (20 if weights == "adaptive" else 0)
        xc, params = an.controller_op(ctrl, r["state"], r["diag"], r["theta"], weights)
        u = sys.output(r["t"], xc, np.concatenate((r["theta"], r["theta_m"])), params=params)
        np.testing.assert_allclose(u, r["diag"]["u_unsat"], rtol=1e-9, atol=1e-9)
