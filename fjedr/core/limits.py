"""Limits on the work and the memory one request may cost, each with its reason.

Nothing a user or a file sends may hang the process or exhaust its memory: every
loop whose length comes from an input, and every allocation whose size does, is
bounded here.  A request beyond a limit raises :class:`LimitError` (a
:class:`fjedr.core.params.ParamError`: one line naming the input, the value, the limit
and why; exit code 2 on the command line) before any work is done.

The same numbers are listed in docs/limits.md.
"""
from __future__ import annotations

from typing import Any

from ..errors import ParamError

__all__ = [
    "LimitError", "check_at_most",
    "MAX_SAMPLES", "MAX_STUDY_SAMPLES", "MAX_MAGNITUDE", "MIN_POSITIVE", "MAGNITUDE_BOUNDED", "magnitude_violation", "MAX_SUBSTEPS", "MAX_BETA", "FIELD_MAX",
    "MAX_PARAM_FILE_BYTES", "MAX_SSD_BYTES", "MAX_ARCHIVE_MEMBERS", "MAX_UNPACKED_BYTES",
]

MAX_SAMPLES = 2_000_000
"""Samples (macro steps + 1) of one in-process run or co-simulation.  Every sample is kept
in memory as a result row (about 40 values of 8 bytes for one joint, 110 for three), so
this bounds a run's result to a few hundred MB: 2e6 samples are 5.5 h at Ts = 10 ms."""

MAX_STUDY_SAMPLES = 100_000
"""Sampled plants of one study (``samples``, ``--samples``, the size of a grid, the training
sample of ``tune``).  The sample table is drawn in memory before the first run: 1e5
Monte-Carlo samples of the 10 uncertain quantities of models/studies/robustness.toml took
39 s and 76 MB here, and each sample is one run per controller (minutes of CPU per thousand);
1e9 grew the process by ~14 MB/s for minutes without a line of output."""

MAX_SUBSTEPS = 10_000
"""Integrator substeps in one communication interval (:mod:`fjedr.core.integrate`).  The
substep is 1/40 of the fastest flexible-mode period (2.2 ms to 4.5 ms on the shipped
models), so one interval may last up to 20-45 s; a longer one (``--ts 1e9``) or a plant
whose flexible mode is absurdly fast (``K = [1e308]``) would loop for hours."""

MAX_BETA = 1_000
"""Fourier basis terms (beta).  The weights take (2n + 2) n beta values and every sample
costs O(n^2 beta) operations; beta = 1e8 asked for 2.98 GiB.  The paper's beta is 5-11."""

MAX_MAGNITUDE = 1e12
"""Largest |value| of a number of the controller, its reference and the sensors
(:data:`MAGNITUDE_BOUNDED`).  Their arithmetic multiplies a few of them with each other
and with the signals (K_D Kb_hat alpha, Lambda e, omega t, u_max / Q, noise_std times a
normal draw); 1e308 overflowed to inf or NaN on the first sample.  With every factor
within 1e-12..1e12 such products stay far inside double precision (1.8e308); the shipped
values lie within 1e-7..1e6."""

MIN_POSITIVE = 1e-12
"""Smallest value of a parameter that must be > 0 in :data:`MAGNITUDE_BOUNDED`: the laws
divide by them (1/Q_g, 1/r, 1/omega); Q_g = 1e-320 made 1/Q_g = inf."""

MAGNITUDE_BOUNDED = frozenset({"FatParams", "ReferenceParams", "MeasurementParams"})
"""Parameter classes whose numbers :func:`magnitude_violation` bounds (the plant's physical
parameters have rules of their own: the substep limit, I + m lc^2, the model's coefficients)."""

FIELD_MAX: dict[str, int | float] = {"FatParams.beta": MAX_BETA}
"""Upper limits on parameter fields (``<dataclass>.<field>``), applied by
:func:`fjedr.core.params.from_mapping` with the other validation rules."""

MAX_PARAM_FILE_BYTES = 4 * 2**20
"""Size of a TOML parameter file (the shipped ones are < 10 kB); refuses ``/dev/zero``
and other endless or huge files before they are read."""

MAX_SSD_BYTES = 16 * 2**20
"""Size of a SystemStructure.ssd (shipped ones: 10-20 kB)."""

MAX_ARCHIVE_MEMBERS = 10_000
"""Members of one .fmu or .ssp archive (a built FMU has about 60, an SSP 3)."""

MAX_UNPACKED_BYTES = 512 * 2**20
"""Total unpacked size of one .fmu or .ssp archive (a built fjedr FMU is about 1 MB,
unpacked 3 MB); refuses zip bombs (a 4 MB .ssp that unpacks to 2 GB)."""


class LimitError(ParamError):
    """A request beyond one of the limits of this module."""


def check_at_most(what: str, key: str, value: Any, limit: int | float, reason: str) -> None:
    """Raise :class:`LimitError` if ``value`` > ``limit``.

    ``what`` is the file or the input (``"--ts"``, a path), ``key`` the quantity.
    """
    if value > limit:
        raise LimitError(what, key, value, f"exceeds the limit of {limit} ({reason})")


def magnitude_violation(x: float, rule: str) -> str | None:
    """None if the finite number ``x`` is within :data:`MAX_MAGNITUDE` (and, for ``rule = "positive"``,
    at least :data:`MIN_POSITIVE`), else the rule it breaks."""
    if abs(x) > MAX_MAGNITUDE:
        return (f"must be at most {MAX_MAGNITUDE:g} in magnitude (larger values overflow the products of the "
                "control law in double precision; fjedr.core.limits.MAX_MAGNITUDE)")
    if rule == "positive" and x < MIN_POSITIVE:
        return (f"must be >= {MIN_POSITIVE:g} (its reciprocal enters the control law and must stay finite; "
                "fjedr.core.limits.MIN_POSITIVE)")
    return None
