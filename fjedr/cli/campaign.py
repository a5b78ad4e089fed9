"""``fjedr campaign``: run a study file, or the robustness study of the flags; exit codes 0 / 1 / 2 / 130."""
from __future__ import annotations

import argparse

from pathlib import Path

from ..campaign.execute import ClusterError, run_campaign
from ..campaign.foreign import foreign_campaign, write_foreign_campaign
from ..campaign.study_file import check_sample_count, load_study, robustness_study
from ..campaign.summary import write_outputs
from ..core.acceptance import violations
from ..core.argtypes import int_at_least, positive_float
from ..core.params import ParamError
from ..fmi.cosim import default_fmus
from ..fmi.portmap import as_port_map
from .options import add_plant_fmu_arguments

__all__ = ["add_arguments", "cmd_campaign", "cmd_campaign_foreign", "LEGACY_DEFAULTS"]

LEGACY_DEFAULTS = {"plant": "single_link_rig", "controller": "fat", "samples": 20, "rel": 0.2, "disturbance": 0.1,
                   "seed": 1, "stop_time": 20.0, "ts": 0.01, "relax": 2.0, "delay": 0}
"""The robustness study of the flags (models/studies/robustness.toml is the same study as a file)."""


def _number(text: str) -> float:
    """Any float, NaN included: the study's rules reject what is out of range, naming the flag."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


class _Given(argparse.Action):
    """Store the value and remember that the flag was given (a study file excludes the robustness flags)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        namespace.given = [*getattr(namespace, "given", []), self.dest]


def add_arguments(ap) -> None:
    """The ``fjedr campaign`` options."""
    ap.add_argument("study", nargs="?", help="study TOML file or shipped study name (models/studies/); "
                    "without it, the robustness study of the flags below")
    g = ap.add_argument_group("robustness study without a study file")
    g.add_argument("--plant", action=_Given, default=LEGACY_DEFAULTS["plant"], help="plant TOML file or model name (default: single_link_rig)")
    g.add_argument("--controller", action=_Given, default=LEGACY_DEFAULTS["controller"],
                   help="baseline | fat | fat_priors | paper | lqg | TOML file (default: fat)")
    g.add_argument("--samples", type=int_at_least(0), action=_Given, default=LEGACY_DEFAULTS["samples"], help="number of perturbed plants (default: 20; with a study file: its sample count)")
    g.add_argument("--rel", type=_number, action=_Given, default=LEGACY_DEFAULTS["rel"], help="relative parameter perturbation, 0 <= rel < 1 (default: 0.2 = +-20 %%)")
    g.add_argument("--disturbance", type=_number, action=_Given, default=LEGACY_DEFAULTS["disturbance"],
                   help="constant disturbance as a share of u_max, >= 0, 0 = none (default: 0.1)")
    g.add_argument("--seed", type=_integer, action=_Given, default=LEGACY_DEFAULTS["seed"], help="first perturbation seed, >= 0 (default: 1; with a study file: its seed, e.g. a second sample)")
    g.add_argument("--stop-time", type=positive_float, action=_Given, default=LEGACY_DEFAULTS["stop_time"], help="run length in s (default: 20)")
    g.add_argument("--ts", type=positive_float, action=_Given, default=LEGACY_DEFAULTS["ts"], help="controller sample time in s (default: 0.01)")
    g.add_argument("--delay", type=int, choices=(0, 1), action=_Given, default=LEGACY_DEFAULTS["delay"],
                   help="samples between command and application, 0 or 1 (default: 0; with a study file: its run.delay)")
    g.add_argument("--relax", type=positive_float, action=_Given, default=LEGACY_DEFAULTS["relax"], help="factor on the tracking bounds (default: 2)")
    ap.add_argument("--engine", choices=("auto", "batch", "perrun", "fmu", "native"),
                    help="auto: batched where it applies; native: the C loop (FAT on closed-form plants and "
                    "serial revolute URDF arms, else perrun) (default: the study's run.engine, auto)")
    ap.add_argument("--workers", type=int_at_least(1), default=2, help="LocalCluster worker processes (default: 2)")
    ap.add_argument("--scheduler", help="address of a running dask scheduler (default: dask's configuration "
                    "'scheduler-address', else a LocalCluster)")
    ap.add_argument("--batch-size", type=int_at_least(1), default=64, help="runs per task, batched engine (default: 64)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-figures", action="store_true", help="summary.json, campaign.csv and index.html only")
    ap.add_argument("--out", default="out/campaign", help="output folder; the same folder resumes (default: out/campaign/)")

    f = ap.add_argument_group("a plant FMU of your own (docs/foreign_plants.md): its map's [parameters] varied by --rel")
    add_plant_fmu_arguments(f)
    f.add_argument("--controller-fmu", default=None, metavar="FMU",
                   help="with --plant-fmu: the controller FMU (default: build/fmu/fjedr_controller_n1.fmu)")


STUDY_OVERRIDES = {"seed": "seed", "samples": "samples_count", "delay": "delay"}
"""Flags that also apply to a study file: a second sample of the same distribution (--seed), a longer
one (--samples) and the loop as a Jacobi master runs it (--delay 1), without copying the file."""


def _study(args):
    import dataclasses

    given = getattr(args, "given", [])
    if args.study:
        other = [g for g in given if g not in STUDY_OVERRIDES]
        if other:
            flag = "--" + other[0].replace("_", "-")
            raise ParamError(flag, flag, getattr(args, other[0]),
                             "the study file sets plant, controllers and run settings; give either a study file "
                             "or the robustness flags (--seed, --samples and --delay apply to a study file too)")
        if "samples" in given:  # before the file: its own count is checked as it loads
            check_sample_count("--samples", "--samples", args.samples)
        study = load_study(args.study)
        changes = {STUDY_OVERRIDES[g]: getattr(args, g) for g in given}
        return dataclasses.replace(study, **changes) if changes else study
    settings = {k: getattr(args, k) for k in LEGACY_DEFAULTS}
    return robustness_study(settings.pop("plant"), **settings)


def cmd_campaign(args) -> int:
    """Run the study; exit 0 if every run met the bounds, 1 on violations, failures or no cluster, 130 if interrupted."""
    import sys

    try:
        return _campaign(args)
    except ClusterError as exc:  # no scheduler, or the LocalCluster did not start: one line, exit 1
        print(f"fjedr: error: {exc}", file=sys.stderr)
        return 1


def _campaign(args) -> int:

    if getattr(args, "plant_fmu", None):  # a plant FMU through its port map: fjedr.campaign.foreign

        return cmd_campaign_foreign(args)
    study = _study(args)
    outcome = run_campaign(study, args.out, scheduler=args.scheduler, workers=args.workers, engine=args.engine,
                           batch_size=args.batch_size, progress=not args.no_progress)
    if outcome.interrupted:
        return 130
    summary = write_outputs(study, outcome.rows, outcome.out, figures=not args.no_figures)
    print(f"{'controller':<16} {'runs':>5} {'ok':>5} {'viol.':>5} {'fail':>5}   rms|e| median / p95 / worst [rad]"
          f"   max|e| worst [rad]   saturated after 2 s worst")
    for label, st in summary["per_controller"].items():
        rms, mx, sat = st["rms_error"], st["max_abs_error"], st["saturation_fraction_after_2s"]
        line = f"{label:<16} {st['runs']:>5} {st['ok']:>5} {st['violation']:>5} {st['failures']:>5}   "
        if rms:
            line += (f"{rms['median']:.4f} / {rms['p95']:.4f} / {rms['worst']:.4f}"
                     f"   {mx['worst']:.4f}   {sat['worst']:.1%}")
        print(line)
    bad = [r for r in outcome.rows if r["status"] != "ok"]
    for r in bad[:10]:
        print(f"  {r['sample_name']} / {r['controller']}: {r['status']}: {r['reason']}")
    if len(bad) > 10:
        print(f"  ... {len(bad) - 10} more in {outcome.out / 'campaign.csv'}")
    print(f"-> {outcome.out / 'summary.json'}, campaign.csv, index.html, {outcome.out / 'results.sqlite'}")
    return 0 if not bad else 1


def cmd_campaign_foreign(args) -> int:
    """``fjedr campaign --plant-fmu PLANT.fmu --map MAP.toml``: perturb the map's parameters, run the FMUs."""

    if args.map is None:
        raise ParamError(None, "--map", None, "a campaign on a plant FMU needs its port map (its [parameters] are varied)")
    check_sample_count("--samples", "--samples", args.samples)
    pm = as_port_map(args.map)
    controller = getattr(args, "controller_fmu", None) or default_fmus(build=True)[0]
    print(f"campaign: {args.samples + 1} runs of {Path(controller).name} on {Path(args.plant_fmu).name} "
          f"(+-{args.rel:.0%} on the {sum(isinstance(v, float) for v in pm.parameters.values())} Real parameters "
          f"of {pm.source}) on {args.workers} dask workers", flush=True)
    records = foreign_campaign(controller, args.plant_fmu, pm, args.samples, args.rel, args.seed, args.stop_time,
                               args.ts, args.workers)
    out = write_foreign_campaign(records, args.out, args.relax)
    ok = [r for r in records if r["status"] == "ok"]
    bad = {r["name"]: violations(r["summary"], args.relax) for r in ok}
    bad = {k: v for k, v in bad.items() if v}
    failed = [r for r in records if r["status"] != "ok"]
    for r in ok:
        s = r["summary"]
        print(f"  {r['name']}: rms|e| {max(s['rms_error']):.4f} rad, max|e| {max(s['max_abs_error']):.4f} rad"
              + (f"  VIOLATES {'; '.join(bad[r['name']])}" if r["name"] in bad else ""))
    for r in failed:
        print(f"  {r['name']}: failed: {r['error']}")
    print(f"{len(ok) - len(bad)}/{len(records)} runs meet the bounds x{args.relax:g} -> {out / 'campaign.csv'}")
    return 0 if not bad and not failed else 1
