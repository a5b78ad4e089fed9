"""The batched engine equals the per-run loop (fjedr.sim.loop.simulate) run by run."""
import dataclasses

import numpy as np
import pytest

from fjedr.sim.batch import BatchTimeout, batch_key, run_grouped, simulate_batch
from fjedr.core.params import DisturbanceParams, MeasurementParams, load_plant, perturb_plant
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate

RIG = load_plant("single_link_rig")
PRESET = "models/single_link_rig.fat.toml"


def members():
    """Perturbed rigs with every disturbance family and two sensor models, plus initial states."""
    dists = [DisturbanceParams(), DisturbanceParams("constant", 1.2), DisturbanceParams("sinusoid", 0.8, 0.5),
             DisturbanceParams("step", -1.0, t0=0.7), DisturbanceParams("noise", 0.5, 5.0, seed=3)]
    plants = []
    for i, d in enumerate(dists):
        p = dataclasses.replace(perturb_plant(RIG, 0.2, 10 + i), disturbance=d)
        if i % 2:
            p = dataclasses.replace(p, measurement=MeasurementParams(noise_std=2e-4, quantum=3.6e-4, seed=7))
        plants.append(p)
    x0s = [None, np.array([0.1, 0.0, 0.1, 0.0, 0.0])] + [None] * (len(plants) - 2)
    return plants, x0s


@pytest.mark.parametrize("spec", [PRESET, "paper", "baseline"])
@pytest.mark.parametrize("delay", [0, 1])
def test_batch_equals_per_run_loop(spec, delay):
    plants, x0s = members()
    ctrls = [make_controller(spec, p, 0.01)[0] for p in plants]
    keys = {batch_key(p, c, 0.01, delay) for p, c in zip(plants, ctrls)}
    results = []
    for key in keys:     # members with another ETDRK4 substep count go into their own batch
        idx = [i for i, (p, c) in enumerate(zip(plants, ctrls)) if batch_key(p, c, 0.01, delay) == key]
        out = simulate_batch([plants[i] for i in idx], [make_controller(spec, plants[i], 0.01)[0] for i in idx],
                             stop_time=2.0, x0s=[x0s[i] for i in idx], delay=delay)
        results += list(zip(idx, out))
    assert sorted(i for i, _ in results) == list(range(len(plants)))
    for i, res in results:
        ref = simulate(plants[i], make_controller(spec, plants[i], 0.01)[0], stop_time=2.0, x0=x0s[i], delay=delay)
        assert np.max(np.abs(res.columns["theta[1]"] - ref.columns["theta[1]"])) <= 1e-12   # rad
        for col in ("u[1]", "u_applied[1]", "u_unsat[1]"):   # V, to rounding of the largest command
            scale = max(1.0, np.max(np.abs(ref.columns[col])))
            assert np.max(np.abs(res.columns[col] - ref.columns[col])) <= 1e-12 * scale, (i, col)
        assert res.summary.keys() == ref.summary.keys()
        for key, value in res.summary.items():
            want = ref.summary[key]
            assert value == (want if isinstance(want, (str, bool)) else pytest.approx(want, rel=1e-12, abs=1e-15)), key


def test_a_diverging_member_is_reported_and_the_others_are_not_touched():
    wild = dataclasses.replace(RIG, disturbance=DisturbanceParams("constant", 1e308))
    plants = [RIG, wild]
    out = simulate_batch(plants, [make_controller(PRESET, p, 0.01)[0] for p in plants], stop_time=1.0)
    ref = simulate(RIG, make_controller(PRESET, RIG, 0.01)[0], stop_time=1.0)
    assert out[1] is None
    assert np.max(np.abs(out[0].columns["theta[1]"] - ref.columns["theta[1]"])) <= 1e-12


def test_batch_key_and_deadline():
    c = make_controller(PRESET, RIG, 0.01)[0]
    assert batch_key(RIG, c, 0.01) == batch_key(perturb_plant(RIG, 0.05, 1), c, 0.01)
    assert batch_key(RIG, c, 0.01) != batch_key(RIG, make_controller("baseline", RIG, 0.01)[0], 0.01)
    two = load_plant("two_link_planar")
    assert batch_key(two, make_controller("baseline", two, 0.01)[0], 0.01) is None
    with pytest.raises(BatchTimeout, match="deadline"):
        simulate_batch([RIG], [c], stop_time=1.0, deadline=0.0)


def test_batch_follows_the_fat_options(tmp_path):
    """regressor = "desired" and hold_saturated: the batch steps the same laws as FatController."""
    preset = tmp_path / "opts.toml"
    preset.write_text(open(PRESET).read().replace('velocity = "estimated"',
                                                  'velocity = "estimated"\nregressor = "desired"\n'
                                                  'hold_saturated = true\nQ_D = 50.0\nQ_C = 50.0')
                      .replace("Q_D = 1000000.0\n", "").replace("Q_C = 1000000.0\n", ""))
    plants, x0s = members()
    plants = [p for p in plants if batch_key(p, make_controller(str(preset), p, 0.01)[0], 0.01)
              == batch_key(plants[0], make_controller(str(preset), plants[0], 0.01)[0], 0.01)]
    out = simulate_batch(plants, [make_controller(str(preset), p, 0.01)[0] for p in plants], stop_time=2.0)
    for p, res in zip(plants, out):
        ref = simulate(p, make_controller(str(preset), p, 0.01)[0], stop_time=2.0)
        assert np.max(np.abs(res.columns["theta[1]"] - ref.columns["theta[1]"])) <= 1e-12
        assert res.summary["max_weight_norm"] == pytest.approx(ref.summary["max_weight_norm"], rel=1e-12)


def test_run_grouped_runs_the_unbatched_first_then_each_group_and_keeps_the_order():
    calls = []

    def one(i):
        calls.append(("one", i))
        return f"one{i}"

    def group(idx):
        calls.append(("group", tuple(idx)))
        return [f"g{i}" for i in idx]

    out = run_grouped(["a", None, "b", "a", None], one, group)
    assert out == ["g0", "one1", "g2", "g3", "one4"]
    assert calls == [("one", 1), ("one", 4), ("group", (0, 3)), ("group", (2,))]
