"""Cost of identifying a 60 s log (fjedr identify's fit; single link by default), against one forward simulation.

The log is the default experiment of ``fjedr excite`` (multisine 0.1-5 Hz, 25 % of u_max,
Ts = 10 ms, 60 s) run on the plant with 12-bit quantisation of both angles.  Measured in
this run, side by side:

* the reference: one forward simulation of the same 60 s with fjedr.sim (``simulate``
  with the playback controller: what producing the log cost);
* the grey-box fit (:func:`fjedr.identify.greybox.fit`, multiple shooting, two passes,
  the whole log) and the whole ``identify`` computation with validation on the held-out
  last 25 % (:func:`fjedr.identify.run.run_identify`).

The target of the identification issue is <= 30 s for the whole identification of a single-link log; the
ratio to one simulation says how many simulations' worth of work the fit is, which is
what carries over to another machine.

    PYTHONPATH=. python benchmarks/bench_identify.py [--plant single_link_rig|two_link_planar] [--repeat 1]
"""
from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from fjedr.identify import greybox as gb
from fjedr.identify.run import SEGMENT, run_identify
from fjedr.identify.experiment import Experiment, excitation, log_of_result, run_in_process, write_log
from fjedr.identify.log import Log
from fjedr.identify.structure import structure_of
from fjedr.core.params import load_plant

Q12 = 5.93 / 4096


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="single_link_rig")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    p = load_plant(args.plant)
    p = dataclasses.replace(p, measurement=dataclasses.replace(p.measurement, quantum=Q12, quantum_m=Q12))
    exp = Experiment(amplitude=0.25 * float(np.min(p.joint.u_max)), duration=60.0)
    _, u = excitation(exp, p.n)
    sims, fits, whole, cpu = [], [], [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = run_in_process(p, exp, u)
        sims.append(time.perf_counter() - t0)
        log = Log(*log_of_result(res, p.n))
        st = structure_of(p)
        t0, c0 = time.perf_counter(), time.process_time()
        f = gb.fit(log, st, p, segment=SEGMENT[p.kind])
        fits.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        with tempfile.TemporaryDirectory() as tmp:
            path = write_log(Path(tmp) / "log.csv", *log_of_result(res, p.n))
            t0 = time.perf_counter()
            _, out = run_identify(path, p.kind, p, name="bench")
            whole.append(time.perf_counter() - t0)
    err = np.max(np.abs(f.c / st.combinations(p) - 1))
    sim, fit_t, tot = min(sims), min(fits), min(whole)
    print(f"plant {p.name}, 60 s log at Ts = {exp.ts:g} s ({log.u.shape[0]} samples), 12-bit quantisation")
    print(f"one forward simulation (fjedr.sim): {sim:8.3f} s")
    print(f"grey-box fit, whole log:            {fit_t:8.3f} s  = {fit_t / sim:6.1f} simulations "
          f"({f.nfev} residual, {f.njev} Jacobian evaluations; largest relative error {err:.2e})")
    print(f"identify (fit 75 %, validate 25 %): {tot:8.3f} s  = {tot / sim:6.1f} simulations; validation fit % "
          + ", ".join(f"{x:.2f}" for x in out["validation"]["fit_percent"]))
    print(f"CPU time of the fit (this process): {min(cpu):8.3f} s (wall times above include waiting for a busy machine)")
    if p.kind == "single_link":        # the target is for a single-link log
        print(f"target <= 30 s: {'met' if tot <= 30 else 'NOT met'}")


if __name__ == "__main__":
    main()
