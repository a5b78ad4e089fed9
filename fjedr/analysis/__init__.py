"""Linear analysis of the FJEDR closed loop with python-control, one module per concept.

========================  ===============================================================
:mod:`.models`            ``control.nlsys`` of plant (eqs. 1-3) and controllers, the loop
:mod:`.stepmap`           the implemented discrete controller step, linearised
:mod:`.margins`           gain, phase, delay margins and Ms of a loop realisation
:mod:`.sampled`           ZOH plant closed with the step map; growth along the run (LTV)
:mod:`.linearize`         recording a run, every linear check at one of its samples
:mod:`.conditions`        the paper's conditions (27), (28), (32), (38) with a run's numbers
:mod:`.verdict`           stable / marginal / unstable along the run, and why
:mod:`.fmu_check`         the plant linearisation against finite differences of a plant FMU
:mod:`.run`               :func:`analyze`: all of the above along one run
:mod:`.systems`           :class:`Analysis`: the same as python-control systems at each time
:mod:`.frequency`         L, |S| and |T| at the worst point of an analysis (Nyquist, sensitivities)
:mod:`.learning`          the W_g law as a linear internal model: its learning poles (derivation 10)
========================  ===============================================================
"""
from .conditions import paper_conditions
from .fmu_check import (FMU_CHECK_FLOOR, FMU_CHECK_RTOL, PlantFmu, entrywise_relative_error,
                        fmu_linearization_check, fmu_params_mismatch, fmu_step_jacobian, zoh_step_matrices)
from .linearize import linearize_point
from .margins import loop_margins
from .models import (Models, closed_loop, controller_nlsys, controller_op, open_loop, plant_nlsys, signal_names,
                     tau_equivalent)
from .run import analyze, to_jsonable
from .sampled import ltv_growth, sampled_loop
from .systems import Analysis, analysis_of
from .stepmap import discrete_controller_jacobian, flatten_state, reduce_weight_modes

__all__ = [
    "signal_names",
    "tau_equivalent",
    "plant_nlsys",
    "controller_nlsys",
    "closed_loop",
    "open_loop",
    "controller_op",
    "Models",
    "flatten_state",
    "discrete_controller_jacobian",
    "sampled_loop",
    "reduce_weight_modes",
    "loop_margins",
    "linearize_point",
    "ltv_growth",
    "paper_conditions",
    "analyze",
    "PlantFmu",
    "fmu_step_jacobian",
    "zoh_step_matrices",
    "entrywise_relative_error",
    "fmu_linearization_check",
    "fmu_params_mismatch",
    "FMU_CHECK_RTOL",
    "FMU_CHECK_FLOOR",
    "to_jsonable",
    "Analysis",
    "analysis_of",
]
