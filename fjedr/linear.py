"""Former home of the linear analysis, now :mod:`fjedr.analysis`; every name it had is re-exported here.

New code imports from :mod:`fjedr.analysis` (or its modules); this module keeps
``from fjedr.linear import ...`` and ``fjedr.linear.<name>`` working.
"""
from .analysis import *  # noqa: F401,F403
from .analysis import __all__  # noqa: F401
from .analysis.conditions import _fit_time_basis  # noqa: F401
from .analysis.fmu_check import _FMU_TRUE_STATE, _fmu_check_along_run  # noqa: F401
from .analysis.linearize import _Recorder, _segments, _ss_parts  # noqa: F401
from .analysis.margins import _bisect, _freqresp, _Response, _siso_margins  # noqa: F401
from .analysis.models import Models as _Models  # noqa: F401
from .analysis.models import _basis_at, _kind, _reference_of, _weight_names  # noqa: F401
from .analysis.run import _controller_from  # noqa: F401
from .analysis.stepmap import (_NOT_STATE, _get_path, _null_basis_transform, _spec_slices,  # noqa: F401
                               _unflatten_into)
from .analysis.verdict import (GROWTH_LIMIT, LTV_RATE_LIMIT, TRACK_MAX, TRACK_RMS, _closest_to_zero,  # noqa: F401
                               _ltv_verdict, _run_stable, _run_tracks, _verdict, _verdict_reasons)
