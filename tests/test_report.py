"""The HTML/JSON report of a linearised analysis (fjedr.report)."""
from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser

import pytest

from fjedr.linear import analyze
from fjedr.report import figures, write_report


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
    assert len(tags.imgs) >= 5                       # eigs, rho, margins, bode, run
    for src in tags.imgs:
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    for name in ("eigs", "rho", "margins", "bode", "run"):
        assert (out / f"fig_{name}.png").stat().st_size > 1000
    assert a["verdict"] in text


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
    from fjedr.controller import FatController, load_controller
    from fjedr.params import load_plant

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
