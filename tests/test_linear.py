"""Linear models and linearised checks (fjedr.linear), against hand-derived and independent results."""
from __future__ import annotations

import dataclasses
import json
import math

import control as ct
import numpy as np
import pytest

from fjedr import linear as L
from fjedr.baseline import BaselineController, load_baseline
from fjedr.integrate import Integrator, jacobian
from fjedr.params import load_plant
from fjedr.plant import Plant
from fjedr.sim import simulate


def _no_quantisation(p):
    return dataclasses.replace(p, measurement=dataclasses.replace(p.measurement, quantum=0.0, noise_std=0.0))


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
    sys = L.plant_nlsys(p)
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
    """input_output_response of the nlsys vs fjedr.integrate, same piecewise-constant voltage."""
    p = load_plant(model_name)
    n = p.n
    plant = Plant(p)
    integ = Integrator(plant)
    sys = L.plant_nlsys(p)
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
    lin = ct.linearize(L.plant_nlsys(p), np.zeros(5 * n), np.zeros(2 * n))
    Pd = ct.sample_system(ct.ss(lin.A, np.asarray(lin.B)[:, :n], lin.C, 0), 0.01, method="zoh")
    Jx = jacobian(lambda x: integ.step(x, 0.01, np.zeros(n)), np.zeros(5 * n), eps=1e-7)
    Ju = jacobian(lambda u: integ.step(np.zeros(5 * n), 0.01, u), np.zeros(n), eps=1e-7)
    np.testing.assert_allclose(np.asarray(Pd.A), Jx, atol=1e-6 * np.abs(Jx).max())
    np.testing.assert_allclose(np.asarray(Pd.B), Ju, atol=1e-6 * np.abs(Ju).max())


def test_signal_names_connect_plant_and_controller():
    p = load_plant("two_link_planar")
    ctrl = BaselineController(load_baseline({}, 2), 2, 0.01,
                              p.joint.r, p.joint.u_max)
    loop = L.closed_loop(L.plant_nlsys(p), L.controller_nlsys(ctrl))
    assert loop.nstates == 10 + 4
    assert loop.input_labels == ["phi[1]", "phi[2]"]
    assert "u[2]" in loop.output_labels and "theta_m[1]" in loop.output_labels


def test_discrete_baseline_step_map_matches_its_equations():
    """Hand-written Jacobian of the P-PI cascade step (module docstring of fjedr.baseline)."""
    ts, tau, kp, kv, Ti, r = 0.01, 0.02, 4.0, 1.5, 0.2, 0.5
    ctrl = BaselineController(load_baseline({"kp": kp, "kv": kv, "Ti": Ti, "tau_v": tau}, 1), 1, ts, [r], [100.0])
    ctrl.step(0.0, [0.1], [0.2])
    ctrl.step(0.01, [0.11], [0.25])
    state = ctrl.get_state()
    jac = L.discrete_controller_jacobian(ctrl, state, 0.02, np.array([0.12]), np.array([0.3]))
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


def test_sampled_linearisation_predicts_the_nonlinear_loop():
    """Product of the loop matrices M_k vs the propagated difference of two nonlinear runs."""
    p = _no_quantisation(load_plant("single_link_rig"))
    n, ts, k0, m = 1, 0.01, 300, 40
    ctrl = BaselineController(load_baseline({}, n), n, ts, p.joint.r, p.joint.u_max)
    rec = L._Recorder(ctrl, range(k0, k0 + m))
    res = simulate(p, rec, stop_time=5.0, ts=ts)
    X = np.column_stack([res.joint(b, n) for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")])
    UA = res.joint("u_applied", n)
    psys = L.plant_nlsys(p)
    Mprod = None
    for k in range(k0, k0 + m):
        lin = ct.linearize(psys, X[k], np.concatenate((UA[k], np.zeros(n))))
        sd = L.sampled_loop(ctrl, rec.records[k], np.asarray(lin.A), np.asarray(lin.B)[:, :n],
                            np.asarray(lin.C)[:2 * n], ts)
        Mprod = sd["M"] if Mprod is None else sd["M"] @ Mprod
    integ = Integrator(Plant(p))
    state0 = rec.records[k0]["state"]
    c0, spec = L.flatten_state(state0)

    def run(x, c):
        ctrl.set_state(L._unflatten_into(state0, spec, c))
        for k in range(k0, k0 + m):
            u = ctrl.step(k * ts, x[:n], x[2 * n:3 * n])
            x = integ.step(x, ts, u)
        return np.concatenate((x, L.flatten_state(ctrl.get_state())[0]))

    rng = np.random.default_rng(7)
    dx, dc = 1e-5 * rng.standard_normal(5 * n), 1e-5 * rng.standard_normal(c0.size)
    diff = 0.5 * (run(X[k0] + dx, c0 + dc) - run(X[k0] - dx, c0 - dc))
    pred = Mprod @ np.concatenate((dx, dc))
    assert np.max(np.abs(diff - pred)) <= 0.02 * np.max(np.abs(diff))


def test_continuous_controller_reproduces_the_discrete_command_at_the_point():
    p = load_plant("single_link_rig")
    from fjedr.controller import FatController, load_controller

    fat = FatController(load_controller({"tau_v": 0.02, "tau_md": 0.01, "K_D": 2.0, "alpha": 5.0},
                                        1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01)
    base = BaselineController(load_baseline({"tau_v": 0.02}, 1), 1, 0.01, p.joint.r, p.joint.u_max)
    for ctrl in (fat, base):
        rec = L._Recorder(ctrl, [150])
        simulate(p, rec, stop_time=2.0, ts=0.01)
        r = rec.records[150]
        for weights in (("frozen", "adaptive") if ctrl is fat else ("frozen",)):
            sys = L.controller_nlsys(ctrl, weights=weights)
            xc, params = L.controller_op(ctrl, r["state"], r["diag"], r["theta"], weights)
            u = sys.output(r["t"], xc, np.concatenate((r["theta"], r["theta_m"])), params=params)
            np.testing.assert_allclose(u, r["diag"]["u_unsat"], rtol=1e-9, atol=1e-9)


def test_weight_modes_removed_exactly():
    """With sigma > 0 the removed sampled modes sit at 1 - Ts sigma / q; the rest is unchanged."""
    from fjedr.controller import FatController, load_controller

    p = load_plant("single_link_rig")
    prm = load_controller({"K_D": 2.0, "alpha": 5.0, "sigma_D": 0.5, "sigma_C": 0.5, "sigma_g": 0.2,
                           "sigma_eta": 1.0, "Q_D": 10.0, "Q_C": 10.0, "Q_g": 1.0, "Q_eta": 10.0},
                          1, r=p.joint.r, u_max=p.joint.u_max)
    ctrl = FatController(prm, 1, 0.01)
    rec = L._Recorder(ctrl, [120])
    simulate(p, rec, stop_time=2.0, ts=0.01)
    r = rec.records[120]
    jac = L.discrete_controller_jacobian(ctrl, r["state"], r["t"], r["theta"], r["theta_m"], weights="adaptive")
    g = ctrl.gains
    z = np.sin(g.kw * r["t"] + g.phase)
    z[0] = 1.0
    Fr, _, _, _, removed = L.reduce_weight_modes(jac["F_c"], jac["F_y"], jac["H_c"], jac["W_slice"], z)
    expect = sorted([1 - 0.01 * 0.5 / 10] * 8 + [1 - 0.01 * 0.2 / 1] * 4 + [1 - 0.01 * 1.0 / 10] * 4)
    np.testing.assert_allclose(sorted(removed), expect, atol=1e-7)
    full = np.sort_complex(np.linalg.eigvals(jac["F_c"]))
    both = np.sort_complex(np.concatenate((np.linalg.eigvals(Fr), removed)))
    np.testing.assert_allclose(full, both, atol=1e-6)


def test_loop_margins_agree_with_python_control():
    for L_tf in (ct.tf([4.0], [1.0, 3.0, 2.0, 0.0]), ct.tf([10.0, 5.0], [1.0, 6.0, 11.0, 6.0, 0.0])):
        s = ct.ss(L_tf)
        m = L.loop_margins(s.A, s.B, s.C, s.D)
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(L_tf)
        assert m["closed_loop_stable"]
        assert m["gm"] == pytest.approx(gm, rel=1e-6)
        assert m["pm"] == pytest.approx(pm, rel=1e-6)
        assert m["dm"] == pytest.approx(math.radians(pm) / wgc, rel=1e-6)
        S = ct.feedback(1, L_tf)
        w = np.logspace(-3, 3, 20000)
        assert m["Ms"] == pytest.approx(np.max(np.abs(S(1j * w))), rel=1e-3)
    # sampled loop
    Ld = ct.sample_system(ct.tf([4.0], [1.0, 3.0, 2.0, 0.0]), 0.05, method="zoh")
    s = ct.ss(Ld)
    m = L.loop_margins(s.A, s.B, s.C, s.D, dt=0.05)
    gm, pm, *_ = ct.stability_margins(Ld, method="poly")
    assert m["gm"] == pytest.approx(gm, rel=1e-5) and m["pm"] == pytest.approx(pm, rel=1e-5)


@pytest.fixture(scope="module")
def baseline_rig_analysis():
    return L.analyze("single_link_rig", "baseline", stop_time=20.0, ts=0.01, points=12, return_result=True)


def test_analyze_baseline_single_link_rig(baseline_rig_analysis):
    a, res = baseline_rig_analysis
    assert len(a["points"]) == 12
    for p in a["points"]:
        for key in ("gm", "pm", "dm", "Ms", "gm_sampled", "pm_sampled", "dm_sampled", "Ms_sampled",
                    "spectral_radius", "max_real_eig"):
            assert np.isfinite(p[key]), key
        assert p["gm"] > 1 and p["pm"] > 0 and p["dm"] > a["ts"] / 2 and p["Ms"] >= 1
        assert p["max_real_eig"] == pytest.approx(p["max_real_eig_interconnect"], abs=1e-6)
        assert p["loop_stable"] == (p["max_real_eig"] < 0)
        assert p["loop_stable_sampled"] == (p["spectral_radius"] < 1)
        assert not p["saturated"]
    # the run is stable, so must be the verdict
    assert a["run"]["stable"] and res.summary["finite"]
    assert a["verdict_class"] == "stable"
    assert a["verdict"].startswith("sampled loop at Ts = 10 ms stable along the trajectory")
    assert a["run"]["agrees_with_verdict"]
    assert a["saturation"]["fraction"] == 0.0 and a["paper_conditions"] is None
    json.dumps(L.to_jsonable(a), allow_nan=False)


def test_analyze_reports_saturation_and_paper_conditions():
    """FAT with the paper's gains (defaults of FatParams): paper block and saturation marking."""
    from fjedr.controller import FatController, load_controller

    p = load_plant("single_link_rig")
    ctrl = FatController(load_controller({}, 1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01)
    a = L.analyze(p, ctrl, stop_time=4.0, points=6)
    pc = a["paper_conditions"]
    P = np.array([[200.0, -0.5], [-0.5, 0.26 * 10.0]])
    np.testing.assert_allclose(pc["P_eigenvalues"], np.linalg.eigvalsh(P))
    assert pc["P_positive_definite"] and pc["condition_28"]["K_D*Kb_hat*alpha"] == pytest.approx([520.0])
    assert pc["delta"] == 0.0 and math.isinf(pc["bound_38"])        # sigma = 0 in the paper
    whats = [v["what"] for v in pc["violations"]]
    assert "Assumption 2 (bounded dI_a)" in whats and "eta of (16) is not a function of time alone" in whats
    D_i = (p.rigid.I + p.rigid.m * p.rigid.lc ** 2) / p.joint.K[0]
    assert pc["lambda_min_A"] == pytest.approx(min(D_i, 0.26))
    sat_flags = [q["saturated"] for q in a["points"]]
    assert a["saturation"]["points_saturated"] == sum(sat_flags)
    if any(sat_flags):
        assert a["saturation"]["segments"]
    assert a["run"]["agrees_with_verdict"] == (a["run"]["stable"] == (a["verdict_class"] != "unstable"))


# --------------------------------------------------------------------------- verdicts on the presets
def test_verdict_on_the_tuned_single_link_preset():
    """The tuned preset (whatever models/single_link_rig.fat.toml holds now): the sampled loop is stable
    along the trajectory AND the run meets the tracking bounds over 10-20 s."""
    a, res = L.analyze("single_link_rig", "fat", stop_time=20.0, ts=0.01, points=50, return_result=True)
    s = res.summary
    assert s["finite"]
    assert max(s["rms_error"]) <= 0.02, s["rms_error"]
    assert max(s["max_abs_error"]) <= 0.05, s["max_abs_error"]
    assert a["run"]["tracks"] and a["run"]["stable"]
    assert a["verdict"].startswith("sampled loop at Ts = 10 ms stable along the trajectory"), a["verdict"]
    assert a["verdict_class"] in ("stable", "marginal")     # "marginal": slow frozen-time mode, growth < x2
    assert a["run"]["agrees_with_verdict"]


def test_verdict_on_the_paper_preset_agrees_with_the_run_and_says_why():
    """The paper's gains on the rig: the command saturates ~100 % and the arm does not track; the verdict
    says unstable, agrees with the run, and the reasons give the numbers."""
    a, res = L.analyze("single_link_rig", "paper", stop_time=20.0, ts=0.01, points=50, return_result=True)
    s = res.summary
    assert max(s["saturation_fraction"]) >= 0.95
    assert max(s["rms_error"]) > 0.1 and not a["run"]["tracks"] and not a["run"]["stable"]
    assert a["verdict_class"] == "unstable" and a["run"]["agrees_with_verdict"]
    assert a["verdict"].startswith("sampled loop unstable at Ts = 10 ms")
    assert "saturated" in a["verdict"]                      # the linear model does not hold there, and it says so
    reasons = " | ".join(a["verdict_reasons"])
    assert f"exceeds u_max in {a['saturation']['fraction']:.1%} of the samples" in reasons
    assert "S-loop pole K_D/D_i" in reasons and "Nyquist frequency" in reasons
    D_i = (0.00265 + 0.353 * 0.15 ** 2) / 2.0               # D / (r K) of models/single_link_rig.toml
    assert f"K_D/D_i = {200.0 / D_i:.3g} rad/s" in reasons
    assert f"spectral radius reaches {a['worst']['spectral_radius']:.3g}" in reasons
    assert a["worst"]["spectral_radius"] > 1.0
    assert "does not track" in reasons


def test_the_analysed_run_is_the_in_process_run():
    """analyze's own run is fjedr.sim.simulate's, column for column (fjedr reproduce uses it as the oracle)."""
    from fjedr.presets import make_controller
    from fjedr.sim import simulate

    plant = load_plant("single_link_rig")
    _, run = L.analyze(plant, "fat", stop_time=1.0, ts=0.01, points=3, return_result=True)
    ctrl, _, _ = make_controller("fat", plant, 0.01)
    ref = simulate(plant, ctrl, stop_time=1.0, ts=0.01)
    assert set(run.columns) == set(ref.columns) and "V_tracking" in run.columns
    for name, col in ref.columns.items():
        np.testing.assert_array_equal(run.columns[name], col, err_msg=name)
