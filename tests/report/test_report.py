"""The HTML/JSON report of a linearised analysis (fjedr.report.analysis_report)."""
from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from fmu_fixtures import fmu_dir  # noqa: F401

from fjedr.analysis import analyze
from fjedr.report.analysis_report import figures, write_report


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.external = [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag in ("script", "link") or (tag == "img" and not a.get("src", "").startswith("data:")):
            self.external.append((tag, a))


def _strict(text):
    def bad(c):
        raise ValueError(f"non-strict JSON constant {c}")
    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def baseline_report(tmp_path_factory):
    a, res = analyze("single_link_rig", "baseline", stop_time=4.0, points=6, return_result=True)
    out = tmp_path_factory.mktemp("report")
    return a, write_report(a, res, out), out


def test_report_files_exist_and_embed_the_figures(baseline_report):
    a, path, out = baseline_report
    assert path == out / "report.html" and path.exists()
    text = path.read_text(encoding="utf-8")
    assert '<img src="data:image/png;base64,' in text
    tags = _Tags()
    tags.feed(text)
    assert not tags.external                          # readable offline: nothing to fetch
    assert len(tags.imgs) >= 8                       # eigs, rho, margins, bode, poles, nyquist, sensitivity, run
    for src in tags.imgs:
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    for name in ("eigs", "rho", "margins", "bode", "run", "poles", "nyquist", "sensitivity"):
        assert (out / f"fig_{name}.png").stat().st_size > 1000
    assert a["verdict"] in text


def test_pole_map_holds_every_points_eigenvalues_coloured_by_time(baseline_report):
    a, _, _ = baseline_report
    fig = figures(a)["poles"]
    s_plane, z_plane = fig.axes[:2]
    for ax, key in ((s_plane, "eigs"), (z_plane, "eigs_sampled")):
        offsets = np.concatenate([c.get_offsets() for c in ax.collections])
        colours = np.concatenate([c.get_array() for c in ax.collections])
        want = np.array([e for p in a["points"] for e in p[key]])
        np.testing.assert_allclose(np.sort(offsets[:, 0]), np.sort(want[:, 0]))
        assert set(np.round(colours, 9)) == {round(p["t"], 9) for p in a["points"]}
    # the largest |z| on the z-plane map is the spectral radius of the verdict
    rho = max(abs(complex(*e)) for p in a["points"] for e in p["eigs_sampled"])
    assert rho == pytest.approx(a["worst"]["spectral_radius"], rel=1e-12)
    import matplotlib.pyplot as plt

    plt.close("all")


def test_verdict_lines_say_which_way_the_stability_rule_went():
    from fjedr.report.analysis_report import run_stability

    rule = "finite and max |e| over the second half < 0.25 rad"
    bad = {"finite": True, "stable": False, "max_abs_error": [1.5654], "stable_rule": rule}
    good = {"finite": True, "stable": True, "max_abs_error": [0.0125], "stable_rule": rule}
    assert run_stability(bad) == f"not stable: max|e| 1.57 rad over the second half breaks the rule ({rule})"
    assert run_stability(good).startswith("stable: max|e| 0.0125 rad over the second half meets the rule")
    assert "not finite" in run_stability({**bad, "finite": False})


def test_analysis_json_is_strict_and_complete(baseline_report):
    a, _, out = baseline_report
    data = _strict((out / "analysis.json").read_text())
    assert data["verdict"] == a["verdict"]
    assert len(data["points"]) == len(a["points"])
    p = data["points"][0]
    for key in ("t", "max_real_eig", "spectral_radius", "gm", "pm", "dm", "Ms", "saturated"):
        assert key in p
    assert re.match(r"sampled loop at Ts = 10 ms stable", data["verdict"])


def test_saturated_segments_are_shaded_on_every_time_plot(tmp_path):
    from fjedr.core.controller import FatController
    from fjedr.core.fat_params import load_controller
    from fjedr.core.params import load_plant

    p = load_plant("single_link_rig")
    ctrl = FatController(load_controller({}, 1, r=p.joint.r, u_max=p.joint.u_max), 1, 0.01)
    a, res = analyze(p, ctrl, stop_time=2.0, points=4, return_result=True)
    assert a["saturation"]["segments"]               # the paper's gains saturate this plant
    figs = figures(a, res)
    for name in ("eigs", "rho", "margins", "run"):
        for ax in figs[name].axes:
            assert any(type(patch).__name__ in ("Polygon", "Rectangle") for patch in ax.patches), name
    path = write_report(a, res, tmp_path)
    text = path.read_text(encoding="utf-8")
    assert "Assumption 2" in text and "delta of (32)" in text
    _strict((tmp_path / "analysis.json").read_text())


# --------------------------------------------------------------------------- headless browser
CHROMIUM = "/usr/bin/chromium"


def _png_ok(data: bytes) -> bool:
    return data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 100


def test_report_renders_in_headless_chromium(baseline_report, tmp_path):
    """The report as a browser shows it: exit status 0, a screenshot that is not blank, valid embedded PNGs."""
    import os
    import shutil
    import subprocess

    import numpy as np
    from matplotlib import image as mpimg

    _, path, _ = baseline_report
    text = path.read_text(encoding="utf-8")
    tags = _Tags()
    tags.feed(text)
    assert tags.imgs and all(src.startswith("data:image/png;base64,") for src in tags.imgs)
    for src in tags.imgs:
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert _png_ok(png)
        img = mpimg.imread(__import__("io").BytesIO(png), format="png")
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100

    exe = CHROMIUM if os.path.exists(CHROMIUM) else shutil.which("chromium")
    if not exe:
        if os.environ.get("FJEDR_REQUIRE_CHROMIUM"):
            pytest.fail(f"chromium is required (FJEDR_REQUIRE_CHROMIUM is set) but {CHROMIUM} is missing")
        pytest.skip(f"chromium is not installed ({CHROMIUM} missing; CI installs it with apt-get install -y chromium)")
    shot = tmp_path / "report.png"
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
           f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}", "--window-size=1100,2400",
           path.resolve().as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert shot.exists() and _png_ok(shot.read_bytes())
    img = mpimg.imread(str(shot))
    assert img.shape[:2] == (2400, 1100)
    rgb = np.round(img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    colours = np.unique(rgb, axis=0)
    not_white = np.mean(np.any(rgb < 245, axis=1))
    assert len(colours) > 200, len(colours)          # text, figures, the verdict box: many colours
    assert not_white > 0.05, not_white                # not a blank page
    # the verdict box (green for a stable verdict, #e2f0d9) is on the screen
    assert np.any(np.all(np.abs(rgb.astype(int) - [0xE2, 0xF0, 0xD9]) <= 2, axis=1))


# --------------------------------------------------------------------------- fjedr analyze
def test_cmd_analyze_writes_the_report_and_prints_the_verdict(tmp_path, capsys):
    import argparse

    from fjedr.cli.analyze import add_analyze_arguments, cmd_analyze

    ap = argparse.ArgumentParser(prog="fjedr analyze")
    add_analyze_arguments(ap)
    defaults = ap.parse_args([])
    assert (defaults.plant, defaults.controller, defaults.stop_time, defaults.ts, defaults.points,
            defaults.out, defaults.fmu_dir) == ("single_link_rig", "fat", 20.0, 0.01, 50, "out/analysis", None)
    out = tmp_path / "an"
    args = ap.parse_args(["--controller", "baseline", "--stop-time", "3", "--points", "5", "--out", str(out)])
    assert cmd_analyze(args) == 0
    cap = capsys.readouterr()
    assert (out / "report.html").exists() and (out / "analysis.json").exists()
    data = _strict((out / "analysis.json").read_text())
    lines = cap.out.splitlines()
    assert lines[0] == data["verdict"] and lines[0].startswith("sampled loop at Ts = 10 ms stable")
    assert any(line.startswith("run: rms|e|") for line in lines)
    assert f"wrote {out / 'report.html'}" in cap.out
    assert "linearising at 5 points" in cap.err and "writing the report" in cap.err   # progress on stderr
    assert data["verdict"] not in cap.err
    with pytest.raises(SystemExit):
        ap.parse_args(["--points", "0"])
    with pytest.raises(SystemExit):
        ap.parse_args(["--ts", "-1"])


def test_cmd_analyze_with_fmu_dir(fmu_dir, tmp_path, capsys):
    import argparse

    from fjedr.cli.analyze import add_analyze_arguments, cmd_analyze

    fmus = fmu_dir                     # the session's FMUs (tests/fmu_fixtures.py), built once by build_fmu.py
    ap = argparse.ArgumentParser()
    add_analyze_arguments(ap)
    args = ap.parse_args(["--controller", "baseline", "--stop-time", "2", "--points", "4", "--out",
                          str(tmp_path / "an"), "--fmu-dir", str(fmus)])
    assert cmd_analyze(args) == 0
    cap = capsys.readouterr()
    assert "FMU cross-check (fjedr_plant_single_link_rig.fmu)" in cap.out and ": agrees;" in cap.out
    data = _strict((tmp_path / "an" / "analysis.json").read_text())
    assert data["fmu_check"]["passes"]
