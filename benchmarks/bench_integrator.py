"""Cost of one 1 ms communication interval: fjedr's ETDRK4 integrator vs scipy solve_ivp.

Both integrate the same plant over the same intervals with the same piecewise-constant
voltages (those of the paper run: the baseline controller on the paper's reference,
sampled at 1 ms).  Accuracy of every candidate is measured against a tight reference
(Radau, rtol 1e-10, atol 1e-12); for each accuracy level the cheapest solve_ivp
method/tolerance reaching it is the comparison.  Times are measured in this run, side by
side, and printed as ratios.

    python benchmarks/bench_integrator.py [--plant single_link_rig] [--intervals 1000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

from fjedr.core.integrate import Integrator
from fjedr.core.params import load_plant
from fjedr.core.plant import Plant, sat
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate

DT = 1e-3


def paper_voltages(plant_params, intervals: int) -> np.ndarray:
    ctrl, _, _ = make_controller("baseline", plant_params, DT)
    res = simulate(plant_params, ctrl, stop_time=intervals * DT, ts=DT)
    return res.joint("u", plant_params.n)[:intervals]


def run_ours(integ, x0, U):
    x, out = x0.copy(), []
    t0 = time.perf_counter()
    for u in U:
        x = integ.step(x, DT, u)
        out.append(x)
    return np.array(out), time.perf_counter() - t0


def run_scipy(plant, x0, U, method, rtol, atol):
    x, out = x0.copy(), []
    t0 = time.perf_counter()
    for u in U:
        ua = sat(u, plant.u_max)
        s = solve_ivp(lambda t, z: plant.rhs(z, ua), (0.0, DT), x, method=method, rtol=rtol, atol=atol)
        x = s.y[:, -1]
        out.append(x)
    return np.array(out), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="single_link_rig")
    ap.add_argument("--intervals", type=int, default=1000, help="number of 1 ms intervals (default 1000)")
    ap.add_argument("--repeat", type=int, default=5, help="alternating re-timings of the ratio pairs (default 5)")
    args = ap.parse_args()
    pp = load_plant(args.plant)
    plant, n = Plant(pp), pp.n
    integ = Integrator(plant)
    U = paper_voltages(pp, args.intervals)
    x0 = np.zeros(5 * n)
    print(f"plant {pp.name}, {args.intervals} intervals of 1 ms, voltages of the paper run (baseline)")
    ref, t_ref = run_scipy(plant, x0, U, "Radau", 1e-10, 1e-12)
    ours, t_ours = run_ours(integ, x0, U)
    ours, t_ours2 = run_ours(integ, x0, U)  # second run: phi-function cache warm, as inside an FMU
    t_ours = min(t_ours, t_ours2)
    err_ours = float(np.max(np.abs(ours[:, :n] - ref[:, :n])))
    print(f"reference Radau rtol 1e-10: {t_ref / len(U) * 1e6:9.1f} us/interval")
    print(f"fjedr ETDRK4 ({integ.substeps(DT)} substep/interval): {t_ours / len(U) * 1e6:9.1f} us/interval, "
          f"max |theta error| {err_ours:.2e} rad")
    rows = []
    for method in ("RK45", "DOP853", "Radau", "BDF", "LSODA"):
        for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            traj, t = run_scipy(plant, x0, U, method, rtol, rtol * 1e-2)
            err = float(np.max(np.abs(traj[:, :n] - ref[:, :n])))
            rows.append((method, rtol, err, t / len(U)))
            print(f"  solve_ivp {method:6s} rtol {rtol:.0e}: {t / len(U) * 1e6:9.1f} us/interval, "
                  f"max |theta error| {err:.2e} rad")
    for target, what in ((1e-6, "the acceptance accuracy 1e-6 rad"), (max(err_ours, 1e-12), "fjedr's own accuracy")):
        ok = [r for r in rows if r[2] <= target]
        if not ok:
            print(f"no solve_ivp setting reached {what} ({target:.1e} rad)")
            continue
        best = min(ok, key=lambda r: r[3])
        print(f"RATIO at {what} ({target:.1e} rad): cheapest solve_ivp = {best[0]} rtol {best[1]:.0e} "
              f"{best[3] * 1e6:.1f} us vs fjedr {t_ours / len(U) * 1e6:.1f} us -> fjedr {best[3] / (t_ours / len(U)):.1f}x faster")
        # the single timings above are noisy on a shared machine: time both again, alternately, and
        # compare the best of --repeat runs each
        t_s, t_f = [], []
        for _ in range(args.repeat):
            t_s.append(run_scipy(plant, x0, U, best[0], best[1], best[1] * 1e-2)[1] / len(U))
            t_f.append(run_ours(integ, x0, U)[1] / len(U))
        print(f"  best of {args.repeat} alternating runs: solve_ivp {min(t_s) * 1e6:.1f} us vs fjedr "
              f"{min(t_f) * 1e6:.1f} us -> fjedr {min(t_s) / min(t_f):.1f}x faster")


if __name__ == "__main__":
    main()
