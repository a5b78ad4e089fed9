"""The counterparts of the paper's Figs. 4-10 are written per run; signals a controller lacks are skipped."""
from fjedr.figures import FIGURES, paper_figures
from fjedr.params import load_plant
from fjedr.presets import make_controller
from fjedr.sim import simulate


def _run(spec):
    plant = load_plant("single_link_rig")
    ctrl, _, _ = make_controller(spec, plant, 0.01)
    return simulate(plant, ctrl, stop_time=1.0, ts=0.01)


def test_fat_run_gives_every_figure(tmp_path):
    paths = paper_figures(_run("fat"), tmp_path, "tuned", 12.0)
    assert [p.name for p in paths] == [f"tuned_{stem}.png" for stem, *_ in FIGURES]
    assert all(p.stat().st_size > 5000 for p in paths)


def test_baseline_run_skips_the_adaptive_estimates(tmp_path):
    names = {p.name for p in paper_figures(_run("baseline"), tmp_path, "base", 12.0)}
    assert names == {"base_fig4_tracking.png", "base_fig6_voltage.png"}
