"""Campaign throughput, measured side by side in one run; prints ratios.

1. dask LocalCluster with 2 workers vs 1 worker: the same per-run jobs, wall time of the
   compute only (clusters started and warmed up before the clock starts);
2. the batched engine (fjedr.sim.batch, one task) vs the per-run loop (fjedr.sim.loop.simulate) on the
   same ``--samples`` plants, in this process;
3. the FMU engine (fjedr.fmi.cosim through the controller and plant FMUs) vs the in-process loop,
   per run (needs ``--fmu-dir`` with fjedr_controller_n1.fmu and fjedr_plant_single_link_rig.fmu).

The machine's load average is printed before and after: the ratios are only as good as the
machine was quiet.

    python benchmarks/bench_campaign.py [--samples 256] [--runs 16] [--fmu-dir build/fmu]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def study(samples: int, engine: str, fmu_dir: Path | None = None, stop_time: float = 20.0):
    from fjedr.campaign.study_file import study_from_table

    plant = {"model": "single_link_rig"}
    if fmu_dir is not None:
        plant.update(fmu=str(fmu_dir / "fjedr_plant_single_link_rig.fmu"),
                     controller_fmu=str(fmu_dir / "fjedr_controller_n1.fmu"))
    return study_from_table({
        "name": "bench", "seed": 1, "samples": samples, "nominal": False, "controllers": ["fat"], "plant": plant,
        "run": {"stop_time": stop_time, "engine": engine, "relax": 2.0},
        "uncertain": [{"quantity": ["joint.K", "joint.J", "joint.B", "joint.Km", "joint.Kb", "joint.La", "joint.Ra",
                                    "rigid.m", "rigid.lc", "rigid.I"], "rel": 0.2}]}, file="<bench>")


def jobs_of(s):
    return [(x, label) for x in s.samples() for label, _ in s.controllers]


def workers_ratio(runs: int, rounds: int = 2) -> tuple[float, float]:
    """Best wall time of ``runs`` per-run jobs on a LocalCluster of 1 and of 2 workers (s), alternating."""
    from dask.distributed import wait

    from fjedr.campaign.execute import campaign_client
    from fjedr.campaign.runs import run_chunk

    s = study(runs, "perrun")
    jobs = jobs_of(s)
    best = {1: float("inf"), 2: float("inf")}
    for _ in range(rounds):
        for n in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                client, cluster, _ = campaign_client(None, n, Path(tmp))
                try:
                    client.wait_for_workers(n)
                    wait([client.submit(run_chunk, s, [j], "perrun", pure=False) for j in jobs[:n]])   # warm-up
                    t0 = time.perf_counter()
                    wait([client.submit(run_chunk, s, [j], "perrun", pure=False) for j in jobs])
                    best[n] = min(best[n], time.perf_counter() - t0)
                finally:
                    client.close()
                    cluster.close()
    return best[1], best[2]


def batch_ratio(samples: int, rounds: int = 4) -> tuple[float, float, float, float]:
    """The batched engine on ``samples`` plants vs the per-run loop on the same plants, in this process.

    The per-run loop (the long part) is split into ``rounds`` slices, each timed right after one
    timing of the whole batch, so that both see the same load.  Returns (per-run loop total s,
    median batched s, median over rounds of the per-run ratio, max |rms difference| rad).
    """
    import numpy as np

    from fjedr.campaign.runs import run_chunk

    s = study(samples, "batch")
    jobs = jobs_of(s)
    slices = [jobs[i::rounds] for i in range(rounds)]
    t_batch, t_slices, ratios, per_run = [], [], [], []
    for sl in slices:
        t0 = time.perf_counter()
        batched = run_chunk(s, jobs, "batch")
        t_batch.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        per_run += run_chunk(s, sl, "perrun")
        t_slices.append(time.perf_counter() - t0)
        ratios.append((t_slices[-1] / len(sl)) / (t_batch[-1] / len(jobs)))
    by_key = {(r["sample"], r["controller"]): r for r in batched}
    diff = max(abs(max(r["summary"]["rms_error"]) - max(by_key[(r["sample"], r["controller"])]["summary"]["rms_error"]))
               for r in per_run)
    return sum(t_slices), float(np.median(t_batch)), float(np.median(ratios)), diff


def fmu_overhead(fmu_dir: Path, runs: int) -> tuple[float, float]:
    """Mean wall time per run (s): in-process loop, FMU engine, on the same plants."""
    from fjedr.campaign.runs import run_chunk

    s_in, s_fmu = study(runs, "perrun"), study(runs, "fmu", fmu_dir)
    run_chunk(s_fmu, jobs_of(s_fmu)[:1], "fmu")   # warm-up (FMU extraction, imports)
    t0 = time.perf_counter()
    a = run_chunk(s_in, jobs_of(s_in), "perrun")
    t_in = (time.perf_counter() - t0) / runs
    t0 = time.perf_counter()
    b = run_chunk(s_fmu, jobs_of(s_fmu), "fmu")
    t_fmu = (time.perf_counter() - t0) / runs
    bad = [r for r in b if r["status"] not in ("ok", "violation")]
    if bad:
        raise SystemExit(f"FMU engine run failed: {bad[0]['reason']}")
    assert all(x["summary"]["rms_error"] == y["summary"]["rms_error"] for x, y in zip(a, b))
    return t_in, t_fmu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=256, help="plants of the batched vs per-run comparison")
    ap.add_argument("--runs", type=int, default=16, help="runs of the 1 vs 2 workers comparison")
    ap.add_argument("--fmu-runs", type=int, default=4, help="runs of the FMU engine comparison")
    ap.add_argument("--fmu-dir", type=Path, help="folder with the built FMUs (fjedr build-fmu); none: skip 3.")
    args = ap.parse_args(argv)
    print(f"load average before: {os.getloadavg()[0]:.1f} (1 min) on {os.cpu_count()} cores", flush=True)
    t1, t2 = workers_ratio(args.runs)
    print(f"1. {args.runs} runs of 20 s: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s (best of 2 alternating) "
          f"-> {t1 / t2:.2f}x", flush=True)
    tp, tb, ratio, diff = batch_ratio(args.samples)
    print(f"2. {args.samples} runs of 20 s: per-run loop {tp:.1f} s ({tp / args.samples * 1e3:.0f} ms/run), "
          f"batched {tb:.2f} s ({tb / args.samples * 1e3:.1f} ms/run, median of 4) -> {ratio:.1f}x "
          f"(median of the 4 interleaved rounds); max |rms difference| {diff:.1e} rad", flush=True)
    if args.fmu_dir:
        ti, tf = fmu_overhead(args.fmu_dir, args.fmu_runs)
        print(f"3. per run of 20 s: in-process {ti:.2f} s, FMU engine {tf:.2f} s -> {tf / ti:.2f}x "
              f"(+{tf - ti:.2f} s per run)", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.1f} (1 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
