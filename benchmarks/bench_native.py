"""Cost of one controller step: native C FMU vs pythonfmu controller FMU vs empty pythonfmu FMU, and C vs numpy.

    python benchmarks/bench_native.py [--steps 2000] [--rounds 5]

All in one run, on this machine, as ratios:

* under fmpy (``setReal(theta, theta_m) + doStep + getReal(u)`` per step, the loop I/O
  pattern of ``benchmarks/bench_fmu_step.py``): ``fjedr_controller_native_n<k>.fmu``, the
  pythonfmu ``fjedr_controller_n<k>.fmu`` with ``step_impl`` = 2 (C step) and = 1 (numpy
  step, its default), and the empty pass-through pythonfmu FMU with the same I/O (the floor of any
  pythonfmu FMU); FMUs built into a temporary folder;
* in process: ``NativeFatController.step`` and the bare C call ``fat_step_io`` vs
  ``FatController.step`` (each followed by ``diagnostics()`` where the FMU would read them).

n = 1 and n = 3.  Aims (issue 12): native FMU below the pythonfmu floor; C step >= 50x
faster than the Python step; pythonfmu controller FMU with the C step <= 1.5x the floor at n = 1.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_fmu_step import TS, Instance, loop_inputs, build_passthrough  # noqa: E402 - one floor FMU, one timer


def fmu_cost(path: Path, n: int, steps: int, rounds: int, start: dict | None = None) -> list:
    """One callable per round: seconds per step of the loop I/O on an initialised instance."""
    inst = instance_with(path, start or {})
    names_in = [f"theta[{i + 1}]" for i in range(n)] + [f"theta_m[{i + 1}]" for i in range(n)]
    if "theta[1]" in inst.vars:
        vr_in = [inst.vars[v].valueReference for v in names_in]
        vr_out = [inst.vars[f"u[{i + 1}]"].valueReference for i in range(n)]
    else:  # pass-through: x[1..2n] -> y[1..n]
        vr_in, vr_out = inst.refs("input")[:2 * n], inst.refs("output")[:n]
    x = loop_inputs((rounds + 1) * steps, 2 * n, n)
    inst.run(steps // 4 or 1, vr_in, vr_out, x)
    return inst, vr_in, vr_out, x


def instance_with(path: Path, start: dict) -> Instance:
    """An initialised Instance (native or pythonfmu) whose Integer start values (step_impl) are set first."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from fjedr.fmi.slave import guard_pythonfmu, is_pythonfmu

    inst = Instance.__new__(Instance)
    inst.md = read_model_description(str(path), validate=False)
    inst.dir = extract(str(path))
    inst.vars = {v.name: v for v in inst.md.modelVariables}
    if is_pythonfmu(inst.md, inst.dir):
        guard_pythonfmu(inst.dir)
    inst.fmu = FMU2Slave(guid=inst.md.guid, unzipDirectory=inst.dir,
                         modelIdentifier=inst.md.coSimulation.modelIdentifier, instanceName=f"{path.stem}_{start}")
    inst.fmu.instantiate()
    for name, value in start.items():
        inst.fmu.setInteger([inst.vars[name].valueReference], [value])
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.k = 0
    return inst


def inprocess_costs(n: int, steps: int, rounds: int) -> dict:
    """Medians in s per step: FatController.step + diagnostics, NativeFatController likewise, bare fat_step_io."""
    from fjedr.core.controller import FatController
    from fjedr.build.fmu_build import controller_defaults
    from fjedr.build.native import NativeFatController

    params, _ = controller_defaults(n)
    x = loop_inputs(steps, 2 * n, n)
    py, nat = FatController(params, n, TS), NativeFatController(params, n, TS)
    buf_in, buf_out = np.zeros(6 * n), np.zeros(12 * n + 2 * n * n + 4)
    fn, c, p_in, p_out, bad = nat.io_call(buf_in, buf_out)
    res = {"python": [], "native": [], "c_call": []}
    for _ in range(rounds):
        for key, ctrl in (("python", py), ("native", nat)):
            ctrl.reset()
            t0 = time.perf_counter()
            for k in range(steps):
                ctrl.step(k * TS, x[k, :n], x[k, n:])
                ctrl.diagnostics()
            res[key].append((time.perf_counter() - t0) / steps)
        nat.reset()
        rows = [x[k] for k in range(steps)]
        t0 = time.perf_counter()
        for k in range(steps):
            buf_in[:2 * n] = rows[k]
            fn(c, k * TS, p_in, p_out, bad)
        res["c_call"].append((time.perf_counter() - t0) / steps)
    return {k: statistics.median(v) for k, v in res.items()}


_C_TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <time.h>
#include "fat.h"
int main(int argc, char **argv) {
    (void)argc;
    static fat_ctrl c; fat_params p; double th[FAT_NMAX], thm[FAT_NMAX], u[FAT_NMAX], diag[256], acc = 0;
    int n = atoi(argv[1]), steps = atoi(argv[2]), j, k, r, bad; struct timespec a, b; double best = 1e9;
    fat_default_params(&p, n, 5, 0.01);
    for (r = 0; r < 5; ++r) {
        fat_init(&c, &p);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < steps; ++k) {
            for (j = 0; j < n; ++j) { th[j] = 1.0 - 0.5 * sin(0.4 * 3.141592653589793 * k * 0.01) + 0.05 * (j + 1); thm[j] = 1.01 * th[j]; }
            fat_step(&c, k * 0.01, th, thm, NULL, NULL, NULL, NULL, u, &bad);
            fat_diagnostics(&c, diag);
            acc += u[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        double t = ((b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec)) / steps;
        if (t < best) best = t;
    }
    printf("%.9g %g\n", best, acc);
    return 0;
}
"""


def c_step_alone(n: int, steps: int, work: Path) -> float:
    """Seconds per fat_step + fat_diagnostics in a C loop (best of 5), compiled with the project's flags."""
    import subprocess

    from fjedr.build.native import SOURCE_DIR
    from fjedr.build.native.toolchain import compile_executable

    src = work / "fat_timer.c"
    src.write_text(_C_TIMER)
    exe = compile_executable([src, SOURCE_DIR / "fat.c"], work / "fat_timer", include=[SOURCE_DIR], libs=("m",))
    return float(subprocess.run([str(exe), str(n), str(steps * 10)], capture_output=True, text=True,
                                check=True).stdout.split()[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps per timed round (default 2000)")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds (default 5)")
    args = ap.parse_args(argv)
    from fjedr.build.fmu_build import build_all
    from fjedr.build.native_fmu import build_native

    rows = []
    with tempfile.TemporaryDirectory(prefix="fjedr_bench_native_") as tmp:
        out = Path(tmp)
        print("building the FMUs ...", file=sys.stderr, flush=True)
        py_fmus = build_all(out, docs=None, n_values=(1, 3), models=())
        nat_fmus = build_native(out, n_values=(1, 3), platforms=("linux64",))
        for n, py_fmu, nat_fmu in zip((1, 3), py_fmus, nat_fmus):
            pt_fmu = build_passthrough(6 * n, 12 * n + 2 * n * n + 4, out, f"n{n}")
            cands = {"native FMU": fmu_cost(nat_fmu, n, args.steps, args.rounds),
                     "pythonfmu FMU, C step": fmu_cost(py_fmu, n, args.steps, args.rounds, {"step_impl": 2}),
                     "pythonfmu FMU, numpy step": fmu_cost(py_fmu, n, args.steps, args.rounds, {"step_impl": 1}),
                     "empty pythonfmu FMU": fmu_cost(pt_fmu, n, args.steps, args.rounds)}
            times = {k: [] for k in cands}
            for _ in range(args.rounds):  # alternate, so machine load hits every candidate alike
                for k, (inst, vr_in, vr_out, x) in cands.items():
                    times[k].append(inst.run(args.steps, vr_in, vr_out, x))
            med = {k: statistics.median(v) for k, v in times.items()}
            for inst, *_ in cands.values():
                inst.close()
            lib = inprocess_costs(n, args.steps, args.rounds)
            lib["c_alone"] = c_step_alone(n, args.steps, out)
            rows.append((n, med, lib))
    floor_key = "empty pythonfmu FMU"
    print(f"fmpy FMU2Slave, loop I/O (set theta, theta_m; doStep; get u), Ts = {TS} s, {args.rounds} alternating "
          f"rounds of {args.steps} steps, medians")
    print(f"{'n':>2} {'step':<30} {'us/step':>9} {'vs empty pythonfmu':>19}")
    for n, med, lib in rows:
        for k, v in med.items():
            print(f"{n:>2} {k:<30} {1e6 * v:9.2f} {v / med[floor_key]:18.2f}x")
    print(f"\nin process (step + diagnostics), default parameters of the n-joint FMU")
    print(f"{'n':>2} {'FatController':>16} {'NativeFatController':>20} {'fat_step_io (ctypes)':>21} "
          f"{'C step alone':>13} {'numpy/Native':>13} {'numpy/ctypes':>13} {'numpy/C':>9}")
    for n, med, lib in rows:
        print(f"{n:>2} {1e6 * lib['python']:13.2f} us {1e6 * lib['native']:17.2f} us {1e6 * lib['c_call']:18.2f} us "
              f"{1e6 * lib['c_alone']:10.3f} us {lib['python'] / lib['native']:12.1f}x "
              f"{lib['python'] / lib['c_call']:12.1f}x {lib['python'] / lib['c_alone']:8.0f}x")
    print("\naims: native FMU < empty pythonfmu FMU; pythonfmu FMU with the C step <= 1.5x the empty one at n = 1; "
          "C step >= 50x faster than the numpy step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
