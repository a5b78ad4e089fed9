"""The Python API of ``import fjedr``: one function per task, each taking a name, a path or the object.

A plant is a shipped model name (``"single_link_rig"``), a TOML path or a
:class:`~fjedr.core.params.PlantParams`; a controller is a preset name (``"fat"``: the
plant's tuned preset, ``"paper"``, ``"baseline"``), a TOML path or a controller object
(:class:`~fjedr.core.controller.FatController`, :class:`~fjedr.core.baseline.BaselineController`).
The default controller is ``"fat"``, as on the command line.  Every function is a thin
adapter to the module that does the work (named in its docstring).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from .analysis import analysis_of
from .build.fmu_build import CONTROLLER_N, build_all
from .campaign.execute import run_campaign as execute_campaign
from .campaign.study import Study
from .campaign.study_file import load_study, robustness_study
from .core.extras import require
from .core.params import MODELS_DIR, PlantParams, load_plant as load_plant_file, load_toml
from .core.presets import controller_file, make_controller
from .fmi.cosim import cosim as run_cosim
from .fmi.ssp import fmu_parameter_values
from .sim.loop import simulate as run_loop
from .tuning import tune as run_tune

__all__ = ["load_plant", "load_controller", "simulate", "cosim", "build_fmus", "analyze", "tune", "run_campaign"]

DEFAULT_PLANT = "single_link_rig"
DEFAULT_CONTROLLER = "fat"


def load_plant(plant=DEFAULT_PLANT):
    """A validated :class:`~fjedr.core.params.PlantParams` from a model name, a TOML path, or the object itself."""
    return plant if isinstance(plant, PlantParams) else load_plant_file(plant)


def load_controller(controller=DEFAULT_CONTROLLER, plant=DEFAULT_PLANT, ts: float = 0.01):
    """A controller for ``plant`` at sample time ``ts`` (s) from a preset name, a TOML path, or the object itself."""
    if hasattr(controller, "step") and hasattr(controller, "reset"):
        return controller
    return make_controller(str(controller), load_plant(plant), ts)[0]


def simulate(plant=DEFAULT_PLANT, controller=DEFAULT_CONTROLLER, stop_time: float = 20.0, ts: float = 0.01,
             **kwargs):
    """The in-process closed loop (:func:`fjedr.sim.loop.simulate`): a :class:`~fjedr.sim.loop.Result` (columns, summary).

    ``kwargs``: ``x0``, ``velocity_measured``, ``delay`` as in :func:`fjedr.sim.loop.simulate`.
    A controller object is reset first.
    """
    p = load_plant(plant)
    ctrl = load_controller(controller, p, ts)
    ctrl.reset()
    return run_loop(p, ctrl, stop_time=stop_time, ts=ts, **kwargs)


def build_fmus(out="build/fmu", plants=None, n_values=None) -> list[Path]:
    """Build the controller FMUs (one per joint count) and the plant FMUs (:func:`fjedr.build.fmu_build.build_all`).

    ``plants``: model names (default: every shipped plant); ``n_values``: joint counts of
    the controller FMUs (default: those of ``plants``, or 1, 2, 3).  Returns the paths.
    """
    names = None if plants is None else [load_plant(p).name for p in plants]
    if n_values is None:
        n_values = CONTROLLER_N if names is None else sorted({load_plant(p).n for p in names})
    return build_all(out, docs=None, n_values=tuple(n_values), models=names)


def cosim(plant=DEFAULT_PLANT, controller=DEFAULT_CONTROLLER, stop_time: float = 20.0, step: float = 0.01,
          fmu_dir="build/fmu", build: bool = True, **kwargs):
    """Co-simulate a controller FMU and a plant FMU with fjedr's fmpy master (:func:`fjedr.fmi.cosim.cosim`).

    ``plant``: a plant FMU path, or a plant (name, TOML, object) whose FMU
    ``fjedr_plant_<name>.fmu`` is taken from ``fmu_dir`` (built there if missing and
    ``build``).  ``controller``: a controller FMU path (run with its own start values), or a
    preset (name, TOML, object): the controller FMU for the plant's joint count with the
    preset's parameters.  ``kwargs``: ``order``, ``parameters``, ``connections`` of
    :func:`fjedr.fmi.cosim.cosim`.  Returns a :class:`~fjedr.sim.loop.Result`.
    """
    fmu_dir = Path(fmu_dir)
    if str(plant).endswith(".fmu"):
        plant_fmu, p = Path(plant), None
    else:
        p = load_plant(plant)
        plant_fmu = fmu_dir / f"fjedr_plant_{p.name}.fmu"
    parameters = dict(kwargs.pop("parameters", None) or {})
    if str(controller).endswith(".fmu"):
        ctrl_fmu = Path(controller)
    else:
        if p is None:
            raise ValueError("a controller preset needs the plant as a model (name, TOML or object), "
                             "not only its FMU: pass plant=name or controller=path.fmu")
        ctrl = load_controller(controller, p, step)
        ctrl_fmu = fmu_dir / f"fjedr_controller_n{p.n}.fmu"
        parameters["controller"] = {"Ts": step, **fmu_parameter_values(ctrl.params),
                                    **parameters.get("controller", {})}
    missing = [f for f in (ctrl_fmu, plant_fmu) if not f.is_file()]
    if missing and build and p is not None:
        build_fmus(fmu_dir, plants=[p.name], n_values=[p.n])
    return run_cosim(ctrl_fmu, plant_fmu, stop_time=stop_time, step=step, parameters=parameters, **kwargs)


def analyze(plant=DEFAULT_PLANT, controller=DEFAULT_CONTROLLER, stop_time: float = 20.0, ts: float = 0.01,
            points: int = 50, **kwargs):
    """Linearised checks along a run (:func:`fjedr.analysis.analysis_of`): an :class:`~fjedr.analysis.Analysis`.

    The result reads like the JSON of :func:`fjedr.analysis.analyze` (``a["verdict"]``,
    ``a["points"]``) and gives python-control systems at each time of ``a.times``:
    ``a.plant(t)``, ``a.controller(t)``, ``a.loop(t)``, ``a.loop_transfer(t)`` (L = -K P),
    ``a.sampled_loop(t)`` and ``a.sampled_loop_transfer(t)`` (discrete, dt = ts).
    ``kwargs``: ``weights``, ``bode_points``, ``ltv``, ``fmu_dir``, ``fmu_points``, ``progress``.
    """
    return analysis_of(load_plant(plant), controller, stop_time=stop_time, ts=ts, points=points, **kwargs)


def tune(plant=DEFAULT_PLANT, start=None, **kwargs) -> dict:
    """The gain assistant (:func:`fjedr.tuning.tune`) from a start preset; returns what ``fjedr tune`` writes.

    ``start``: a preset name or TOML path, or the preset table (dict); default the plant's
    tuned preset if it has one, else the paper's gains.  ``kwargs`` as in :func:`fjedr.tuning.tune`.
    """
    p = load_plant(plant)
    if start is None:
        start = "fat" if (MODELS_DIR / f"{p.name}.fat.toml").exists() else "paper"
    table = dict(start) if isinstance(start, dict) else load_toml(controller_file(str(start), p))
    return run_tune(p, table, **kwargs)


def run_campaign(plant=DEFAULT_PLANT, controller=DEFAULT_CONTROLLER, samples: int = 20, rel: float = 0.2,
                 disturbance: float = 0.1, seed: int = 1, stop_time: float = 20.0, ts: float = 0.01,
                 workers: int = 2, client=None, progress: bool = False, study=None, out=None,
                 scheduler: str | None = None) -> list[dict]:
    """A campaign on dask (:func:`fjedr.campaign.run_campaign`): one row per sample x controller.

    ``study``: a study file, the name of a shipped study (``models/studies/``) or a
    :class:`fjedr.campaign.study.Study`; without it, the robustness study of the other arguments
    (nominal, ``samples`` perturbed plants, +-``rel``, seeds ``seed``..., and the nominal
    plant with a constant disturbance of ``disturbance`` x u_max).  ``out``: the output
    folder holding the results store (the same folder resumes); default: a new temporary
    folder.  Needs ``fjedr[campaign]``.
    """
    require("distributed")
    if study is None:
        s = robustness_study(str(plant), str(controller), samples, rel, disturbance, seed, stop_time, ts)
    else:
        s = study if isinstance(study, Study) else load_study(study)
    out = tempfile.mkdtemp(prefix="fjedr-campaign-") if out is None else out
    return execute_campaign(s, out, client=client, workers=workers, scheduler=scheduler, progress=progress).rows
