"""Campaigns: a study (plant, controllers, uncertain quantities) run on dask.distributed, resumable.

* :mod:`.study` describes what to run (TOML, ``models/studies/``);
* :mod:`.execute` runs it on a LocalCluster or an existing scheduler, every finished
  run appended at once to the results store (:mod:`.store`, SQLite in the output
  folder), so the same command resumes an interrupted campaign;
* :mod:`.runs` is the work of one task on a worker (per-run, batched or FMU engine);
* :mod:`.summary` writes summary.json, campaign.csv, figures and index.html;
* :mod:`fjedr.core.acceptance` holds the tracking bounds a run is checked against;
* :mod:`.foreign` runs a campaign on a plant FMU fjedr did not generate.

Command line (:mod:`fjedr.cli.campaign`): ``fjedr campaign STUDY.toml`` or the robustness study of the flags,
``fjedr campaign --plant single_link_rig --controller fat --samples 20``.
"""
from .execute import CampaignOutcome, run_campaign, run_local
from .summary import write_outputs

__all__ = ["run_campaign", "run_local", "CampaignOutcome", "write_outputs"]
