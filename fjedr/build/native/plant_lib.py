"""The FJEDR plant in C (``plant.c``, ``plant.h``) called from Python through ctypes.

:class:`NativePlant` holds one ``plant_model`` built from validated
:class:`fjedr.params.PlantParams` (``single_link``, ``planar_2link``, and ``urdf`` serial revolute
chains from the tables of :mod:`fjedr.build.native.urdf`) and offers the operations of :class:`fjedr.plant.Plant` + :class:`fjedr.integrate.Integrator`
that a loop needs: :meth:`step` (one ETDRK4 interval), :meth:`disturbance` (phi(t)),
:meth:`measure` (sensor model of sample k), :meth:`spring_torque`, :meth:`energy`.  It agrees
with the Python plant to rounding (tests/test_native_plant.py); the Python plant stays the
reference implementation.

Random numbers: the C code reproduces numpy's streams (SeedSequence, PCG64, 53-bit
uniform doubles: bit for bit; the 256-layer ziggurat of ``standard_normal``: its tables are
computed at initialisation, so a normal variate agrees with numpy's to a few units in the last
place, not bit for bit).  See ``plant.h``.

The shared library ``libfjedr_engine`` (``plant.c``, ``loop.c`` and the controller's ``fat.c``)
is compiled into the same cache as the controller's library (:func:`fjedr.native.library_path`),
under a hash of its sources.
"""
from __future__ import annotations

import ctypes
import dataclasses
from pathlib import Path

import numpy as np

from ...core.integrate import SUBSTEP_PER_PERIOD, Integrator
from ...core.params import ParamError
from ...core.plant import Plant
from . import SOURCE_DIR, NativeError, SharedLibrary, address, cache_dir, sources_hash, LIB_SUFFIX
from .toolchain import compile_shared
from .urdf import CHAIN_NMAX, chain_tables

__all__ = ["NativePlant", "plant_params_struct", "load_engine", "engine_library_path", "ENGINE_SOURCES",
           "PLANT_NMAX", "PLANT_KINDS", "DISTURBANCE_KINDS"]

ENGINE_SOURCES = ("plant.c", "plant.h", "loop.c", "loop.h", "fat.c", "fat.h")
"""C files of the engine library (all in :data:`fjedr.native.SOURCE_DIR`)."""
PLANT_NMAX = CHAIN_NMAX
PLANT_KINDS = {"single_link": 1, "planar_2link": 2, "urdf": 3}
DISTURBANCE_KINDS = {"none": 1, "constant": 2, "sinusoid": 3, "step": 4, "noise": 5}
_E_TEXT = {1: "an input (u, phi or dt) is not finite", 2: "the state after the step is not finite",
           3: "invalid parameter", 4: "the interval needs more substeps than the limit"}

_V = ctypes.c_double * PLANT_NMAX


class plant_params(ctypes.Structure):
    """ctypes mirror of ``plant_params`` in plant.h (checked against ``plant_params_size()`` at load)."""

    _fields_ = [("kind", ctypes.c_int), ("n", ctypes.c_int)] + \
        [(k, ctypes.c_double) for k in ("m", "lc", "I", "m1", "m2", "l1", "lc1", "lc2", "I1", "I2", "g0")] + \
        [(k, ctypes.c_double * w * PLANT_NMAX) for k, w in (("urdf_R", 9), ("urdf_p", 3), ("urdf_axis", 3))] + \
        [("urdf_mass", _V)] + [(k, ctypes.c_double * w * PLANT_NMAX) for k, w in (("urdf_com", 3), ("urdf_I", 9))] + \
        [(k, _V) for k in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra", "u_max")] + \
        [(k, ctypes.c_double) for k in ("noise_std", "quantum", "quantum_m")] + \
        [("meas_seed", ctypes.c_longlong), ("dist_kind", ctypes.c_int)] + \
        [(k, ctypes.c_double) for k in ("dist_amplitude", "dist_frequency", "dist_t0")] + \
        [("dist_seed", ctypes.c_longlong), ("substep_per_period", ctypes.c_double)]


def _sources_present() -> list[Path]:
    return [SOURCE_DIR / f for f in ENGINE_SOURCES if (SOURCE_DIR / f).exists()]


def engine_library_path(build: bool = True) -> Path:
    """Path of ``libfjedr_engine-<hash>`` in the native build cache (compiled on first use if ``build``)."""
    path = cache_dir() / f"libfjedr_engine-{sources_hash(_sources_present())}{LIB_SUFFIX}"
    if not path.exists() and build:

        srcs = [p for p in _sources_present() if p.suffix == ".c"]
        compile_shared(srcs, path, include=[SOURCE_DIR])
    return path


def _declare_engine(lib: ctypes.CDLL) -> None:
    """Prototypes of plant.c, loop.c and the fat.c functions the loop needs; the plant parameter layout checked."""
    vp, d, ll, i = ctypes.c_void_p, ctypes.c_double, ctypes.c_longlong, ctypes.c_int
    for name in ("plant_params_size", "plant_model_size"):
        getattr(lib, name).restype = ctypes.c_size_t
    lib.plant_init.argtypes = [vp, vp, ctypes.c_char_p, ctypes.c_size_t]
    lib.plant_substeps.argtypes = [vp, d]
    lib.plant_step.argtypes = [vp, vp, d, vp, vp]
    lib.plant_disturbance.argtypes = [vp, d, vp]
    lib.plant_measure.argtypes = [vp, vp, ll, vp, vp]
    lib.plant_spring_torque.argtypes = [vp, vp, vp]
    lib.plant_energy.argtypes = [vp, vp]
    lib.plant_energy.restype = d
    lib.plant_check_state.argtypes = [vp, vp]
    lib.plant_info.argtypes = [vp, vp, vp, vp, vp, vp]
    lib.plant_set_plan.argtypes = [vp, d, i, vp, vp, vp]
    lib.plant_rng_raw.argtypes = [vp, i, vp, i]
    lib.plant_rng_normal.argtypes = [vp, vp, i, vp, i]
    lib.plant_rigid_terms.argtypes = [vp, vp, vp, vp, vp, vp]
    lib.plant_inertia_rows.argtypes = [vp, vp, ll, vp]
    lib.loop_run.argtypes = [vp, vp, ll, d, vp, i, i] + [vp] * 7 + [ctypes.POINTER(ll), ctypes.POINTER(i)]
    lib.fat_ctrl_size.restype = ctypes.c_size_t
    lib.fat_check.argtypes = [vp, ctypes.c_char_p, ctypes.c_size_t]
    lib.fat_init.argtypes = [vp, vp]
    for name in ("plant_rigid_terms", "plant_disturbance", "plant_measure", "plant_spring_torque", "plant_info",
                 "plant_rng_raw", "plant_rng_normal", "plant_inertia_rows", "fat_init"):
        getattr(lib, name).restype = None
    if lib.plant_params_size() != ctypes.sizeof(plant_params):
        raise NativeError(f"plant_params layout mismatch: C {lib.plant_params_size()} bytes, "
                          f"Python {ctypes.sizeof(plant_params)} (stale library {engine_library_path()})")


load_engine = SharedLibrary("plant", engine_library_path, _declare_engine)
"""The loaded engine library (built on first use): ``load_engine()``; raises :class:`~fjedr.native.NativeError` if that fails."""


def plant_params_struct(p, substep_per_period: float | None = None) -> plant_params:
    """The plant_params of validated :class:`fjedr.params.PlantParams`.

    A URDF arm's tables come from :func:`fjedr.build.native.urdf.chain_tables` (Pinocchio's model of the
    file); it raises :class:`~fjedr.params.ParamError` for a file that is not a serial revolute chain.
    """
    if p.kind not in PLANT_KINDS:
        raise ParamError(p.source or p.name, "rigid.kind", p.kind, "the native plant implements "
                         f"{', '.join(PLANT_KINDS)} only")
    s = plant_params()
    s.kind, s.n = PLANT_KINDS[p.kind], int(p.n)
    if p.kind == "urdf":
        s.g0 = float(p.rigid.g0)
        tables = chain_tables(p, PLANT_NMAX)
        if tables.n != p.n:
            raise ParamError(p.source or p.name, "n", p.n, f"the URDF chain {p.rigid.urdf} has {tables.n} joints")
        set_chain_tables(s, tables)
    else:
        for f in dataclasses.fields(p.rigid):
            setattr(s, f.name, float(getattr(p.rigid, f.name)))
    for key in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra", "u_max"):
        setattr(s, key, _V(*np.asarray(getattr(p.joint, key), float)))
    m, d = p.measurement, p.disturbance
    s.noise_std, s.quantum, s.quantum_m, s.meas_seed = float(m.noise_std), float(m.quantum), float(m.quantum_m), \
        int(m.seed)
    s.dist_kind = DISTURBANCE_KINDS[d.kind]
    s.dist_amplitude, s.dist_frequency, s.dist_t0, s.dist_seed = float(d.amplitude), float(d.frequency), \
        float(d.t0), int(d.seed)
    s.substep_per_period = float(SUBSTEP_PER_PERIOD if substep_per_period is None else substep_per_period)
    return s


def set_chain_tables(s: plant_params, t) -> None:
    """Fill the ``urdf_*`` fields of ``s`` from :class:`~fjedr.build.native.urdf.ChainTables`."""
    for i in range(t.n):
        s.urdf_R[i][:] = t.R[i].ravel().tolist()
        s.urdf_p[i][:] = t.p[i].tolist()
        s.urdf_axis[i][:] = t.axis[i].tolist()
        s.urdf_mass[i] = float(t.mass[i])
        s.urdf_com[i][:] = t.com[i].tolist()
        s.urdf_I[i][:] = t.inertia[i].ravel().tolist()


class NativePlant:
    """The C plant of a :class:`fjedr.params.PlantParams`.

    Parameters
    ----------
    params : PlantParams
        Validated plant parameters (``single_link``, ``planar_2link`` or a ``urdf`` serial revolute chain).
    substep_per_period : float, optional
        Substep as a fraction of the shortest flexible period (default
        :data:`fjedr.integrate.SUBSTEP_PER_PERIOD`).

    Raises
    ------
    ParamError
        For a URDF file that is not a serial revolute chain, or parameters the C code rejects (its
        message names the key).
    NativeError
        If the C library cannot be built or loaded.
    """

    def __init__(self, params, substep_per_period: float | None = None, python_plan: bool = True):
        self.params, self.n = params, int(params.n)
        self._lib = lib = load_engine()
        self._p = plant_params_struct(params, substep_per_period)
        self._mem = ctypes.create_string_buffer(lib.plant_model_size())
        self._m = ctypes.addressof(self._mem)
        msg = ctypes.create_string_buffer(512)
        if lib.plant_init(self._m, ctypes.byref(self._p), msg, len(msg)) != 0:
            key, _, rest = msg.value.decode().partition(" = ")
            value, _, rule = rest.partition(": ")
            try:
                shown = float(value)
            except ValueError:
                shown = value
            raise ParamError(params.source or params.name, key, shown, rule)
        n = self.n
        self._x = np.zeros(5 * n)
        self._u, self._phi = np.zeros(n), np.zeros(n)
        self._a, self._b = np.zeros(n), np.zeros(n)
        self._integrator = None
        if python_plan:
            kw = {} if substep_per_period is None else {"substep_per_period": substep_per_period}
            self._integrator = Integrator(Plant(params), **kw)

    def use_plan(self, dt: float) -> None:
        """Give the C plant the stage matrices of :class:`fjedr.integrate.Integrator` for intervals of ``dt`` s.

        They are then the Python plant's own numbers (scipy's matrix exponential): the C steps
        agree with the Python ones to the rounding of the matrix-vector products.  Without it
        (``python_plan=False``) the C code computes its own plan, which differs from scipy's by
        the rounding of the exponential (see docs/native.md).
        """
        if self._integrator is None:
            return
        m, stages, Y_new, Y_err = self._integrator.plan(float(dt))
        G = np.ascontiguousarray(np.concatenate([np.asarray(g, float).ravel() for g in stages]))
        Yn, Ye = np.ascontiguousarray(Y_new, float), np.ascontiguousarray(Y_err, float)
        rc = self._lib.plant_set_plan(self._m, float(dt), int(m), address(G), address(Yn), address(Ye))
        if rc != 0:
            raise ValueError(f"native plant: the plan for dt = {dt!r} s was refused")
        self._plan_dt = float(dt)

    @property
    def handle(self) -> int:
        """Address of the C ``plant_model`` (valid while this object lives)."""
        return self._m

    def info(self) -> dict:
        """``A`` (5n x 5n), ``omega_max`` (rad/s), ``h_max`` (s), ``error_estimate_max`` (rad),
        ``intervals_over_tolerance`` of the C integrator."""
        nx = 5 * self.n
        A = np.zeros((nx, nx))
        w, h, e = ctypes.c_double(), ctypes.c_double(), ctypes.c_double()
        k = ctypes.c_longlong()
        self._lib.plant_info(self._m, address(A), ctypes.byref(w), ctypes.byref(h), ctypes.byref(e), ctypes.byref(k))
        return {"A": A, "omega_max": w.value, "h_max": h.value, "error_estimate_max": e.value,
                "intervals_over_tolerance": k.value}

    def substeps(self, dt: float) -> int:
        """Substeps of an interval of ``dt`` s (0: not finite or beyond the limit)."""
        return int(self._lib.plant_substeps(self._m, float(dt)))

    def step(self, x, dt: float, u, phi=0.0) -> np.ndarray:
        """State after ``dt`` s from ``x`` with ``u`` (V, saturated, eq. 4) and ``phi`` (V) held."""
        self._x[:] = x
        self._u[:] = u
        self._phi[:] = phi
        if self._integrator is not None and dt != getattr(self, "_plan_dt", None) and dt > 0 and \
                self.substeps(dt) > 0:
            self.use_plan(dt)
        rc = self._lib.plant_step(self._m, address(self._x), float(dt), address(self._u), address(self._phi))
        if rc != 0:
            raise ValueError(f"native plant step (dt = {dt!r} s, u = {self._u.tolist()!r}): {_E_TEXT.get(rc, rc)}")
        return self._x.copy()

    def rigid_terms(self, theta, dtheta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """D(theta), C(theta, dtheta), g(theta) of eq. (1) from the C code (as :mod:`fjedr.core.rigid`)."""
        n = self.n
        th, dth = np.ascontiguousarray(theta, float), np.ascontiguousarray(dtheta, float)
        D, C, g = np.zeros((n, n)), np.zeros((n, n)), np.zeros(n)
        self._lib.plant_rigid_terms(self._m, address(th), address(dth), address(D), address(C), address(g))
        return D, C, g

    def disturbance(self, t: float) -> np.ndarray:
        """phi(t) of the model's disturbance table (V, n entries)."""
        self._lib.plant_disturbance(self._m, float(t), address(self._phi))
        return self._phi.copy()

    def measure(self, x, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Measured (theta, theta_m) of the state ``x`` at sample ``k`` (fjedr.plant.measure)."""
        self._x[:] = x
        self._lib.plant_measure(self._m, address(self._x), int(k), address(self._a), address(self._b))
        return self._a.copy(), self._b.copy()

    def spring_torque(self, x) -> np.ndarray:
        """K (r theta_m - theta), N*m on the link side."""
        self._x[:] = x
        self._lib.plant_spring_torque(self._m, address(self._x), address(self._a))
        return self._a.copy()

    def energy(self, x) -> float:
        """Stored energy (J), as :meth:`fjedr.plant.Plant.energy`."""
        self._x[:] = x
        return float(self._lib.plant_energy(self._m, address(self._x)))

    def normal(self, entropy, count: int) -> np.ndarray:
        """``count`` variates of numpy's ``default_rng(entropy).standard_normal`` from the C generator."""
        ent = np.asarray(entropy, dtype=np.int64).ravel()
        out = np.zeros(int(count))
        self._lib.plant_rng_normal(self._m, address(ent), ent.size, address(out), int(count))
        return out


def rng_raw(entropy, count: int) -> np.ndarray:
    """The first ``count`` raw 64-bit outputs of numpy's ``default_rng(entropy)`` from the C generator."""
    lib = load_engine()
    ent = np.asarray(entropy, dtype=np.int64).ravel()
    out = np.zeros(int(count), dtype=np.uint64)
    lib.plant_rng_raw(address(ent), ent.size, address(out), int(count))
    return out
