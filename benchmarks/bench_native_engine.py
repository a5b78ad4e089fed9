"""The native loop engine and the native plant FMU step, measured side by side in one run.

    python benchmarks/bench_native_engine.py [--rounds 5] [--models single_link_rig ...] [--no-fmu]

Times are the best of the alternating rounds (the machine is shared: the best round is the least
disturbed one, for both sides alike); the load average is printed before and after.

* the 20 s closed loop at Ts = 10 ms with the tuned FAT preset: :func:`fjedr.sim.simulate` (the
  in-process loop) against :func:`fjedr.native.engine.simulate_native` (C controller and C plant in
  one call, result table and summary included), rounds alternating; the ratio and real-time factor
  of the medians;
* a campaign chunk (``fjedr.campaign.runs.run_chunk``, one process = one core) of ``--campaign-samples``
  perturbed rigs (the plants of ``benchmarks/bench_campaign.py``): the ``native`` engine against the
  ``batch`` engine (fjedr.batch, numpy over all plants at once), rounds alternating; wall time and
  the process's CPU time (the time of the core, less disturbed by other processes on a shared machine);
* under fmpy, the plant step with the loop I/O (``setReal(u) + doStep + getReal(theta, theta_m,
  dtheta)``): ``fjedr_plant_native_<model>.fmu`` against the pythonfmu ``fjedr_plant_<model>.fmu``
  and the empty pass-through pythonfmu FMU with the same I/O (the floor of any pythonfmu FMU); beside
  them the C ``plant_step`` alone (one ctypes call per interval: what the native FMU step computes).

Aims (issue 18): the native engine >= 50x the in-process loop and >= 4000x real time on the rig;
a campaign with the native engine >= 5x the batched engine's throughput per core; the native plant FMU
step <= the empty pythonfmu FMU's step.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_campaign import jobs_of, study  # noqa: E402 - the campaign benchmark's plants
from bench_fmu_step import TS, Instance, build_passthrough  # noqa: E402 - one floor FMU, one timer
from bench_native import instance_with  # noqa: E402 - an Instance of a native or a pythonfmu FMU

STOP = 20.0


def loop_times(model: str, rounds: int) -> dict:
    """Best (least loaded) seconds per 20 s run of each engine, and the largest |theta| and |u| differences."""
    from fjedr.build.native.engine import simulate_native
    from fjedr.core.params import load_plant
    from fjedr.core.presets import make_controller
    from fjedr.sim.loop import simulate

    plant = load_plant(model)
    engines = {"inprocess": simulate, "native": simulate_native}
    times = {k: [] for k in engines}
    last = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, f in engines.items():  # warm-up: library build and load, imports
            f(plant, make_controller("fat", plant, TS)[0], STOP, TS)
        for _ in range(rounds):
            for k, f in engines.items():
                ctrl = make_controller("fat", plant, TS)[0]
                t0 = time.perf_counter()
                last[k] = f(plant, ctrl, STOP, TS)
                times[k].append(time.perf_counter() - t0)
    n = plant.n
    d_theta = float(np.max(np.abs(last["native"].joint("theta", n) - last["inprocess"].joint("theta", n))))
    d_u = float(np.max(np.abs(last["native"].joint("u", n) - last["inprocess"].joint("u", n))))
    return {k: min(v) for k, v in times.items()} | {"d_theta": d_theta, "d_u": d_u}


def campaign_times(samples: int, rounds: int) -> dict:
    """Best seconds per run of a chunk of ``samples`` runs: batch vs native engine, and the largest rms difference."""
    from fjedr.campaign.runs import run_chunk

    s = study(samples, "batch")
    jobs = jobs_of(s)
    times = {"batch": [], "native": []}
    cpu = {"batch": [], "native": []}
    recs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_chunk(s, jobs[:2], "native")
        for _ in range(rounds):
            for engine in times:
                t0, c0 = time.perf_counter(), time.process_time()
                recs[engine] = run_chunk(s, jobs, engine)
                times[engine].append((time.perf_counter() - t0) / len(jobs))
                cpu[engine].append((time.process_time() - c0) / len(jobs))
    assert all(r["engine"] == "native" for r in recs["native"])
    diff = max(abs(max(a["summary"]["rms_error"]) - max(b["summary"]["rms_error"]))
               for a, b in zip(recs["batch"], recs["native"]) if a["summary"] and b["summary"])
    return {k: min(v) for k, v in times.items()} | {f"cpu_{k}": min(v) for k, v in cpu.items()} | {"diff": diff}


def _plant_io(inst: Instance, n: int):
    if "u[1]" in inst.vars:
        vr_in = [inst.vars[f"u[{i + 1}]"].valueReference for i in range(n)]
        vr_out = [inst.vars[f"{b}[{i + 1}]"].valueReference for b in ("theta", "theta_m", "dtheta") for i in range(n)]
    else:  # pass-through: x[1..n] -> y[1..3n]
        vr_in, vr_out = inst.refs("input")[:n], inst.refs("output")[:3 * n]
    return vr_in, vr_out


def fmu_step_costs(model: str, rounds: int, steps: int, work: Path) -> dict:
    """Best seconds per plant step of the loop I/O under fmpy: native, pythonfmu, empty pythonfmu."""
    from fjedr.build.fmu_build import build_all
    from fjedr.build.native_plant_fmu import build_native_plants
    from fjedr.core.params import load_plant

    n = load_plant(model).n
    native = build_native_plants(work, models=[model], platforms=("linux64",))[0]
    _, python = build_all(work, docs=None, n_values=(n,), models=[model])
    floor = build_passthrough(n, 3 * n, work, f"plant{n}")
    insts = {"native plant FMU": instance_with(native, {}), "pythonfmu plant FMU": instance_with(python, {}),
             "empty pythonfmu FMU": instance_with(floor, {})}
    u = 2.0 * np.sin(0.01 * np.arange((rounds + 1) * steps))[:, None] * np.ones((1, n))
    costs = {k: [] for k in insts}
    for k, inst in insts.items():
        inst.run(steps // 4, *_plant_io(inst, n), u)
        inst.k = 0
    for _ in range(rounds):
        for k, inst in insts.items():
            costs[k].append(inst.run(steps, *_plant_io(inst, n), u))
    for inst in insts.values():
        inst.close()
    return {k: min(v) for k, v in costs.items()}


def plant_step_cost(model: str, rounds: int, steps: int) -> float:
    """Best seconds per C ``plant_step`` (one 10 ms interval, the Python plan) called straight through ctypes."""
    from fjedr.build.native.plant_lib import NativePlant
    from fjedr.core.params import load_plant

    plant = NativePlant(load_plant(model))
    n, lib = plant.n, plant._lib
    plant.use_plan(TS)
    x, u = np.zeros(5 * n), 2.0 * np.sin(0.01 * np.arange(steps))[:, None] * np.ones((1, n))
    xp, up, best = x.ctypes.data, [u.ctypes.data + u.strides[0] * k for k in range(steps)], float("inf")
    for _ in range(rounds):
        x[:] = 0.0
        t0 = time.perf_counter()
        for k in range(steps):
            lib.plant_step(plant.handle, xp, TS, up[k], None)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000, help="plant FMU steps per round (default 2000)")
    ap.add_argument("--models", nargs="*", default=["single_link_rig", "quanser_rotflex", "two_link_planar", "arm3"])
    ap.add_argument("--campaign-samples", type=int, default=64, help="runs of the campaign comparison (0: skip)")
    ap.add_argument("--no-fmu", action="store_true", help="skip the FMU step costs (no FMU builds)")
    args = ap.parse_args(argv)
    import os

    print(f"load average before: {os.getloadavg()[0]:.1f} (1 min) on {os.cpu_count()} cores", flush=True)
    print(f"20 s closed loop, Ts = {TS} s, tuned FAT preset, best of {args.rounds} alternating rounds")
    print(f"{'model':<18} {'in-process s':>12} {'native s':>10} {'ratio':>8} {'native x real time':>19} "
          f"{'max|dtheta| rad':>16} {'max|du| V':>10}")
    for model in args.models:
        r = loop_times(model, args.rounds)
        print(f"{model:<18} {r['inprocess']:12.4f} {r['native']:10.5f} {r['inprocess'] / r['native']:7.1f}x "
              f"{STOP / r['native']:18.0f}x {r['d_theta']:16.3g} {r['d_u']:10.3g}")
    if args.campaign_samples:
        c = campaign_times(args.campaign_samples, max(2, args.rounds // 2))
        print(f"\ncampaign chunk of {args.campaign_samples} perturbed single_link_rig runs of 20 s, one process: "
              f"batch {1e3 * c['batch']:.2f} ms/run, native {1e3 * c['native']:.2f} ms/run -> "
              f"{c['batch'] / c['native']:.1f}x; max |rms difference| {c['diff']:.1e} rad")
        print(f"the same rounds in CPU time of this process (what the core spent, whatever else ran on the machine): "
              f"batch {1e3 * c['cpu_batch']:.2f} ms/run, native {1e3 * c['cpu_native']:.2f} ms/run -> "
              f"{c['cpu_batch'] / c['cpu_native']:.1f}x")
    if args.no_fmu:
        print(f"load average after: {os.getloadavg()[0]:.1f} (1 min)")
        return 0
    print(f"\nfmpy FMU2Slave, plant loop I/O (set u; doStep; get theta, theta_m, dtheta), {args.steps} steps x "
          f"{args.rounds} alternating rounds (best)")
    print(f"{'model':<18} {'FMU':<22} {'us/step':>9} {'vs empty pythonfmu':>19}")
    from fjedr.build.native_plant_fmu import native_plant_models

    with tempfile.TemporaryDirectory(prefix="fjedr_bench_engine_") as tmp:
        for model in [m for m in args.models if m in native_plant_models()]:
            print(f"  building the FMUs of {model} ...", file=sys.stderr, flush=True)
            c = fmu_step_costs(model, args.rounds, args.steps, Path(tmp) / model)
            for k, v in c.items():
                print(f"{model:<18} {k:<22} {1e6 * v:9.2f} {v / c['empty pythonfmu FMU']:18.2f}x")
            v = plant_step_cost(model, args.rounds, args.steps)
            print(f"{model:<18} {'C plant_step alone':<22} {1e6 * v:9.2f} {v / c['empty pythonfmu FMU']:18.2f}x")
    print(f"load average after: {os.getloadavg()[0]:.1f} (1 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
