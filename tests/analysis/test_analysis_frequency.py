"""L, |S| and |T| at the analysis' worst point (fjedr.analysis.frequency), against the analysis' own margins."""
import numpy as np
import pytest

from fjedr.analysis.frequency import loop_response, loop_system, sensitivities, worst_point_responses
from fjedr.analysis import analyze


def test_sensitivities_of_a_known_loop():
    import control as ct

    # L = 2/(s+1): S = (s+1)/(s+3), T = 2/(s+3); at omega = 0: |S| = 1/3, |T| = 2/3
    L = ct.ss(ct.tf([2.0], [1.0, 1.0]))
    w = np.array([1e-6, 1.0, 1e6])
    resp = loop_response(L, w)
    assert resp.shape == (3, 1, 1)
    S, T = sensitivities(resp)
    np.testing.assert_allclose(S, [1 / 3, abs((1j + 1) / (1j + 3)), 1.0], rtol=1e-6)
    np.testing.assert_allclose(T, [2 / 3, abs(2 / (1j + 3)), 0.0], atol=1e-5)


@pytest.fixture(scope="module")
def tuned():
    return analyze("single_link_rig", "fat", stop_time=4.0, points=5)


def test_worst_point_is_the_largest_spectral_radius_and_its_peak_is_Ms(tuned):
    r = worst_point_responses(tuned, points=4000)
    pt = next(p for p in tuned["points"] if p["t"] == r["t"])
    assert pt["spectral_radius"] == tuned["worst"]["spectral_radius"]
    # the |S| peak on a fine grid is that point's sensitivity peak Ms (computed by the margins code)
    assert r["continuous"]["S"].max() == pytest.approx(pt["Ms"], rel=2e-3)
    assert r["sampled"]["S"].max() == pytest.approx(pt["Ms_sampled"], rel=2e-3)
    assert np.all(np.isfinite(r["continuous"]["S"])) and np.all(np.isfinite(r["sampled"]["T"]))
    # the sampled loop's eigenvalues are the poles of the closed loop of L: I + L singular there
    Ld = loop_system(tuned["worst_loop"], "sampled", tuned["ts"])
    import control as ct

    cl = ct.feedback(Ld, np.eye(1))
    assert max(abs(cl.poles())) == pytest.approx(pt["spectral_radius"], rel=1e-6)
