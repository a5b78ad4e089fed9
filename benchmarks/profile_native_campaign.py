"""Where the time of a native campaign run goes: a chunk of perturbed rigs, CPU time per run by part.

    python benchmarks/profile_native_campaign.py [--samples 64] [--rounds 5]

The chunk is the one of ``benchmarks/bench_native_engine.py`` (``run_chunk(study, jobs, "native")``,
the plants of ``benchmarks/bench_campaign.py``).  Each part is timed by wrapping the function that
does it (process CPU time, so that other processes on a shared machine count less than in a wall
clock); the best (least disturbed) round is printed, with each part's share of the run.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_campaign import jobs_of, study  # noqa: E402 - the campaign benchmark's plants

LOOP = "C loop (loop_run: measure, FAT step, ETDRK4 interval x 2000)"


def _wrap(owner, name: str, label: str, acc: dict) -> None:
    f = getattr(owner, name)

    def timed(*args, **kwargs):
        t0 = time.process_time()
        try:
            return f(*args, **kwargs)
        finally:
            acc[label] = acc.get(label, 0.0) + time.process_time() - t0

    setattr(owner, name, timed)


class _TimedLibrary:
    """The engine library with ``loop_run`` timed (ctypes calls are invisible to a profiler)."""

    def __init__(self, lib, acc: dict):
        self._lib, self._acc = lib, acc

    def __getattr__(self, name):
        return getattr(self._lib, name)

    def loop_run(self, *args):
        t0 = time.process_time()
        try:
            return self._lib.loop_run(*args)
        finally:
            self._acc[LOOP] = self._acc.get(LOOP, 0.0) + time.process_time() - t0


def profile(samples: int, rounds: int) -> tuple[float, dict]:
    """(CPU s per run, {part: CPU s per run}) of the least disturbed of ``rounds`` chunks."""
    import fjedr.build.native.engine as engine
    import fjedr.build.native.plant_lib as plant_lib
    import fjedr.campaign.runs as runs

    acc: dict = {}
    _wrap(runs, "sample_plant", "sampled plant table -> PlantParams (plant_from_dict)", acc)
    _wrap(runs.Presets, "fat_params", "FAT parameters (built once per chunk)", acc)
    _wrap(engine, "NativePlant", "NativePlant: C plant_init, Plant, Integrator (A, eigenvalues)", acc)
    _wrap(plant_lib.NativePlant, "use_plan", "stage matrices (Integrator.plan: 2 expm) -> plant_set_plan", acc)
    _wrap(engine, "params_struct", "fat_params struct", acc)
    _wrap(engine, "summary_of", "summary from the C buffers", acc)
    _wrap(runs, "violations", "acceptance check", acc)
    lib = _TimedLibrary(engine._lib(), acc)
    engine._lib = lambda: lib
    s = study(samples, "native")
    jobs = jobs_of(s)
    runs.run_chunk(s, jobs[:2], "native")  # warm-up: library load, imports
    best = None
    for _ in range(rounds):
        acc.clear()
        t0 = time.process_time()
        recs = runs.run_chunk(s, jobs, "native")
        total = time.process_time() - t0
        assert all(r["engine"] == "native" for r in recs)
        if best is None or total < best[0]:
            best = (total, dict(acc))
    total, parts = best
    return total / len(jobs), {k: v / len(jobs) for k, v in parts.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"load average before: {os.getloadavg()[0]:.1f} (1 min) on {os.cpu_count()} cores", flush=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        total, parts = profile(args.samples, args.rounds)
    print(f"native campaign chunk of {args.samples} perturbed single_link_rig runs of 20 s, CPU time per run, "
          f"best of {args.rounds} rounds")
    print(f"{'part':<66} {'ms/run':>7} {'share':>6}")
    for k, v in [*parts.items(), ("the rest (records, buffers, fat_check/fat_init, ctypes)", total - sum(parts.values()))]:
        print(f"{k:<66} {1e3 * v:7.3f} {100 * v / total:5.1f}%")
    print(f"{'total':<66} {1e3 * total:7.3f}")
    print(f"load average after: {os.getloadavg()[0]:.1f} (1 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
