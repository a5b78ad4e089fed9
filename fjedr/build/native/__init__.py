"""The FAT controller step in C (``fat.c``, ``fat.h``), called from Python through ctypes.

:class:`NativeFatController` has the interface of :class:`fjedr.core.controller.FatController`
(``step``, ``diagnostics``, ``reset``, ``get_state`` / ``set_state`` with the same state
format) and computes the same numbers to rounding: :class:`FatController` stays the
reference implementation, this one is the fast option (about 50-100x less time per step).

The shared library is looked for, in order, at ``$FJEDR_NATIVE_LIB``, next to this module
(``libfjedr_fat.so`` / ``.dll`` / ``.dylib``: what an FMU bundles), and in the build cache
(``$FJEDR_NATIVE_CACHE``, default ``build/native/`` of a source checkout, else
``~/.cache/fjedr/native``), where it is compiled on first use with the host C compiler
(:mod:`fjedr.build.native.toolchain`).  The cached file name carries a hash of the C sources, so
a changed source is recompiled.
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from ...errors import RunError
from .toolchain import CFLAGS, compile_shared, library_suffix, zig_available

from ...core.controller import OBSERVER_KEYS

__all__ = ["NativeFatController", "load_library", "library_path", "fat_params", "params_struct", "bundle",
           "source_files", "files_hash", "sources_hash", "SharedLibrary", "address", "unpack_diagnostics", "state_size", "diag_size", "DIAG_KEYS", "LAST_KEYS", "SOURCE_DIR", "C_SOURCES", "NativeError"]

SOURCE_DIR = Path(__file__).resolve().parent
C_SOURCES = ("fat.c", "fat.h")
"""The controller library's C files (all in :data:`SOURCE_DIR`)."""
FAT_NMAX = 6
FAT_BETA_MAX = 16
FAT_IO_BAD = 100
INPUT_NAMES = ("t", "theta", "theta_m", "dtheta", "theta_d", "dtheta_d", "ddtheta_d")
"""Argument names of fat_step(), in the order of its ``bad_input`` index."""
DIAG_KEYS = (("u", "vec"), ("e", "vec"), ("S", "vec"), ("e_theta", "vec"), ("theta_md", "vec"),
             ("dtheta_md", "vec"), ("theta_d", "vec"), ("dtheta", "vec"), ("u_unsat", "vec"),
             ("eta_hat", "vec"), ("eta_obs", "vec"), ("g_hat", "vec"), ("D_hat", "mat"), ("C_hat", "mat"), ("norm_W_D", "scalar"),
             ("norm_W_C", "scalar"), ("norm_W_g", "scalar"), ("norm_W_eta", "scalar"))
"""Keys of :meth:`FatController.diagnostics` in the order fat_diagnostics() writes them."""
LAST_KEYS = tuple(key for key, shape in DIAG_KEYS if shape == "vec" and key != "eta_obs")
_DIAG_SIZES = {"vec": lambda n: n, "mat": lambda n: n * n, "scalar": lambda n: 1}


def diag_size(n: int) -> int:
    """FAT_NDIAG(n) of fat.h: the number of doubles fat_diagnostics() writes for n joints."""
    return sum(_DIAG_SIZES[shape](n) for _, shape in DIAG_KEYS)
"""The per-joint signals of ``fat_ctrl.last`` (the state's "last" without its matrices), in their order."""
LIB_SUFFIX = library_suffix(sys.platform)
_VELOCITY = {"measured": 1, "estimated": 2}
_REF_KIND = {"sinusoid": 1, "quintic": 2, "external": 3}
_REGRESSOR = {"measured": 1, "desired": 2}


class NativeError(RunError, RuntimeError):
    """The C library cannot be built or loaded."""


_V = ctypes.c_double * FAT_NMAX


class fat_params(ctypes.Structure):
    """ctypes mirror of ``fat_params`` in fat.h (checked against ``fat_params_size()`` at load)."""

    _fields_ = [("n", ctypes.c_int), ("beta", ctypes.c_int), ("ts", ctypes.c_double)] + \
        [(k, _V) for k in ("r", "u_max", "K_D", "Kb_hat", "alpha", "Lambda", "Q_D", "Q_C", "Q_g", "Q_eta",
                           "sigma_D", "sigma_C", "sigma_g", "sigma_eta")] + \
        [("omega", ctypes.c_double), ("velocity", ctypes.c_int), ("tau_v", ctypes.c_double),
         ("tau_md", ctypes.c_double)] + \
        [(k, _V) for k in ("D_hat0", "C_hat0", "g_hat0", "eta_hat0")] + \
        [("ref_kind", ctypes.c_int)] + \
        [(k, _V) for k in ("ref_offset", "ref_amplitude", "ref_frequency", "ref_q0", "ref_q1")] + \
        [("ref_t0", ctypes.c_double), ("ref_t1", ctypes.c_double), ("regressor", ctypes.c_int),
         ("hold_saturated", ctypes.c_int), ("tau_eta", ctypes.c_double), ("tau_m", ctypes.c_double),
         ("Tm_hat", _V), ("tau_lead", ctypes.c_double), ("Q_g_order_power", ctypes.c_double)]


def files_hash(paths) -> str:
    """sha256 (hex) of the files ``paths``, each hashed with its name (what names a cached library or an FMU's sources)."""
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def sources_hash(paths) -> str:
    """The cache name's hash of a library: the compiler flags and the C files ``paths`` (16 hex digits)."""
    return hashlib.sha256((" ".join(CFLAGS) + "\0" + files_hash(paths)).encode()).hexdigest()[:16]


def cache_dir() -> Path:
    """$FJEDR_NATIVE_CACHE, else build/native/ of a source checkout, else ~/.cache/fjedr/native (or a temp dir)."""
    env = os.environ.get("FJEDR_NATIVE_CACHE")
    if env:
        return Path(env)
    checkout = SOURCE_DIR.parents[2]  # fjedr/build/native -> the checkout
    for cand in ([checkout / "build" / "native"] if (checkout / "pyproject.toml").exists() else []) + \
            [Path.home() / ".cache" / "fjedr" / "native"]:
        try:
            cand.mkdir(parents=True, exist_ok=True)
            if os.access(cand, os.W_OK):
                return cand
        except OSError:
            pass
    return Path(tempfile.gettempdir()) / f"fjedr_native_{os.getuid() if hasattr(os, 'getuid') else 0}"


def library_path(build: bool = True, target: str | None = None) -> Path:
    """Path of the shared library to load (compiled into the cache if needed and ``build``).

    ``target``: a zig target triple (e.g. ``x86_64-windows-gnu``) for a cross-compiled copy
    in the cache (what FMU builds bundle; cached, so every build bundles the same bytes).
    """
    suffix = LIB_SUFFIX
    if target is None:
        env = os.environ.get("FJEDR_NATIVE_LIB")
        if env:
            return Path(env)
        bundled = SOURCE_DIR / f"libfjedr_fat{LIB_SUFFIX}"
        if bundled.exists():
            return bundled
    else:
        suffix = library_suffix(target)
    tag = "" if target is None else f"-{target}"
    path = cache_dir() / f"libfjedr_fat-{sources_hash(SOURCE_DIR / f for f in C_SOURCES)}{tag}{suffix}"
    if not path.exists() and build:
        compile_shared([SOURCE_DIR / "fat.c"], path, target=target, include=[SOURCE_DIR])
    return path


class SharedLibrary:
    """A C library of this package: loaded on the first call (once, thread-safe), its prototypes set by ``declare``.

    ``path()`` gives the file (compiled into the cache if needed); ``declare(lib)`` sets the argument and
    result types and raises :class:`NativeError` if the library's layouts are not the ones Python expects.
    """

    def __init__(self, what: str, path, declare):
        self.what, self._path, self._declare = what, path, declare
        self._lib = None
        self._lock = threading.Lock()

    def __call__(self) -> ctypes.CDLL:
        """The loaded library; raises :class:`NativeError` if it cannot be built or loaded."""
        with self._lock:
            if self._lib is None:
                try:
                    lib = ctypes.CDLL(str(self._path()))
                except Exception as exc:  # noqa: BLE001 - compiler missing, wrong platform, ...
                    raise NativeError(f"cannot load the native {self.what} library: {exc}") from exc
                self._declare(lib)
                self._lib = lib
            return self._lib


def _declare_fat(lib: ctypes.CDLL) -> None:
    """Prototypes of fat.c; the state and parameter layouts checked against Python's."""
    vp, d, ip = ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(ctypes.c_int)
    lib.fat_params_size.restype = lib.fat_ctrl_size.restype = ctypes.c_size_t
    lib.fat_state_size.restype = ctypes.c_size_t
    lib.fat_state_size.argtypes = [ctypes.c_int, ctypes.c_int]
    lib.fat_check.argtypes = [vp, ctypes.c_char_p, ctypes.c_size_t]
    lib.fat_init.argtypes = [vp, vp]
    lib.fat_init.restype = None
    lib.fat_reset.argtypes = [vp]
    lib.fat_reset.restype = None
    lib.fat_step.argtypes = [vp, d, vp, vp, vp, vp, vp, vp, vp, ip]
    lib.fat_step_io.argtypes = [vp, d, vp, vp, vp]
    lib.fat_diagnostics.argtypes = [vp, vp]
    lib.fat_diagnostics.restype = None
    lib.fat_get_state.argtypes = [vp, vp]
    lib.fat_get_state.restype = None
    lib.fat_set_state.argtypes = [vp, vp, ctypes.c_size_t]
    if lib.fat_state_size(2, 3) != state_size(2, 3):
        raise NativeError(f"fat state layout mismatch: C {lib.fat_state_size(2, 3)} doubles for n = 2, "
                          f"beta = 3, Python {state_size(2, 3)} (stale library {library_path()})")
    if lib.fat_params_size() != ctypes.sizeof(fat_params):
        raise NativeError(f"fat_params layout mismatch: C {lib.fat_params_size()} bytes, "
                          f"Python {ctypes.sizeof(fat_params)} (stale library {library_path()})")


load_library = SharedLibrary("FAT", library_path, _declare_fat)
"""The loaded C library (built on first use): ``load_library()``; raises :class:`NativeError` if that fails."""


def state_size(n: int, beta: int) -> int:
    """Number of doubles of fat_get_state() (fat_state_size): header, W, memories, last, observer."""
    return 5 + n * (2 * n + 2) * beta + 4 * n + len(LAST_KEYS) * n + 2 * n * n + len(OBSERVER_KEYS) * n


def params_struct(params, n: int, ts: float) -> fat_params:
    """The fat_params of validated :class:`fjedr.core.fat_params.FatParams` for ``n`` joints."""
    p = fat_params()
    p.n, p.beta, p.ts = int(n), int(params.beta), float(ts)

    def vec(x):  # Python floats: a ctypes array fills from them several times faster than from numpy's
        v = [float(e) for e in (x if isinstance(x, (tuple, list)) else np.ravel(x))]
        if len(v) not in (1, n):
            raise ValueError(f"{len(v)} values for {n} joints")
        return _V(*(v * n if len(v) == 1 else v))

    for key in ("r", "u_max", "K_D", "Kb_hat", "alpha", "Lambda", "Q_D", "Q_C", "Q_g", "Q_eta", "sigma_D",
                "sigma_C", "sigma_g", "sigma_eta", "D_hat0", "C_hat0", "g_hat0", "eta_hat0", "Tm_hat"):
        setattr(p, key, vec(getattr(params, key)))
    for key in ("omega", "tau_v", "tau_md", "tau_eta", "tau_m", "tau_lead", "Q_g_order_power"):
        setattr(p, key, float(getattr(params, key)))
    p.velocity = _VELOCITY[params.velocity]
    ref = params.reference
    p.ref_kind = _REF_KIND[ref.kind]
    for key in ("offset", "amplitude", "frequency", "q0", "q1"):
        setattr(p, f"ref_{key}", vec(getattr(ref, key)))
    p.ref_t0, p.ref_t1 = float(ref.t0), float(ref.t1)
    p.regressor = _REGRESSOR[params.regressor]
    p.hold_saturated = int(bool(params.hold_saturated))
    return p


def address(a: np.ndarray) -> int:
    """The address of the data of the contiguous array ``a`` (a pointer argument of the C functions)."""
    return a.ctypes.data


class NativeFatController:
    """The C FAT controller with the interface of :class:`fjedr.core.controller.FatController`.

    Parameters
    ----------
    params : FatParams
        Validated parameters (:func:`fjedr.core.fat_params.load_controller`).
    n : int
        Number of joints (1..6 in the default build).
    ts : float
        Sample time in s.

    Raises
    ------
    ValueError
        If n, ts or the parameters are invalid (the C library's ``fat_check`` message).
    NativeError
        If the C library cannot be built or loaded.
    """

    def __init__(self, params, n: int, ts: float):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= FAT_NMAX:
            raise ValueError(f"n must be an integer in 1..{FAT_NMAX} for the native controller, got {n!r}")
        if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
            raise ValueError(f"ts must be a finite number > 0 (s), got {ts!r}")
        params.validate(n=n)
        if not 1 <= int(params.beta) <= FAT_BETA_MAX:
            raise ValueError(f"beta must be in 1..{FAT_BETA_MAX} for the native controller, got {params.beta!r}")
        self.params, self.n, self.ts = params, int(n), float(ts)
        self._lib = lib = load_library()
        self._p = params_struct(params, self.n, self.ts)
        msg = ctypes.create_string_buffer(512)
        if lib.fat_check(ctypes.byref(self._p), msg, len(msg)) != 0:
            raise ValueError(f"native controller: {msg.value.decode()}")
        self._mem = ctypes.create_string_buffer(lib.fat_ctrl_size())
        self._c = ctypes.addressof(self._mem)
        lib.fat_init(self._c, ctypes.byref(self._p))
        self._in = np.zeros(6 * self.n)
        self._diag = np.zeros(diag_size(self.n))
        self._u = np.zeros(self.n)
        self._bad = ctypes.c_int(-1)
        self._in_view = None
        self._nstate = lib.fat_state_size(self.n, int(params.beta))
        self._measured = params.velocity == "measured"
        self._external = params.reference.kind == "external"
        self._version = 2 if params.tau_eta > 0.0 else 1  # FAT_STATE_VERSION: 2 with the eta observer

    def reset(self) -> None:
        """Back to the initial weights, empty differentiator memories, step counter 0."""
        self._lib.fat_reset(self._c)

    def _arg(self, x, name: str, slot: int) -> int:
        a = np.asarray(x, dtype=float).ravel()
        if a.size != self.n:
            raise ValueError(f"step: input {name!r} must have {self.n} entries, got shape {np.shape(x)}")
        self._in[slot * self.n:(slot + 1) * self.n] = a
        return address(self._in) + 8 * slot * self.n

    def step(self, t, theta, theta_m, dtheta=None, theta_d=None, dtheta_d=None, ddtheta_d=None) -> np.ndarray:
        """One sample, as :meth:`fjedr.core.controller.FatController.step` (same arguments, result, errors)."""
        if theta_d is None and self._external:
            raise ValueError("step: reference kind is 'external' but no theta_d was given")
        if self._measured and dtheta is None:
            raise ValueError("step: velocity = 'measured' needs the input 'dtheta'")
        args = [self._arg(theta, "theta", 0), self._arg(theta_m, "theta_m", 1),
                None if dtheta is None else self._arg(dtheta, "dtheta", 2),
                None if theta_d is None else self._arg(theta_d, "theta_d", 3),
                None if theta_d is None or dtheta_d is None else self._arg(dtheta_d, "dtheta_d", 4),
                None if theta_d is None or ddtheta_d is None else self._arg(ddtheta_d, "ddtheta_d", 5)]
        rc = self._lib.fat_step(self._c, float(t), *args, address(self._u), ctypes.byref(self._bad))
        if rc != 0:
            self._raise(rc, dict(t=t, theta=theta, theta_m=theta_m, dtheta=dtheta, theta_d=theta_d,
                                 dtheta_d=dtheta_d, ddtheta_d=ddtheta_d))
        return self._u.copy()

    def io_call(self, inputs: np.ndarray, outputs: np.ndarray):
        """(fat_step_io, controller, inputs, outputs, bad_input) for a caller's own loop (the pythonfmu FMU).

        ``inputs``: float64 buffer [theta, theta_m, dtheta, theta_d, dtheta_d, ddtheta_d] (6n);
        ``outputs``: float64 buffer of the FAT_NDIAG(n) diagnostics (u first).  The caller keeps
        both alive; ``fn(c, t, inputs, outputs, bad) != 0`` means an error: :meth:`raise_error`.
        """
        if inputs.dtype != np.float64 or inputs.size != 6 * self.n or not inputs.flags.c_contiguous:
            raise ValueError(f"inputs must be a contiguous float64 buffer of {6 * self.n}")
        if outputs.dtype != np.float64 or outputs.size != self._diag.size or not outputs.flags.c_contiguous:
            raise ValueError(f"outputs must be a contiguous float64 buffer of {self._diag.size}")
        self._in_view = inputs
        return self._lib.fat_step_io, self._c, address(inputs), address(outputs), ctypes.byref(self._bad)

    def raise_error(self):
        """Raise the ValueError of the last failed step (after an io_call step returned non-zero)."""
        which = self._bad.value
        if which >= FAT_IO_BAD:
            j = which - FAT_IO_BAD
            raise ValueError(f"step: input {INPUT_NAMES[1 + j // self.n]}[{j % self.n + 1}] is not finite: "
                             f"{float(self._in_view[j]) if self._in_view is not None else 'nan'!r}")
        self._raise(1 if 0 <= which < len(INPUT_NAMES) else 2, {})

    def _raise(self, rc: int, values: dict):
        if rc == 1 and 0 <= self._bad.value < len(INPUT_NAMES):
            name = INPUT_NAMES[self._bad.value]
            val = values.get(name)
            shown = np.asarray(val).tolist() if val is not None else "built-in reference"
            raise ValueError(f"step: input {name!r} is not finite: {shown!r}")
        raise ValueError("step: the command u is not finite although every input is (numeric overflow; "
                         "check gains and inputs)")

    def diagnostics(self) -> dict:
        """As :meth:`fjedr.core.controller.FatController.diagnostics` (same keys, shapes and values)."""
        self._lib.fat_diagnostics(self._c, address(self._diag))
        return unpack_diagnostics(self._diag, self.n)

    def get_state(self) -> dict:
        """The state in the format of :meth:`fjedr.core.controller.FatController.get_state` (interchangeable)."""
        buf = np.zeros(self._nstate)
        self._lib.fat_get_state(self._c, address(buf))
        n, beta = self.n, int(self.params.beta)
        m = 5
        W = buf[m:m + n * (2 * n + 2) * beta].reshape(n, 2 * n + 2, beta)
        m += W.size
        vecs, last = {}, {}
        for key in ("theta_prev", "dtheta_est", "theta_md_prev", "dtheta_md"):
            vecs[key] = buf[m:m + n].tolist()
            m += n
        for key in LAST_KEYS:
            last[key] = buf[m:m + n].tolist()
            m += n
        for key in ("D_hat", "C_hat"):
            last[key] = buf[m:m + n * n].reshape(n, n).tolist()
            m += n * n
        state = {"kind": "fjedr.FatController", "version": self._version, "n": n, "beta": beta, "ts": self.ts,
                 "k": int(buf[4]), "W": W.tolist(), **vecs, "last": last}
        if self._version == 2:
            state["observer"] = {key: buf[m + i * n:m + (i + 1) * n].tolist() for i, key in enumerate(OBSERVER_KEYS)}
        return state

    def set_state(self, state: dict) -> None:
        """Restore a state of :meth:`get_state` or of FatController.get_state (continuation matches)."""
        n, beta = self.n, int(self.params.beta)
        try:
            version = self._version
            if state.get("kind") != "fjedr.FatController" or state.get("version") != version:
                raise ValueError(f"not a FatController state (version {version}"
                                 f"{', with eta observer memories' if version == 2 else ''})")
            if state["n"] != n or state["beta"] != beta or float(state["ts"]) != self.ts:
                raise ValueError(f"state is for n={state['n']}, beta={state['beta']}, ts={state['ts']}; "
                                 f"controller has n={n}, beta={beta}, ts={self.ts}")
            W = np.array(state["W"], dtype=float)
            if W.shape != (n, 2 * n + 2, beta):
                raise ValueError(f"W has shape {W.shape}, expected {(n, 2 * n + 2, beta)}")
            parts = [np.array([version, n, beta, self.ts, int(state["k"])], float), W.ravel()]
            parts += [np.array(state[k], float).reshape(n) for k in ("theta_prev", "dtheta_est", "theta_md_prev",
                                                                     "dtheta_md")]
            last = state["last"]
            parts += [np.array(last[k], float).reshape(n) for k in LAST_KEYS]
            parts += [np.array(last[k], float).reshape(n * n) for k in ("D_hat", "C_hat")]
            parts += [np.array(state["observer"][k], float).reshape(n) if version == 2 else np.zeros(n)
                      for k in OBSERVER_KEYS]
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"invalid FatController state: {exc!r}") from None
        buf = np.concatenate(parts)
        if self._lib.fat_set_state(self._c, address(buf), buf.size) != 0:
            raise ValueError("invalid FatController state (rejected by fat_set_state)")


def unpack_diagnostics(out: np.ndarray, n: int) -> dict:
    """The dict of :meth:`FatController.diagnostics` from a fat_diagnostics() buffer."""
    sizes = {"vec": n, "mat": n * n, "scalar": 1}
    d, m = {}, 0
    for key, shape in DIAG_KEYS:
        part = out[m:m + sizes[shape]]
        d[key] = np.float64(part[0]) if shape == "scalar" else part.reshape((n, n) if shape == "mat" else (n,)).copy()
        m += sizes[shape]
    return d


def bundle(dest) -> Path:
    """Copy this package into ``dest`` (a ``fjedr/build/native`` folder of an FMU's resources) with prebuilt libraries.

    The library for this machine is compiled with the host compiler; with ``ziglang``
    installed a Windows x86_64 DLL is added (pythonfmu FMUs carry a win64 binary too).
    The FMU's copy then loads the bundled library without a compiler.
    """
    import shutil

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    for p in source_files():
        shutil.copy2(p, dest / p.name)
    shutil.copy2(library_path(), dest / f"libfjedr_fat{LIB_SUFFIX}")
    if zig_available() and LIB_SUFFIX != ".dll":
        shutil.copy2(library_path(target="x86_64-windows-gnu"), dest / "libfjedr_fat.dll")
    return dest


def source_files() -> list[Path]:
    """The files of this package that an FMU build bundles (and hashes)."""
    return sorted(p for p in SOURCE_DIR.iterdir() if p.suffix in (".py", ".c", ".h"))
