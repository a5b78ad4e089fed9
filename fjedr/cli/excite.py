"""``fjedr excite --kind KIND``: design an excitation, check it on the nominal model, write ``excitation.csv``
(time, u[i]) and ``experiment.json``; ``--run PLANT`` or ``--run-fmu FMU`` also runs it and writes ``log.csv``
(time, u[i], theta[i], theta_m[i] as the sensors give them).  The experiments: :mod:`fjedr.identify.experiment`.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from ..core.argtypes import int_at_least, out_dir, positive_float
from ..core.atomic import strict_json, write_text
from ..core.params import ParamError, joint_vector, load_plant
from ..identify.experiment import (Experiment, check_limits, excitation, log_of_result, run_fmu, run_in_process,
                                   write_log, write_voltage_csv)
from ..identify.run import KINDS, NOMINAL, nominal_plant

__all__ = ["add_excite_arguments", "cmd_excite"]


def _band(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be F_LO,F_HI in Hz, e.g. 0.1,5") from None
    return lo, hi


def add_excite_arguments(p) -> None:
    """Options of ``fjedr excite``."""
    p.add_argument("--kind", choices=KINDS, default="single_link", help="model kind (default: single_link)")
    p.add_argument("--plant", default=None, help="nominal plant the limits are checked on (default: the shipped "
                   "model of the kind: " + ", ".join(f"{k} -> {v}" for k, v in NOMINAL.items()) + ")")
    p.add_argument("--signal", choices=("multisine", "prbs", "chirp"), default="multisine",
                   help="excitation shape (default: multisine)")
    p.add_argument("--band", type=_band, default=(0.1, 5.0), help="F_LO,F_HI in Hz (default: 0.1,5)")
    p.add_argument("--amplitude", type=positive_float, default=None,
                   help="peak voltage in V (default: 25 %% of u_max)")
    p.add_argument("--duration", type=positive_float, default=60.0, help="length in s (default: 60)")
    p.add_argument("--ts", type=positive_float, default=0.01, help="sample time in s (default: 0.01)")
    p.add_argument("--seed", type=int_at_least(0), default=1, help="seed of the phases / register (default: 1)")
    p.add_argument("--period", type=positive_float, default=20.0,
                   help="multisine period in s: frequency grid 1/period (default: 20)")
    p.add_argument("--loop-kp", type=float, default=0.0,
                   help="stabilising motor-angle loop u = u_exc + KP (theta_m(0) - theta_m), V/rad (default: 0, "
                        "open loop)")
    p.add_argument("--theta-max", type=positive_float, default=1.2,
                   help="largest |theta| allowed on the nominal model, rad (default: 1.2)")
    p.add_argument("--theta-m-max", type=positive_float, default=None,
                   help="largest |theta_m| allowed, rad, motor side (default: 2 theta-max / r)")
    p.add_argument("--run", default=None, metavar="PLANT",
                   help="also run the experiment on this plant model (file or shipped name; its sensors) -> log.csv")
    p.add_argument("--run-fmu", default=None, metavar="FMU", help="also run it on this plant FMU -> log.csv")
    p.add_argument("--map", default=None, help="port map of --run-fmu (default: fjedr's own names)")
    p.add_argument("--out", type=out_dir, default="out/excite", help="output folder (default: out/excite/)")


def cmd_excite(args) -> int:
    """``fjedr excite``: design, check on the nominal model, write; optionally run (see the module docstring)."""

    nominal = nominal_plant(args.kind, args.plant)
    u_max = np.asarray(nominal.joint.u_max, float)
    amp = args.amplitude if args.amplitude is not None else 0.25 * float(u_max.min())
    exp = Experiment(args.signal, args.band[0], args.band[1], amp, args.duration, args.ts, args.seed, args.period,
                     args.loop_kp)
    exp.check(u_max)
    thm_max = args.theta_m_max if args.theta_m_max is not None else 2 * args.theta_max / nominal.vec("r")
    t, u = excitation(exp, nominal.n)
    nom_run = run_in_process(nominal, exp, u)
    got = check_limits(nom_run, nominal.n, u_max, args.theta_max, thm_max)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = write_voltage_csv(out / "excitation.csv", t, u)
    meta = {"experiment": dataclasses.asdict(exp), "kind": args.kind, "nominal_plant": nominal.name,
            "law": "u = sat(u_exc + kp (theta_m(0) - theta_m))" if exp.kp else "u = u_exc (open loop)",
            "limits": {"theta_max": args.theta_max, "theta_m_max": joint_vector(thm_max, nominal.n).tolist(),
                       "u_max": u_max.tolist()}, "nominal_run": got}
    print(f"wrote {csv_path} ({t.size} samples, {exp.signal} {exp.f_lo:g}-{exp.f_hi:g} Hz, peak {amp:g} V); on "
          f"{nominal.name}: max|theta| {', '.join(f'{x:.3f}' for x in got['max_abs_theta'])} rad, max|theta_m| "
          f"{', '.join(f'{x:.3f}' for x in got['max_abs_theta_m'])} rad")
    if args.run or args.run_fmu:
        if args.run:
            plant = load_plant(args.run)
            if plant.n != nominal.n:
                raise ParamError(plant.source, "n", plant.n, f"--run needs a plant with n = {nominal.n}")
            res = run_in_process(plant, exp, u)
            meta["run"] = plant.source or plant.name
        else:
            res = run_fmu(args.run_fmu, args.map, exp, u, u_max)
            meta["run"] = str(args.run_fmu)
        log = write_log(out / "log.csv", *log_of_result(res, nominal.n))
        print(f"wrote {log} (the experiment run on {meta['run']}, sensors included)")
    clean, _ = strict_json(meta)
    write_text(out / "experiment.json", json.dumps(clean, indent=1) + "\n")
    return 0
