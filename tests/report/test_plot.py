"""``fjedr plot``: reading runs, the saturation/chatter helpers, overlaid figures in every format."""
from __future__ import annotations

import numpy as np
import pytest

from fjedr.cli import main
from fjedr.core.params import ParamError, load_plant
from fjedr.report.plot import chatter_window, pyplot, read_result, saturated_segments, voltage_axes
from fjedr.core.presets import make_controller
from fjedr.sim.loop import simulate, write_result


def test_saturated_segments_are_the_runs_of_samples_over_the_limit():
    t = np.arange(10) * 0.01
    u = np.array([0, 13, 14, 0, 0, -12.5, 0, 0, 12, 13])
    segs = saturated_segments(t, u, 12.0)
    np.testing.assert_allclose(segs, [(0.01, 0.03), (0.05, 0.06), (0.09, 0.10)], atol=1e-12)
    assert saturated_segments(t, np.full(10, 12.0), 12.0) == []       # at the limit is not over it


def test_chatter_window_finds_switching_between_the_limits():
    t = np.arange(2001) * 0.01
    smooth = 5 + 3 * np.sin(t)
    bang = np.where((np.arange(t.size) // 7) % 2 == 0, 12.0, -12.0)   # the paper-gains run switches every ~7 samples
    assert chatter_window(t, smooth, 12.0) is None
    a, b = chatter_window(t, bang, 12.0)
    assert b - a == pytest.approx(0.4) and a >= 9.5                   # in the steady second half
    plt = pyplot()
    fig, axs = plt.subplots(2)
    voltage_axes(axs[0], t, bang, bang * 2, 12.0, label="u")
    voltage_axes(axs[1], t, smooth, smooth, 12.0, label="u")
    assert len(axs[0].child_axes) == 1 and len(axs[1].child_axes) == 0   # the inset only where it chatters
    plt.close(fig)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    plant = load_plant("single_link_rig")
    out = tmp_path_factory.mktemp("runs")
    for spec in ("fat", "paper"):
        ctrl, label, _ = make_controller(spec, plant, 0.01)
        write_result(simulate(plant, ctrl, stop_time=2.0, ts=0.01), out / spec, {"controller": label})
    return out


def test_read_result_gives_the_columns_and_summary(runs):
    res = read_result(runs / "fat")
    again = read_result(runs / "fat" / "result.csv")
    assert res.summary["u_max"] == [12.0] and np.array_equal(res.columns["theta[1]"], again.columns["theta[1]"])
    assert res.time[-1] == pytest.approx(2.0) and "D_hat[1,1]" in res.columns


def test_plot_overlays_runs_in_the_asked_formats(runs, tmp_path, capsys):
    out = tmp_path / "fig"
    assert main(["plot", str(runs / "fat"), str(runs / "paper"), "--out", str(out), "--format", "png", "pdf"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"{s}.{f}" for s in ("tracking", "error", "voltage", "motor", "weights")
                           for f in ("png", "pdf"))
    assert (out / "voltage.pdf").read_bytes()[:4] == b"%PDF"
    assert len(capsys.readouterr().out.splitlines()) == 10


def test_bad_input_is_one_line_and_exit_2(runs, tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing" in err[0] and "result.csv" in err[0]
    bad = tmp_path / "bad.csv"
    bad.write_text("t,theta[1]\n0,1\n")
    with pytest.raises(ParamError, match="time"):
        read_result(bad)
    assert main(["plot", str(runs / "fat"), "--label", "a", "--label", "b", "--out", str(tmp_path / "o")]) == 2
