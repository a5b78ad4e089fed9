"""``fjedr ablate``: the ablation table of a FAT preset (:mod:`fjedr.report.ablate`), printed and written."""
from __future__ import annotations

import math
from pathlib import Path

from ..core.argtypes import flag_errors
from ..core.params import ParamError, load_plant, load_toml
from ..core.presets import controller_file
from ..report.ablate import DISTURBANCE, FROZEN_Q, ablate, markdown_table, run_variant, write_ablation
from ..sim.loop import sample_count
from ..tuning import parse_delays

__all__ = ["add_ablate_arguments", "cmd_ablate"]


def add_ablate_arguments(parser) -> None:
    """Options of ``fjedr ablate``."""
    parser.add_argument("--plant", default="single_link_rig",
                        help="plant TOML file or shipped model name (default: single_link_rig)")
    parser.add_argument("--controller", default="fat", help="FAT preset to ablate: fat | TOML file (default: fat)")
    parser.add_argument("--delay", default="0,1", help="loop delays (samples) to run: 0, 1 or 0,1 (default: 0,1)")
    parser.add_argument("--ts", type=float, default=0.01, help="sample time in s (default: 0.01)")
    parser.add_argument("--stop-time", type=float, default=20.0, help="run length in s (default: 20)")
    parser.add_argument("--out", default=None, help="output directory (default: out/ablate/<plant>)")


def cmd_ablate(args) -> int:
    """``fjedr ablate``: run the variants, print the Markdown table, write CSV/JSON/Markdown."""

    plant = load_plant(args.plant)
    with flag_errors({"delays": "--delay"}):
        delays = parse_delays(args.delay)
    for name in ("ts", "stop_time"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise ParamError("--" + name.replace("_", "-"), "--" + name.replace("_", "-"), v,
                             "must be a positive finite number of seconds")
    if args.controller in ("baseline", "paper", "lqg"):
        raise ParamError("--controller", "--controller", args.controller, "must be a FAT preset to ablate "
                         "(fat or a TOML file); paper gains, baseline and lqg are rows of the table")
    path = controller_file(args.controller, plant)
    table = load_toml(path)
    if table.get("controller", "fat") != "fat":
        raise ParamError(path, "controller", table.get("controller"), 'ablate takes "fat" presets only')
    with flag_errors({"stop_time": "--stop-time", "ts": "--ts"}):
        sample_count(args.stop_time, args.ts, "ablate")
    run_variant(plant, table, 0, args.ts, args.ts)  # a bad preset fails here, with its own message
    rows = ablate(plant, table, delays, args.ts, args.stop_time)
    out = write_ablation(rows, args.out or Path("out") / "ablate" / plant.name,
                         {"plant": plant.name, "controller": str(path), "ts": args.ts, "stop_time": args.stop_time,
                          "delays": list(delays), "frozen_q": FROZEN_Q, "disturbance": DISTURBANCE})
    print(f"Ablation of {path} on {plant.name} (Ts = {args.ts * 1e3:g} ms, {args.stop_time:g} s from theta(0) = 0, "
          f"errors over the second half; bounds rms 0.02, max 0.05 rad, saturated 5 %; phi(t) = "
          f"{DISTURBANCE['share']:.0%} of u_max at {DISTURBANCE['frequency']:g} Hz):\n")
    print(markdown_table(rows))
    print(f"wrote {out / 'ablation.csv'}, ablation.json, ablation.md")
    return 0
