"""The native loop engine: :func:`fjedr.sim.simulate` with the C controller and the C plant in one call.

``loop.c`` runs the whole sampled loop (measure, FAT step, ETDRK4 interval) for every sample
and fills row buffers; :func:`simulate_native` turns them into the same :class:`~fjedr.sim.Result`
(columns, summary) as the in-process loop, through :func:`fjedr.sim.assemble_result`.  The plant
integrates with the stage matrices of :class:`fjedr.integrate.Integrator` (handed over once per
run), so the rows agree with the in-process loop to the rounding of the matrix-vector products
and of the rigid-body terms (tests/test_native_engine.py: <= 1e-12 rad on theta and 1e-12 V on u,
every model and preset).

Covered: FAT controllers (every :class:`~fjedr.controller.FatParams` option the C step has, with a
built-in reference) on the closed-form plants (``single_link``, ``planar_2link``) and on URDF arms
that are serial chains of revolute joints (``urdf``, tables from :mod:`fjedr.build.native.urdf`),
with every sensor and disturbance option.  Anything else (the baseline controller, a URDF tree or
prismatic joint, an external reference) raises :class:`~fjedr.params.ParamError` naming what the
native engine lacks.
"""
from __future__ import annotations

import ctypes
import math
import warnings

import numpy as np

from ...core.integrate import ERROR_TOLERANCE, IntegrationAccuracyWarning
from ...core.params import ParamError
from ...core.plant import Plant
from ...core.result_schema import DIAGNOSTIC_RENAMES
from ...sim.loop import assemble_result, check_params_inputs, sample_count, summary_of
from . import DIAG_KEYS, FAT_NMAX, diag_size, load_library, params_struct
from .plant_lib import PLANT_KINDS, PLANT_NMAX, NativePlant, load_engine
from .urdf import chain_tables

__all__ = ["simulate_native", "native_summary", "native_supported", "params_supported"]

_ROWS = ("X", "MEAS", "U", "UA", "TAU", "ENERGY", "DIAG")


def native_supported(plant_params, controller) -> str | None:
    """None if the native engine runs this loop, else why not (one line)."""
    return params_supported(plant_params, getattr(controller, "params", None), type(controller).__name__)


def params_supported(plant_params, params, what: str | None = None) -> str | None:
    """:func:`native_supported` of a controller's parameters (``what``: the controller's name in the reason)."""
    if plant_params.kind not in PLANT_KINDS:
        return f"the native engine has no {plant_params.kind!r} plant"
    if plant_params.kind == "urdf":
        try:
            chain_tables(plant_params, PLANT_NMAX)
        except ParamError as exc:
            return f"the native engine has no plant for this URDF ({exc.rule})"
    if not hasattr(params, "Kb_hat") or not hasattr(params, "beta"):
        return f"the native engine runs the FAT controller only (got {what or type(params).__name__})"
    if params.reference.kind == "external":
        return "the native engine needs a built-in reference (reference.kind = 'external' has no source here)"
    if plant_params.n > FAT_NMAX:
        return f"the native controller has at most {FAT_NMAX} joints"
    return None


def simulate_native(plant_params, controller, stop_time: float = 20.0, ts: float = 0.01, x0=None,
                    velocity_measured: bool = False, delay: int = 0):
    """:func:`fjedr.sim.simulate` (same arguments, same :class:`~fjedr.sim.Result`) in C.

    The controller is run from its initial state, with its parameters (``controller.params``).

    Raises
    ------
    ParamError
        If the loop is not one the native engine runs (:func:`native_supported`), or for the
        input errors :func:`fjedr.sim.simulate` refuses.
    RunawayError
        As :func:`fjedr.sim.simulate`, at the same sample and with the same message.
    """
    _check_run(delay, native_supported(plant_params, controller))
    n = plant_params.n
    time, buf, plant = _run(plant_params, controller.params, stop_time, ts, x0, velocity_measured, delay, table=True)
    inertia = np.zeros((time.size, n, n))
    load_engine().plant_inertia_rows(plant.handle, buf["X"].ctypes.data, time.size, inertia.ctypes.data)
    return assemble_result(plant_params, time, buf["X"], buf["MEAS"], buf["U"], buf["UA"], buf["TAU"],
                           buf["ENERGY"], _diagnostics(buf["DIAG"], n), controller.params, ts, stop_time, inertia)


def native_summary(plant_params, fat_params, stop_time: float = 20.0, ts: float = 0.01, x0=None,
                   velocity_measured: bool = False, delay: int = 0) -> dict:
    """The summary of :func:`simulate_native` (equal to it), without the result table: for a campaign.

    ``fat_params``: the FAT controller's parameters (:class:`~fjedr.core.controller.FatParams`); the
    rows the summary needs are read from the C buffers (:func:`fjedr.sim.summary_of`).  Raises as
    :func:`simulate_native`.
    """
    _check_run(delay, params_supported(plant_params, fat_params))
    n = plant_params.n
    time, buf, _ = _run(plant_params, fat_params, stop_time, ts, x0, velocity_measured, delay, table=False)
    diags = _diagnostics(buf["DIAG"], n)
    norms = {DIAGNOSTIC_RENAMES.get(key, key): rows[:, 0] for key, (_, rows) in diags.items()
             if key.startswith("norm_W")}
    return summary_of(time, buf["X"][:, :n], diags["theta_d"][1], buf["U"], diags["u_unsat"][1], norms,
                      plant_params, ts, stop_time)


def _check_run(delay, why: str | None) -> None:
    """ValueError for a delay other than 0 or 1 sample; ParamError if the native engine does not run the loop (``why``)."""
    if delay not in (0, 1):
        raise ValueError(f"delay = {delay!r}: must be 0 or 1 sample")
    if why:
        raise ParamError("--engine", "engine", "native", why)


def _diagnostics(D: np.ndarray, n: int) -> dict:
    """The controller's diagnostics from the DIAG rows: key -> (row 0's value, the rows (rows, width))."""
    sizes = {"vec": n, "mat": n * n, "scalar": 1}
    diags, m = {}, 0
    for key, shape in DIAG_KEYS:
        w = sizes[shape]
        first = D[0, m] if shape == "scalar" else D[0, m:m + w].reshape((n, n) if shape == "mat" else (n,))
        diags[key] = (first, D[:, m:m + w])
        m += w
    return diags


def _run(plant_params, fat_params, stop_time, ts, x0, velocity_measured, delay, table: bool):
    """The loop in C: (time, row buffers by name, the :class:`NativePlant`); checks and errors as simulate_native.

    ``table``: fill every buffer of the result table (else only X, U, UA and DIAG, what a summary needs).
    """
    steps = sample_count(stop_time, ts)
    check_params_inputs(fat_params, velocity_measured)
    n = plant_params.n
    lib = load_engine()
    load_library()  # the controller library's checks of the fat_params layout
    plant = NativePlant(plant_params)
    plant.use_plan(ts)
    fp = params_struct(fat_params, n, ts)
    msg = ctypes.create_string_buffer(512)
    if lib.fat_check(ctypes.byref(fp), msg, len(msg)) != 0:
        raise ValueError(f"native controller: {msg.value.decode()}")
    cmem = ctypes.create_string_buffer(lib.fat_ctrl_size())
    lib.fat_init(ctypes.addressof(cmem), ctypes.byref(fp))
    x = np.zeros(5 * n) if x0 is None else np.array(x0, float).ravel()
    if x.size != 5 * n:
        raise ValueError(f"x0 must have {5 * n} entries, got {x.size}")
    rows = steps + 1
    buf = {"X": np.zeros((rows, 5 * n)), "U": np.zeros((rows, n)), "UA": np.zeros((rows, n)),
           "DIAG": np.zeros((rows, diag_size(n)))}
    if table:
        buf.update(MEAS=np.zeros((rows, 2, n)), TAU=np.zeros((rows, n)), ENERGY=np.zeros(rows))
    where, detail = ctypes.c_longlong(), ctypes.c_int()
    rc = lib.loop_run(plant.handle, ctypes.addressof(cmem), steps, float(ts), x.ctypes.data, int(delay),
                      int(bool(velocity_measured)), *(buf[k].ctypes.data if k in buf else None for k in _ROWS),
                      ctypes.byref(where), ctypes.byref(detail))
    time = np.arange(rows) * ts
    if rc == 3:  # runaway: the Python plant's check names the sample, the entry and the state
        k = int(where.value)
        Plant(plant_params).check_state(time[k] if k < rows else k * ts, buf["X"][min(k, rows - 1)] if k else x)
        raise AssertionError("native engine: runaway reported but the state is within the bound")  # not reached
    if rc == 1:
        raise ValueError(f"native engine: the controller step failed at t = {float(time[where.value])!r} s "
                         f"(fat_step returned {detail.value})")
    if rc == 2:
        raise ValueError(f"native engine: the plant step failed at t = {float(time[where.value - 1])!r} s "
                         f"(plant_step returned {detail.value})")
    if rc != 0:
        raise ValueError(f"native engine: loop_run returned {rc}")
    info = plant.info()
    if info["intervals_over_tolerance"]:
        warnings.warn(IntegrationAccuracyWarning(
            f"{plant_params.name}: the integrator's error estimate exceeded the tolerance {ERROR_TOLERANCE:g} rad in "
            f"{info['intervals_over_tolerance']} interval(s) of {ts:.6g} s (largest {info['error_estimate_max']:.3g} "
            "rad in theta): the voltage or state is so large that the rigid-body nonlinearity changes within a "
            "substep; use a smaller substep_per_period"), stacklevel=3)
    if not math.isfinite(float(np.sum(buf["U"][:, n - 1]))):
        raise ValueError("native engine: non-finite command")  # fat_step refuses those: not reached
    return time, buf, plant
