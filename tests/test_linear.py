"""fjedr.linear, the former home of the analysis, still offers every name it had, as the same objects."""
from __future__ import annotations

import importlib

import pytest

import fjedr.analysis as an
from fjedr import linear

# (name, module of fjedr.analysis that defines it): every top-level name of the former fjedr/linear.py
FORMER_NAMES = [
    *[(n, "models") for n in ("signal_names", "_weight_names", "tau_equivalent", "plant_nlsys", "_kind",
                              "_reference_of", "controller_nlsys", "closed_loop", "controller_op", "_basis_at")],
    *[(n, "stepmap") for n in ("_NOT_STATE", "flatten_state", "_unflatten_into", "_get_path", "_spec_slices",
                               "discrete_controller_jacobian", "_null_basis_transform", "reduce_weight_modes")],
    *[(n, "margins") for n in ("_freqresp", "_Response", "loop_margins", "_bisect", "_siso_margins")],
    *[(n, "sampled") for n in ("sampled_loop", "ltv_growth")],
    *[(n, "linearize") for n in ("_ss_parts", "linearize_point", "_Recorder", "_segments")],
    *[(n, "conditions") for n in ("_fit_time_basis", "paper_conditions")],
    *[(n, "fmu_check") for n in ("FMU_CHECK_RTOL", "FMU_CHECK_FLOOR", "_FMU_TRUE_STATE", "PlantFmu",
                                 "fmu_params_mismatch", "fmu_step_jacobian", "zoh_step_matrices",
                                 "entrywise_relative_error", "fmu_linearization_check", "_fmu_check_along_run")],
    *[(n, "run") for n in ("_controller_from", "analyze", "to_jsonable")],
    *[(n, "verdict") for n in ("TRACK_RMS", "TRACK_MAX", "_run_tracks", "_verdict_reasons", "_run_stable",
                               "LTV_RATE_LIMIT", "_ltv_verdict", "_closest_to_zero", "GROWTH_LIMIT", "_verdict")],
]


@pytest.mark.parametrize("name, module", FORMER_NAMES)
def test_former_name_is_the_analysis_object(name, module):
    assert getattr(linear, name) is getattr(importlib.import_module(f"fjedr.analysis.{module}"), name)


def test_public_api_is_the_same():
    assert linear.__all__ == an.__all__
    assert linear._Models is an.Models
    for name in an.__all__:
        assert getattr(linear, name) is getattr(an, name)
