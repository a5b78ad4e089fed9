"""The C FAT step (fjedr.build.native) against the reference FatController.step: same numbers, same state, same errors."""
from __future__ import annotations

import ctypes
import dataclasses

import numpy as np
import pytest

from fjedr.core.controller import FatController
from fjedr.core.fat_params import load_controller
from fjedr.build.fmu_build import controller_defaults
from fjedr.build.native import DIAG_KEYS, NativeFatController, load_library, params_struct
from fjedr.core.params import MODELS_DIR, load_plant, load_toml, shipped_plant_models
from fjedr.core.presets import make_controller
from fjedr.core.result_schema import DIAGNOSTIC_RENAMES, base_name
from fjedr.sim.loop import simulate
from observer_preset import observer_params

TOL_U = 1e-12  # V


def close(a, b) -> float:
    """max |a - b| / max(1, max |a|): absolute for signals of range <= 1, relative to the range above."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(a))))) if a.size else 0.0


def variants(n: int):
    """Default preset of the n-joint controller FMU, and one with every option switched the other way."""
    base, _ = controller_defaults(n)
    yield "preset", base
    yield "measured+sigma+quintic", dataclasses.replace(
        base, velocity="measured", sigma_D=(1e-3,) * n, sigma_C=(2e-3,) * n, sigma_g=(0.05,) * n,
        sigma_eta=(0.1,) * n, hold_saturated=True, u_max=(2.0,) * n,
        reference=dataclasses.replace(base.reference, kind="quintic", q1=(0.8,) * n, t1=1.5))
    yield "external+no-filters+desired", dataclasses.replace(base, tau_v=0.0, tau_md=0.0, D_hat0=(1e-3,) * n,
                                                             regressor="desired",
                                                     C_hat0=(1e-4,) * n,
                                                     reference=dataclasses.replace(base.reference, kind="external"))
    yield "eta-observer+lead", dataclasses.replace(base, tau_eta=0.03, tau_m=0.005, Tm_hat=(0.08,) * n,
                                                   tau_lead=0.01)
    yield "eta-observer+hold+measured", dataclasses.replace(base, tau_eta=0.02, Tm_hat=(0.0,) * n, tau_lead=0.0,
                                                            velocity="measured", hold_saturated=True, u_max=(2.0,) * n)
    yield "Q_g-per-order+sigma", dataclasses.replace(base, Q_g_order_power=1.7, beta=7, sigma_g=(0.05,) * n)


def run_open_loop(p, n, steps=400, seed=0):
    """Both controllers on the same smooth-plus-noise measurements; worst differences of u and diagnostics."""
    a, b = FatController(p, n, 0.01), NativeFatController(p, n, 0.01)
    rng = np.random.default_rng(seed)
    du = dd = 0.0
    clipped = 0
    for k in range(steps):
        t = k * 0.01
        th = 0.8 * np.sin(0.9 * t + np.arange(n)) + 1e-3 * rng.standard_normal(n)
        kw = dict(dtheta=0.7 * np.cos(0.9 * t + np.arange(n)))
        if p.reference.kind == "external":
            kw.update(theta_d=np.full(n, np.sin(t)), dtheta_d=np.full(n, np.cos(t)), ddtheta_d=np.full(n, -np.sin(t)))
        ua = a.step(t, th, 1.01 * th, **kw)
        ub = b.step(t, th, 1.01 * th, **kw)
        du = max(du, float(np.max(np.abs(ua - ub))))
        da, db = a.diagnostics(), b.diagnostics()
        assert set(da) == set(db)
        dd = max(dd, max(close(da[k_], db[k_]) for k_ in da))
        clipped += int(np.sum(da["u"] != da["u_unsat"]))
    if p.hold_saturated:
        assert 0 < clipped < steps * n  # the hold is exercised both ways (joint-samples clipped and not)
    return du, dd, a, b


@pytest.mark.parametrize("n", [1, 2, 3])
def test_step_equals_fatcontroller_for_every_option(n):
    for label, p in variants(n):
        du, dd, _, _ = run_open_loop(p, n)
        assert du <= TOL_U, (label, du)
        # numpy's BLAS sums W @ z and D_hat @ dv in another order (1 ulp); the unfiltered
        # derivative of theta_md (tau_md = 0) multiplies that by 1/Ts = 100 in dtheta_md and u_unsat
        assert dd <= 1e-11, (label, dd)


def shipped_presets():
    out = []
    from fjedr.core.presets import controller_file

    for m in shipped_plant_models():
        for preset in ("fat", "fat_priors", "paper"):
            try:
                controller_file(preset, load_plant(m))
            except ValueError:  # no such preset for this plant
                continue
            out.append((m, preset))
    return out


@pytest.mark.parametrize("model,preset", [pytest.param(m, p, marks=[pytest.mark.slow] if m == "arm3" or p != "fat"
                                                       else []) for m, p in shipped_presets()])
def test_closed_loop_equals_fatcontroller(model, preset):
    """20 s in-process loop with the shipped plant: u to 1e-12 V, diagnostics to 1e-12 (relative above 1)."""
    plant = load_plant(model)
    ctrl, _, _ = make_controller(preset, plant, 0.01)
    ref = simulate(plant, ctrl, 20.0, 0.01)
    nat = simulate(plant, NativeFatController(ctrl.params, plant.n, 0.01), 20.0, 0.01)
    u_cols = [f"u[{i + 1}]" for i in range(plant.n)]
    assert max(float(np.max(np.abs(ref.columns[c] - nat.columns[c]))) for c in u_cols) <= TOL_U
    bases = {DIAGNOSTIC_RENAMES.get(k, k) for k, _ in DIAG_KEYS}
    diag = [c for c in ref.columns if base_name(c) in bases]
    assert len(diag) == 12 * plant.n + 2 * plant.n ** 2 + 4
    for c in diag:
        assert close(ref.columns[c], nat.columns[c]) <= 1e-12, c


def test_closed_loop_with_eta_observer_equals_fatcontroller():
    """20 s on single_link_rig with the observer and the lead: theta to 1e-12 rad, u to 1e-12 V, eta_obs used."""
    plant = load_plant("single_link_rig")
    p = observer_params(plant)
    ref = simulate(plant, FatController(p, 1, 0.01), 20.0, 0.01)
    nat = simulate(plant, NativeFatController(p, 1, 0.01), 20.0, 0.01)
    assert set(ref.columns) == set(nat.columns)
    assert np.max(np.abs(ref.columns["eta_obs[1]"])) > 0.1  # the observer acts (V)
    assert np.max(np.abs(ref.columns["theta[1]"] - nat.columns["theta[1]"])) <= 1e-12
    assert np.max(np.abs(ref.columns["u[1]"] - nat.columns["u[1]"])) <= TOL_U
    for c in ref.columns:
        assert close(ref.columns[c], nat.columns[c]) <= 1e-12, c


def test_state_is_interchangeable_with_fatcontroller():
    p, _ = controller_defaults(2)
    _, _, a, b = run_open_loop(p, 2, steps=150)
    sa, sb = a.get_state(), b.get_state()
    assert sa.keys() == sb.keys() and sa["k"] == sb["k"] == 150
    assert close(sa["W"], sb["W"]) <= 1e-12
    c = NativeFatController(p, 2, 0.01)
    c.set_state(sa)  # a Python state continues in C ...
    d = FatController(p, 2, 0.01)
    d.set_state(sb)  # ... and a C state in Python
    th = np.array([0.3, -0.2])
    assert np.max(np.abs(c.step(1.5, th, th) - a.step(1.5, th, th))) <= TOL_U
    assert np.max(np.abs(d.step(1.5, th, th) - b.step(1.5, th, th))) <= TOL_U
    # refused: the n = 1 default (the rig's preset, with the eta observer) reads version-2 states of n = 1 only
    with pytest.raises(ValueError, match="state is for n=2|version 2, with eta observer memories"):
        NativeFatController(controller_defaults(1)[0], 1, 0.01).set_state(sa)
    with pytest.raises(ValueError, match="not a FatController state"):
        c.set_state({"kind": "other"})


def test_observer_state_is_version_2_and_interchangeable():
    """With tau_eta > 0 both write version 2 with the OBSERVER_KEYS memories; each continues the other's state."""
    from fjedr.core.controller import OBSERVER_KEYS

    base, _ = controller_defaults(2)
    p = dataclasses.replace(base, tau_eta=0.03, tau_m=0.005, Tm_hat=(0.08, 0.05), tau_lead=0.01)
    _, _, a, b = run_open_loop(p, 2, steps=150)
    sa, sb = a.get_state(), b.get_state()
    assert sa.keys() == sb.keys() and sa["version"] == sb["version"] == 2
    assert list(sb["observer"]) == list(OBSERVER_KEYS)
    for key in OBSERVER_KEYS:
        assert close(sa["observer"][key], sb["observer"][key]) <= 1e-12, key
    assert np.any(np.array(sb["observer"]["eta_obs"]) != 0)
    c, d = NativeFatController(p, 2, 0.01), FatController(p, 2, 0.01)
    c.set_state(sa)  # Python -> C
    d.set_state(sb)  # C -> Python
    assert c.get_state() == sa  # the round trip keeps every number
    for k in range(150, 170):
        th = np.array([0.3 * np.sin(0.1 * k), -0.2])
        assert np.max(np.abs(c.step(k * 0.01, th, th) - a.step(k * 0.01, th, th))) <= TOL_U
        assert np.max(np.abs(d.step(k * 0.01, th, th) - b.step(k * 0.01, th, th))) <= TOL_U
    assert close(c.diagnostics()["eta_obs"], a.diagnostics()["eta_obs"]) <= 1e-12
    # a version-1 state (no observer memories) is refused by an observing controller, and the other way round
    v1 = NativeFatController(base, 2, 0.01).get_state()
    assert v1["version"] == 1 and "observer" not in v1
    for ctrl in (c, d):
        with pytest.raises(ValueError, match="version 2, with eta observer memories"):
            ctrl.set_state(v1)
    with pytest.raises(ValueError, match=r"not a FatController state \(version 1\)"):
        NativeFatController(base, 2, 0.01).set_state(sb)


def test_reset_restarts_identically():
    p, _ = controller_defaults(1)
    c = NativeFatController(p, 1, 0.01)
    first = [c.step(k * 0.01, [0.1 * k], [0.1 * k]) for k in range(20)]
    c.reset()
    again = [c.step(k * 0.01, [0.1 * k], [0.1 * k]) for k in range(20)]
    assert np.array_equal(np.array(first), np.array(again))


@pytest.mark.parametrize("bad", ["theta", "theta_m", "theta_d"])
def test_bad_inputs_give_the_same_errors(bad):
    p, _ = controller_defaults(1)
    p = dataclasses.replace(p, reference=dataclasses.replace(p.reference, kind="external"))
    msgs = []
    for cls in (FatController, NativeFatController):
        c = cls(p, 1, 0.01)
        c.step(0.0, [0.1], [0.2], theta_d=[0.0])
        before = c.get_state()
        args = dict(theta=[0.1], theta_m=[0.2], theta_d=[0.0])
        args[bad] = [float("nan")]
        with pytest.raises(ValueError) as exc:
            c.step(0.01, args["theta"], args["theta_m"], theta_d=args["theta_d"])
        msgs.append(str(exc.value))
        assert c.get_state() == before  # state unchanged
        with pytest.raises(ValueError) as exc:
            c.step(0.01, [0.1], [0.2])
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[2] and msgs[1] == msgs[3], msgs
    assert repr(bad) in msgs[0]


def test_overflow_is_reported():
    p, _ = controller_defaults(1)
    for cls in (FatController, NativeFatController):
        c = cls(p, 1, 0.01)
        with pytest.raises(ValueError, match="numeric overflow"), np.errstate(over="ignore"):
            c.step(0.0, [0.0], [1e308])


def _check(p) -> str:
    lib = load_library()
    buf = ctypes.create_string_buffer(512)
    rc = lib.fat_check(ctypes.byref(p), buf, len(buf))
    return "" if rc == 0 else buf.value.decode()


@pytest.mark.parametrize("field,value,expect", [
    ("K_D", -1.0, "K_D[1] = -1: must be > 0"), ("sigma_eta", -0.5, "sigma_eta[1] = -0.5: must be >= 0"),
    ("omega", float("nan"), "omega = nan: must be a finite number"), ("velocity", 7, "velocity = 7: must be one of"),
    ("ref_kind", 0, "reference.kind = 0: must be one of"), ("ts", 0.0, "Ts = 0: must be > 0"),
    ("Kb_hat", 1e-6, "K_D*Kb_hat*alpha"), ("tau_eta", -0.01, "tau_eta = -0.01: must be >= 0"),
    ("tau_m", float("inf"), "tau_m = inf: must be a finite number"), ("Tm_hat", -0.5, "Tm_hat[1] = -0.5: must be >= 0"),
    ("tau_lead", -1.0, "tau_lead = -1: must be >= 0"),
    ("Q_g_order_power", -2.0, "Q_g_order_power = -2: must be >= 0"),
    ("tau_eta", 0.0, "Tm_hat[1] = 0.0715999"),   # the default has the observer (Tm_hat 0.0716, printed %.17g)
])
def test_fat_check_names_the_parameter(field, value, expect):
    """fat_check (what the native FMU runs at exitInitializationMode) applies the FatParams rules."""
    p = params_struct(controller_defaults(1)[0], 1, 0.01)
    assert _check(p) == ""
    if hasattr(getattr(p, field), "__setitem__"):
        getattr(p, field)[0] = value
    else:
        setattr(p, field, value)
    assert _check(p).startswith(expect), _check(p)
    if field == "tau_eta" and value == 0.0:
        assert "needs the eta observer (tau_eta > 0)" in _check(p)


def test_python_rules_agree_with_fat_check():
    """A value FatParams rejects, fat_check rejects too (Kb_hat small enough to break condition (28))."""
    with pytest.raises(ValueError, match="condition \\(28\\)"):
        load_controller({"Kb_hat": 1e-6}, 1, r=1.0, u_max=10.0)
    p = params_struct(load_controller({}, 1, r=1.0, u_max=10.0), 1, 0.01)
    p.Kb_hat[0] = 1e-6
    assert "condition (28)" in _check(p)


@pytest.mark.parametrize("table,key,rule", [
    ({"tau_eta": -0.01}, "tau_eta", "must be >= 0"), ({"tau_m": -1.0}, "tau_m", "must be >= 0"),
    ({"tau_lead": -0.5}, "tau_lead", "must be >= 0"), ({"tau_eta": 0.03, "Tm_hat": -0.1}, "Tm_hat", "must be >= 0"),
    ({"Tm_hat": 0.08}, "Tm_hat", "needs the eta observer (tau_eta > 0)"),
])
def test_observer_parameters_are_refused_by_both_naming_the_key(table, key, rule):
    """FatParams (Python, the FMU's ParamError) and fat_check (the native FMU) refuse the same values, naming the key."""
    with pytest.raises(ValueError) as exc:
        load_controller(table, 1, r=1.0, u_max=10.0, file="obs.toml")
    assert f"obs.toml: {key} = " in str(exc.value) and rule in str(exc.value), str(exc.value)
    p = params_struct(load_controller({}, 1, r=1.0, u_max=10.0), 1, 0.01)
    for k, v in table.items():
        if k == "Tm_hat":
            p.Tm_hat[0] = v
        else:
            setattr(p, k, v)
    msg = _check(p)
    assert msg.startswith(key) and rule in msg, msg


def test_diagnostic_order_is_the_fmu_output_order(monkeypatch):
    """fat_diagnostics writes the pythonfmu controller's OUTPUTS in their order (the FMUs share buffers)."""
    from fjedr.build.fmu_build import FMU_SRC

    monkeypatch.syspath_prepend(str(FMU_SRC))
    from fjedr_fmu_controller import OUTPUTS

    assert [(key, shape) for _, key, shape, _, _ in OUTPUTS] == list(DIAG_KEYS)


def test_every_shipped_preset_loads_natively():
    for path in sorted(MODELS_DIR.glob("*.fat*.toml")) + [MODELS_DIR / "fat_paper.toml"]:
        data = dict(load_toml(path))
        data.pop("controller", None)
        stem = path.name.split(".")[0]
        n = load_plant(stem).n if stem in shipped_plant_models() else 1
        r = load_plant(stem).joint.r if stem in shipped_plant_models() else 1.0
        u_max = load_plant(stem).joint.u_max if stem in shipped_plant_models() else 10.0
        p = load_controller(data, n, r=r, u_max=u_max, file=path)
        du, dd, _, _ = run_open_loop(p, n, steps=100)
        assert du <= TOL_U and dd <= 1e-12, path


def test_step_io_checks_every_input_buffer_entry():
    """fat_step_io (the FMUs' path) refuses a NaN even in an unused input, names it, and writes nothing."""
    p, _ = controller_defaults(2)  # estimated velocity: dtheta is not used
    c = NativeFatController(p, 2, 0.01)
    buf_in, buf_out = np.zeros(12), np.full(12 * 2 + 8 + 4, 7.0)
    fn, ctrl, p_in, p_out, bad = c.io_call(buf_in, buf_out)
    assert fn(ctrl, 0.0, p_in, p_out, bad) == 0 and buf_out[0] != 7.0
    before, out_before = c.get_state(), buf_out.copy()
    buf_in[5] = float("nan")  # dtheta[2]
    assert fn(ctrl, 0.01, p_in, p_out, bad) != 0
    assert c.get_state() == before and np.array_equal(buf_out, out_before)
    with pytest.raises(ValueError, match=r"input dtheta\[2\] is not finite"):
        c.raise_error()
    with pytest.raises(ValueError, match="contiguous float64 buffer of 12"):
        c.io_call(np.zeros(5), buf_out)


@pytest.mark.parametrize("system,suffix", [
    ("linux", ".so"), ("win32", ".dll"), ("darwin", ".dylib"),                      # sys.platform
    ("linux64", ".so"), ("win64", ".dll"), ("darwin64", ".dylib"),                  # FMI 2.0 binaries folders
    ("x86_64-windows", ".dll"), ("x86_64-darwin", ".dylib"), ("aarch64-darwin", ".dylib"),  # FMI 3.0
    ("x86_64-linux-gnu.2.17", ".so"), ("x86_64-windows-gnu", ".dll"), ("aarch64-macos", ".dylib"),  # zig targets
])
def test_library_suffix_of_every_way_a_platform_is_named(system, suffix):
    from fjedr.build.native.toolchain import library_suffix

    assert library_suffix(system) == suffix
