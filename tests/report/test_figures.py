"""The counterparts of the paper's Figs. 4-10 (plus e(t)) are written per run; signals a controller lacks are skipped."""
import numpy as np

from fjedr.report.figures import FIGURES, paper_figures
from fjedr.core.params import load_plant
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate


def _run(spec, stop_time=1.0, plant="single_link_rig"):
    plant = load_plant(plant)
    ctrl, _, _ = make_controller(spec, plant, 0.01)
    return simulate(plant, ctrl, stop_time=stop_time, ts=0.01)


def test_fat_run_gives_every_figure(tmp_path):
    paths = paper_figures(_run("fat"), tmp_path, "tuned", 12.0)
    assert [p.name for p in paths] == [f"tuned_{stem}.png" for stem, *_ in FIGURES]
    assert all(p.stat().st_size > 5000 for p in paths)


def test_baseline_run_skips_the_adaptive_estimates(tmp_path):
    names = {p.name for p in paper_figures(_run("baseline"), tmp_path, "base", 12.0)}
    assert names == {"base_fig4_tracking.png", "base_error.png", "base_fig6_voltage.png"}


def test_vector_formats_and_one_voltage_panel_per_joint(tmp_path):
    import matplotlib.pyplot as plt

    res = _run("fat", 0.3, "two_link_planar")
    paths = paper_figures(res, tmp_path, "two", [24.0, 24.0], formats=("png", "svg"))
    svg = tmp_path / "two_fig6_voltage.svg"
    assert svg in paths and svg.read_text().lstrip().startswith("<?xml")
    assert svg.read_text().count("u[2]") >= 1 and np.isfinite(res.columns["u[2]"]).all()
    plt.close("all")
