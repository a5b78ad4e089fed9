"""Margins of a loop realisation (fjedr.analysis.margins) against python-control's own."""
from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

import fjedr.analysis as an


def test_loop_margins_agree_with_python_control():
    for L_tf in (ct.tf([4.0], [1.0, 3.0, 2.0, 0.0]), ct.tf([10.0, 5.0], [1.0, 6.0, 11.0, 6.0, 0.0])):
        s = ct.ss(L_tf)
        m = an.loop_margins(s.A, s.B, s.C, s.D)
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(L_tf)
        assert m["closed_loop_stable"]
        assert m["gm"] == pytest.approx(gm, rel=1e-6)
        assert m["pm"] == pytest.approx(pm, rel=1e-6)
        assert m["dm"] == pytest.approx(math.radians(pm) / wgc, rel=1e-6)
        S = ct.feedback(1, L_tf)
        w = np.logspace(-3, 3, 20000)
        assert m["Ms"] == pytest.approx(np.max(np.abs(S(1j * w))), rel=1e-3)
    # sampled loop
    Ld = ct.sample_system(ct.tf([4.0], [1.0, 3.0, 2.0, 0.0]), 0.05, method="zoh")
    s = ct.ss(Ld)
    m = an.loop_margins(s.A, s.B, s.C, s.D, dt=0.05)
    gm, pm, *_ = ct.stability_margins(Ld, method="poly")
    assert m["gm"] == pytest.approx(gm, rel=1e-5) and m["pm"] == pytest.approx(pm, rel=1e-5)
