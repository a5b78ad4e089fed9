"""``fjedr tune``: the gain assistant on a plant's cases (:mod:`fjedr.tuning`) or against a study
(``--study``, :mod:`fjedr.campaign.tuning`); writes a preset with the measured numbers in its header."""
from __future__ import annotations

import argparse
import math
import shlex
from pathlib import Path

from ..campaign.study_file import load_study
from ..campaign.tuning import ENGINES, tune_study
from ..core.argtypes import flag_errors
from ..core.controller import fat_controller
from ..core.params import MODELS_DIR, ParamError, PlantParams, load_plant, load_toml
from ..core.presets import controller_file
from ..fmi.foreign import ForeignPlant, tune_cases
from ..tuning import (DEFAULT_KEYS, compare_lines, format_preset, format_summary, parse_delays, tune,
                      worst_summary)
from .options import add_plant_fmu_arguments

__all__ = ["add_tune_arguments", "TUNE_FLAGS", "cmd_tune", "cmd_tune_study", "cmd_tune_or_study"]


def add_tune_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``fjedr tune``."""
    parser.add_argument("--plant", default="single_link_rig",
                        help="plant TOML file or shipped model name (default: single_link_rig)")
    parser.add_argument("--study", default=None,
                        help="tune against a study's distribution instead of --plant's cases (file or shipped name, "
                             "models/studies/); validated on the study as written (fjedr.campaign.tuning)")
    parser.add_argument("--train-samples", type=int, default=32,
                        help="with --study: plants drawn for the search (default: 32)")
    parser.add_argument("--train-seed", type=int, default=None,
                        help="with --study: seed of the training sample (default: the study's seed + 1000)")
    parser.add_argument("--acceptance", type=int, default=0,
                        help="with --study: also score N plants of the preset acceptance sample's distribution "
                             "(+-20 %% on every parameter, constant 10 %% u_max disturbance, bounds x2; default: 0)")
    parser.add_argument("--acceptance-seed", type=int, default=1001,
                        help="with --acceptance: seed of those plants (default: 1001; the acceptance tests use 1-20)")
    parser.add_argument("--engine", choices=ENGINES, default="batch",
                        help="with --study: batch (numpy, batched where it can) | native (the C loop engine, "
                             "the same runs ~25x faster on two_link_planar) (default: batch)")
    parser.add_argument("--start", default=None,
                        help="start preset: fat | paper | TOML file (default: fat if the plant has a tuned "
                             "preset, else paper)")
    parser.add_argument("--robust", type=int, default=3,
                        help="number of perturbed plants in the search (default: 3)")
    parser.add_argument("--max-evals", type=int, default=100,
                        help="evaluations of the objective, the start included (default: 100)")
    parser.add_argument("--seed", type=int, default=1000,
                        help="perturbed plants use seeds SEED+1..SEED+ROBUST (default: 1000)")
    parser.add_argument("--rel", type=float, default=0.2, help="relative parameter spread (default: 0.2)")
    parser.add_argument("--disturbance", type=float, default=0.1,
                        help="constant disturbance case as a fraction of u_max, 0 = none (default: 0.1)")
    parser.add_argument("--keys", default=",".join(DEFAULT_KEYS),
                        help=f"comma-separated keys to search (default: {','.join(DEFAULT_KEYS)})")
    parser.add_argument("--prior-weights", action="store_true",
                        help="start g_hat0, eta_hat0 from the nominal model's gravity over the reference")
    parser.add_argument("--margin", type=int, default=0,
                        help="perturbed plants (seeds SEED+501..) whose worst linear decay rate enters the cost, "
                             "0 = no margin term (default: 0)")
    parser.add_argument("--min-decay", type=float, default=1.0,
                        help="decay rate (1/s) of the linearised loop below which the cost rises (default: 1)")
    parser.add_argument("--delay", default="0",
                        help="loop delays (samples) each case is run with: 0, 1 or 0,1 (default: 0)")
    parser.add_argument("--ts", type=float, default=0.01, help="sample time in s (default: 0.01)")
    parser.add_argument("--stop-time", type=float, default=20.0, help="run length in s (default: 20)")
    parser.add_argument("--analyze-points", type=int, default=20,
                        help="points of the linear check, 0 = none (default: 20)")
    parser.add_argument("--out", default=None, help="output preset (default: out/<plant>.fat.toml)")

    add_plant_fmu_arguments(parser)  # --plant-fmu, --map: tune on a plant FMU (--plant: whose preset, r, u_max)


TUNE_FLAGS = {"delays": "--delay", "robust": "--robust", "rel": "--rel", "disturbance": "--disturbance",
              "max_evals": "--max-evals", "keys": "--keys", "acceptance": "--acceptance", "margin": "--margin", "min_decay": "--min-decay"}
"""Parameter of the tuning functions -> the ``fjedr tune`` flag that sets it (for the CLI's messages)."""


def cmd_tune_or_study(args) -> int:
    """``fjedr tune``: against the study of ``--study`` if given, else on the cases of ``--plant``."""
    return cmd_tune_study(args) if args.study else cmd_tune(args)


def cmd_tune(args) -> int:
    """``fjedr tune``: search gains, write the preset with the measured numbers in its header."""

    plant = load_plant(args.plant)
    _check_run_settings(args)
    spec = args.start
    if spec is None:
        spec = "fat" if (MODELS_DIR / f"{plant.name}.fat.toml").exists() else "paper"
    path = controller_file(spec, plant)
    start = _fat_start(path, load_toml(path))
    keys = _keys(args.keys)
    if not keys:
        raise ParamError("--keys", "--keys", args.keys, "must name at least one key")
    with flag_errors(TUNE_FLAGS):
        delays = parse_delays(args.delay)
    out_path = _out_path(args, plant.name)
    cases = None
    if getattr(args, "plant_fmu", None):  # on a plant FMU through its port map (docs/foreign_plants.md)

        if args.prior_weights or args.margin:
            raise ParamError("--plant-fmu", "--plant-fmu", args.plant_fmu, "--prior-weights and --margin need the "
                             "plant's equations; a plant FMU is a black box")
        plant = ForeignPlant.load(args.plant_fmu, args.map, like=plant)
        with flag_errors(TUNE_FLAGS):
            cases = tune_cases(plant, args.robust, args.seed, args.rel)
        out_path = _out_path(args, plant.name)
    fat_controller(start, plant, args.ts)  # a bad start preset fails here, with its own message
    with flag_errors(TUNE_FLAGS):
        out = tune(plant, start, cases=cases, robust=args.robust, max_evals=args.max_evals, seed=args.seed,
                   keys=keys, rel=args.rel, disturbance=args.disturbance, ts=args.ts, stop_time=args.stop_time,
                   use_prior=args.prior_weights, analyze_points=args.analyze_points, margin=args.margin,
                   min_decay=args.min_decay, delays=delays)
    table = dict(out["table"])
    table["name"] = f"{plant.name}_fat"
    table["description"] = f"FAT preset tuned for {plant.name} at Ts = {args.ts * 1e3:g} ms (fjedr tune)"
    cmd = _plant_command(args, spec, cases is not None, delays, out_path)
    _write_preset(out_path, format_preset(table, _plant_header(out, plant, shlex.join(cmd), str(spec))))
    print(f"{plant.name}: start {spec} vs written {out_path}")
    for line in compare_lines(out):
        print(line)
    print(f"wrote {out_path}")
    return 0


def _check_run_settings(args) -> None:
    """--ts and --stop-time positive finite seconds, --analyze-points >= 0: else a ParamError naming the flag."""
    for name in ("ts", "stop_time"):
        v = getattr(args, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ParamError("--" + name.replace("_", "-"), "--" + name.replace("_", "-"), v,
                             "must be a positive finite number of seconds")
    if args.analyze_points < 0:
        raise ParamError("--analyze-points", "--analyze-points", args.analyze_points, "must be >= 0")


def _fat_start(source, start: dict) -> dict:
    """The start preset, refused (ParamError naming ``source``) unless it is a FAT preset."""
    if start.get("controller", "fat") != "fat":
        raise ParamError(source, "controller", start.get("controller"), 'the tuner tunes "fat" presets only')
    return start


def _keys(text) -> list[str]:
    """The searched keys of ``--keys`` (comma-separated)."""
    return [k.strip() for k in str(text).split(",") if k.strip()]


def _out_path(args, plant_name: str) -> Path:
    """``--out``, default ``out/<plant>.fat.toml``."""
    return Path(args.out) if args.out else Path("out") / f"{plant_name}.fat.toml"


def _defaults() -> dict:
    """The default of every ``fjedr tune`` option (by its dest), as :func:`add_tune_arguments` declares it."""
    parser = argparse.ArgumentParser(add_help=False)
    add_tune_arguments(parser)
    return vars(parser.parse_args([]))


def _plant_command(args, spec, on_fmu: bool, delays, out_path: Path) -> list[str]:
    """The ``fjedr tune`` command that reproduces the preset (the options that differ from their defaults)."""
    default = _defaults()
    cmd = ["fjedr", "tune", "--plant", str(args.plant), "--start", str(spec), "--robust", str(args.robust),
           "--max-evals", str(args.max_evals), "--seed", str(args.seed)]
    if on_fmu:
        cmd += ["--plant-fmu", str(args.plant_fmu), "--map", str(args.map)]
    if args.keys != default["keys"]:
        cmd += ["--keys", args.keys]
    if args.prior_weights:
        cmd += ["--prior-weights"]
    if delays != parse_delays(default["delay"]):
        cmd += ["--delay", ",".join(map(str, delays))]
    for dest in ("margin", "min_decay", "rel", "disturbance", "ts", "stop_time"):
        if getattr(args, dest) != default[dest]:
            cmd += ["--" + dest.replace("_", "-"), f"{getattr(args, dest):g}"]
    return cmd + ["--out", str(out_path)]


def _write_preset(out_path: Path, text: str) -> None:
    """Write the preset (its folder made); an unwritable ``--out`` is a ParamError."""
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(text)
    except OSError as exc:
        raise ParamError(out_path, "--out", str(out_path), f"cannot write the preset: {exc.strerror}") from None


def _plant_header(out: dict, plant: PlantParams, command: str, start_spec: str) -> list[str]:
    """The leading comment of a preset written by ``fjedr tune``: how it was tuned, how to reproduce it, its numbers."""
    res, cases = out["result"], out["cases"]
    rob = [s for c, s in zip(cases, res["summaries"]) if c.relax != 1.0]
    w = worst_summary(rob) if rob else None
    how = (f"values rounded to {out['digits']} significant digits and measured again after rounding "
           "(the numbers below are those of the written values)." if out["digits"]
           else "no rounded point beat the start, so the start values were kept.")
    h = [f"FAT preset for {plant.name}, written by `fjedr tune`.",
         "",
         f"How it was tuned: Nelder-Mead in log-parameter space (v = v0 exp(x)) over "
         f"{', '.join(out['search']['keys'])}"
         + (" (Q_C = Q_D)" if out["search"]["tie_Q_C"] else "") + f", from `{start_spec}`,",
         "minimising, over the cases below, the worst of",
         "    rms(e)/(0.02 r) + max|e|/(0.05 r) + 10 max(0, sat/(0.05 r) - 1)   (r = 1 nominal, 2 otherwise)",
         "plus a tenth of the mean; errors over 10-20 s of a 20 s run from theta(0) = 0;"
         + (f" plus 2 max(0, 1 - d/{out['margin']['min_decay']:g}) with d the worst decay rate (1/s) of the"
            f" sampled loop linearised at rest (fjedr.analysis.rest.loop_decay) over the nominal plant and"
            f" {out['margin']['plants'] - 1} perturbed plants (seeds {out['margin']['seeds']}), at the loop delays"
            f" of the cases;"
            if out["margin"] else ""),
         how,
         f"Reproduce: {command}",
         "",
         f"Cost: start {out['start_total']:.4f}, written {res['total']:.4f} "
         f"({out['search']['evaluations']} evaluations).",
         f"Nominal: {format_summary(res['summaries'][0])}."]
    if "decay" in res:
        h.append(f"Worst linear decay rate over the margin plants: {res['decay']:.3g} 1/s.")
    for c, s, cost in zip(cases[1:], res["summaries"][1:], res["costs"][1:]):
        h.append(f"{c.label}: {format_summary(s)}.")
    if w:
        h.append(f"Worst over the {len(rob)} perturbed/disturbed cases (of {len(cases)} search cases): "
                 f"{format_summary(w)} (bounds x2: 0.04, 0.1, 10 %).")
    lin = out["linear"]
    if lin:
        for k, L in lin.items():
            how = "fjedr.foreign (black-box FMU analysis)" if "plant_linearisation" in L else "fjedr.analysis.analyze"
            h.append(f"{how}, nominal, weights {k}: worst spectral radius {L['spectral_radius']:.4f} "
                     f"(t = {L['t_max_spectral_radius']:.3g} s), worst sampled gm {L['gm_db_sampled']:.3g} dB, "
                     f"pm {L['pm_sampled']:.3g} deg, dm {L['dm_sampled']:.3g} s.")
    h += ["", "Start vs written (also printed by fjedr tune):"] + compare_lines(out)
    return h


def cmd_tune_study(args) -> int:
    """``fjedr tune --study``: tune against a study's distribution, validate on the study as written."""
    study = load_study(args.study)
    plant = study.plant
    spec = args.start or "fat"
    start = _fat_start(spec, load_toml(controller_file(spec, plant)))
    keys = _keys(args.keys)
    default = _defaults()
    with flag_errors(TUNE_FLAGS):
        delays = parse_delays(args.delay if args.delay != default["delay"] else "0,1")
        out = tune_study(study, start, keys=keys, max_evals=args.max_evals, train_seed=args.train_seed,
                         train_samples=args.train_samples, delays=delays, engine=args.engine,
                         acceptance=args.acceptance, acceptance_seed=args.acceptance_seed)
    table = dict(out["table"], name=f"{plant.name}_fat",
                 description=f"FAT preset for {plant.name}, tuned against the study {study.name} (fjedr tune --study)")
    out_path = _out_path(args, plant.name)
    cmd = ["fjedr", "tune", "--study", str(args.study), "--start", spec, "--max-evals", str(args.max_evals),
           "--train-samples", str(args.train_samples), "--delay", ",".join(map(str, delays))]
    if args.train_seed is not None:
        cmd += ["--train-seed", str(args.train_seed)]
    if args.keys != default["keys"]:
        cmd += ["--keys", args.keys]
    if args.engine != default["engine"]:
        cmd += ["--engine", args.engine]
    if args.acceptance:
        cmd += ["--acceptance", str(args.acceptance), "--acceptance-seed", str(args.acceptance_seed)]
    cmd += ["--out", str(out_path)]
    _write_preset(out_path, format_preset(table, _study_header(out, study, shlex.join(cmd), spec)))
    for line in _study_header(out, study, shlex.join(cmd), spec)[7:]:
        print(line)
    print(f"wrote {out_path}")
    return 0


def _study_header(out: dict, study, command: str, start_spec: str) -> list[str]:
    """The leading comment of a preset written by ``fjedr tune --study``."""
    s, res = out["search"], out["result"]
    lines = [f"FAT preset for {study.plant.name}, written by `fjedr tune --study` against the study {study.name}.",
             "",
             f"How it was tuned: Nelder-Mead in log-parameter space over {', '.join(s['keys'])} from `{start_spec}`,",
             f"minimising J of fjedr.campaign.tuning over {out['train_samples']} plants drawn from the study's distribution",
             f"with seed {out['train_seed']} (the study's own seed {study.seed} is not among them), at delay(s) "
             f"{', '.join(map(str, out['delays']))}"
             + (f", and over {out['acceptance']} plants of the preset acceptance sample's distribution (seed "
                f"{out['acceptance_seed']}, bounds x2)." if out.get("acceptance") else "."),
             f"Reproduce: {command}",
             "",
             f"Cost: start {out['start_result']['total']:.4f}, written {res['total']:.4f} ({s['evaluations']} evaluations).",
             f"Training sample: {res['pass_rate']:.1%} of the runs within the bounds (start "
             f"{out['start_result']['pass_rate']:.1%})"
             + (f"; acceptance plants: {res['extra_pass_rate']:.1%} (start {out['start_result']['extra_pass_rate']:.1%})."
                if "extra_pass_rate" in res else "."),
             f"Nominal transient: |e| <= 0.05 rad from t = {res['transient'][0]:.2f} s, <= 0.02 rad from "
             f"t = {res['transient'][1]:.2f} s."]
    if out["validation"]:
        for label, rates in out["validation"].items():
            lines.append(f"Validation, the study as written ({out['validation_samples']} plants, seed {study.seed}), "
                         f"{label}: " + ", ".join(f"delay {d}: {r:.1%}" for d, r in rates.items()) + " within the bounds.")
    return lines
