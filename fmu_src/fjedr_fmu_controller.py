"""Thin FMU wrapper of :class:`fjedr.core.controller.FatController` (one FMU per DOF count n).

Timing contract (see docs/fmu.md, "Timing")
-------------------------------------------
The controller is a sampled-data block with sample time ``Ts``.  ``do_step(t, dt)``
runs the controller at every sample instant t_k = k*Ts in [t, t + dt) with the
inputs set before the call (k from the step count, so t_k is exactly ``k*Ts``),
and sets the outputs to the result of the last sample.  With dt = Ts, as
intended, that is one sample: reading ``u`` after ``do_step(t_k, Ts)`` gives the
command u_k computed from the inputs at t_k, to be applied over [t_k, t_k+1].
A master that reproduces :func:`fjedr.sim.loop.simulate` exactly therefore does, per
macro step k::

    y_k = plant outputs at t_k  ->  controller.set(y_k); controller.do_step(t_k, Ts)
    u_k = controller.get(u)     ->  plant.set(u_k);      plant.do_step(t_k, Ts)

Outputs have no direct feedthrough (they change only in do_step).  A Jacobi
master, which exchanges values once after all FMUs stepped, applies u_k over
[t_k+1, t_k+2] instead: one sample of extra delay (no FMU design can avoid it,
because u_k depends on y_k which only exists after the plant's step ending at t_k).

Inputs: theta[i], theta_m[i] (measured angles), dtheta[i] (measured link
velocity, used when ``velocity`` = 1), theta_d[i], dtheta_d[i], ddtheta_d[i]
(external reference, used when ``reference.kind`` = 3).  Outputs: u[i] and the
controller diagnostics.  Every setting of :class:`fjedr.core.fat_params.FatParams`
except n and beta (fixed per built FMU) is a parameter.

Parameter ``step_impl`` selects the implementation of the step: 1 = the numpy reference
:class:`FatController` (default: bit for bit with :func:`fjedr.sim.loop.simulate`), 2 = the C
step of :mod:`fjedr.build.native` (bundled prebuilt library, writing u and the diagnostics
straight into the output buffer; equal to rounding, ~1 ulp, tests/test_native_fmu.py).
If the C library cannot be loaded the FMU warns and uses the numpy step.
"""
from __future__ import annotations

import math

import numpy as np

from fjedr.core.controller import FatController
from fjedr.core.fat_params import FatParams, load_controller
from fjedr.core.params import ParamError
from fjedr_fmu_base import ParamSpec, SlaveBase, Ts_SPEC, specs_from_dataclass

__all__ = ["ControllerSlave", "INPUTS", "OUTPUTS"]

INPUTS = (
    ("theta", "rad", "measured link angle"),
    ("theta_m", "rad", "measured motor angle (motor side of the transmission r)"),
    ("dtheta", "rad/s", "measured link velocity (used only if velocity = 1, measured)"),
    ("theta_d", "rad", "external reference angle (used only if reference.kind = 3, external)"),
    ("dtheta_d", "rad/s", "external reference velocity (used only if reference.kind = 3)"),
    ("ddtheta_d", "rad/s^2", "external reference acceleration (used only if reference.kind = 3)"),
)
"""Per-joint inputs: (name, unit, description)."""

OUTPUTS = (
    # name, diagnostics key, shape, unit, description
    ("u", "u", "vec", "V", "voltage command to the amplifier, eq. (15), clipped to +-u_max"),
    ("e", "e", "vec", "rad", "link position error theta - theta_d, eq. (7)"),
    ("S", "S", "vec", "rad/s", "filtered tracking error, eq. (7)"),
    ("e_theta", "e_theta", "vec", "rad", "motor position error theta_m - theta_md"),
    ("theta_md", "theta_md", "vec", "rad", "desired motor angle (fictitious control), eq. (13)"),
    ("dtheta_md", "dtheta_md", "vec", "rad/s", "filtered derivative of theta_md used in eq. (15)"),
    ("theta_d_used", "theta_d", "vec", "rad", "reference angle used at this sample (built-in or input theta_d)"),
    ("dtheta_used", "dtheta", "vec", "rad/s", "link velocity used at this sample (input dtheta or estimate)"),
    ("u_unsat", "u_unsat", "vec", "V", "command of eq. (15) before clipping to +-u_max"),
    ("eta_hat", "eta_hat", "vec", "V", "estimate of the residual uncertainty eta, eq. (19)"),
    ("eta_obs", "eta_obs", "vec", "V", "observer's part of the eta estimate, from eq. (17) measured directly "
     "(eta_hat + eta_obs enters eq. (15); 0 without the observer, tau_eta = 0)"),
    ("g_hat", "g_hat", "vec", "rad", "estimate g_hat_i of r^-1 K^-1 g(theta), eq. (12)"),
    ("D_hat", "D_hat", "mat", "s^2", "estimate D_hat_i of r^-1 K^-1 D(theta), eq. (12)"),
    ("C_hat", "C_hat", "mat", "s", "estimate C_hat_i of r^-1 K^-1 C(theta, dtheta), eq. (12)"),
    ("norm_W_D", "norm_W_D", "scalar", None, "Frobenius norm of the weights W_D after this sample's update"),
    ("norm_W_C", "norm_W_C", "scalar", None, "Frobenius norm of the weights W_C after this sample's update"),
    ("norm_W_g", "norm_W_g", "scalar", None, "Frobenius norm of the weights W_g after this sample's update"),
    ("norm_W_eta", "norm_W_eta", "scalar", None, "Frobenius norm of the weights W_eta after this sample's update"),
)
"""Outputs, all sampled (variability discrete, no direct feedthrough)."""

STEP_IMPL_SPEC = ParamSpec("step_impl", ("step_impl",), "Integer", False, None,
                           "implementation of the controller step (numpy: bit for bit with fjedr.sim.loop; c: the same "
                           "to rounding, about 4x less per-step cost)", vmin=1, vmax=2, choices=("numpy", "c"))
_STRUCTURAL = ("beta",)
_SKIP = ("name", "description") + _STRUCTURAL


class ControllerSlave(SlaveBase):
    """FAT controller FMU for ``N`` joints.  See the module docstring for the timing contract."""

    N = 1
    """Number of joints (structural, fixed per built FMU)."""
    BETA = 5
    """Number of Fourier basis terms (structural, fixed per built FMU)."""
    TS = 0.01
    """Default sample time, s."""
    PRESET = ""
    """Where the default parameter values came from (for the documentation)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n = self.N
        self._ctrl: FatController | None = None
        self._ext_ref = False
        self._measured = False
        self._diag_pending = False  # diagnostic outputs are copied from the controller when first read

        self.add_parameters([Ts_SPEC], {"Ts": float(self.TS)}, n)
        self.add_parameters(specs_from_dataclass(FatParams, skip=_SKIP), self.DEFAULTS, n)
        self.add("Integer", "n", "local", "constant", "number of joints (fixed in this FMU)", lambda: n)
        self.add("Integer", "beta", "local", "constant", "number of Fourier basis terms (fixed in this FMU)",
                 lambda: int(self.BETA))

        self._in = np.zeros(len(INPUTS) * n)
        self._in_names = []
        for b, (name, unit, doc) in enumerate(INPUTS):
            for i in range(n):
                j = b * n + i
                vname = f"{name}[{i + 1}]"
                self._in_names.append(vname)
                self.add("Real", vname, "input", "continuous", f"{doc} (joint {i + 1})",
                         (lambda j=j: self._in[j]), (lambda v, j=j: self._in.__setitem__(j, v)), unit=unit)
        self._views = {name: self._in[b * n:(b + 1) * n] for b, (name, _, _) in enumerate(INPUTS)}

        sizes = {"vec": n, "mat": n * n, "scalar": 1}
        self._out = np.zeros(sum(sizes[shape] for _, _, shape, _, _ in OUTPUTS))
        self._out_map = []
        j = 0
        for name, key, shape, unit, doc in OUTPUTS:
            sl = slice(j, j + sizes[shape])
            if key == "u":
                self._u_slice = sl
                get = lambda jj: self._out[jj]  # noqa: E731 - set by every step
            else:
                self._out_map.append((sl, key))
                get = lambda jj: self._outputs()[jj]  # noqa: E731 - diagnostics, refreshed on demand
            if shape == "vec":
                names = [(f"{name}[{i + 1}]", f"{doc} (joint {i + 1})") for i in range(n)]
            elif shape == "mat":
                names = [(f"{name}[{a + 1},{b + 1}]", f"{doc}, entry ({a + 1},{b + 1})")
                         for a in range(n) for b in range(n)]
            else:
                names = [(name, doc)]
            for m, (vname, vdoc) in enumerate(names):
                self.add("Real", vname, "output", "discrete", vdoc, (lambda jj=j + m, get=get: get(jj)), unit=unit)
            j = sl.stop

        # registered last (the native FMU, which is the C step, lists every variable but this one);
        # not a FatParams key, so kept out of the parameter table
        self._par["step_impl"] = 1
        self._io = None
        self.add("Integer", "step_impl", "parameter", "fixed", STEP_IMPL_SPEC.description(),
                 lambda: self._par["step_impl"], lambda v: self._set_par(STEP_IMPL_SPEC, v), vmin=1, vmax=2)

    # ------------------------------------------------------------------ library object
    def _build(self) -> None:
        file = f"<{self.modelName} parameters>"
        ts = self._par["Ts"]
        if not (math.isfinite(ts) and ts > 0):
            raise ParamError(file, "Ts", ts, "must be > 0 (controller sample time, s)")
        table = self.param_table({"beta": int(self.BETA)}, file)
        params = load_controller(table, self.N, r=table["r"], u_max=table["u_max"], file=file)
        impl = STEP_IMPL_SPEC.from_code(self._par["step_impl"], file)
        self._ctrl, self._io = FatController(params, self.N, ts), None
        if impl == "c":
            try:
                from fjedr.build.native import NativeFatController

                self._ctrl = NativeFatController(params, self.N, ts)
                self._io = self._ctrl.io_call(self._in, self._out)
            except Exception as exc:  # noqa: BLE001 - no compiler, foreign platform: the reference step runs
                self._warn_once("native", f"{self.modelName}: the C step is not available ({exc}); "
                                          f"using the numpy step")
        self._ext_ref = params.reference.kind == "external"
        self._measured = params.velocity == "measured"
        self._ts = ts

    def _step(self, t: float, dt: float) -> bool:
        bad = None if self._io is not None else self.check_inputs(self._in, self._in_names)  # C step checks itself
        if bad:
            self._error(bad)
            return False
        ts, tol = self._ts, 1e-9 * self._ts
        k0 = math.ceil((t - tol) / ts)
        k1 = math.ceil((t + dt - tol) / ts)
        if k1 <= k0:
            return True  # no sample instant in [t, t + dt): hold the outputs
        if k1 - k0 > 1:
            self._warn_once("multi", f"{self.modelName}: communication step {dt!r} s covers {k1 - k0} samples "
                                     f"of Ts = {ts!r} s; the inputs are held over the step")
        if self._io is not None:  # C step: u and diagnostics go straight into self._out
            fn, c, t_in, t_out, bad = self._io
            for k in range(k0, k1):
                if fn(c, k * ts, t_in, t_out, bad):
                    msg = self.check_inputs(self._in, self._in_names)  # a non-finite input: name it
                    if msg:
                        self._error(msg)
                        return False
                    self._ctrl.raise_error()
            self._diag_pending = False
            return True
        v = self._views
        # the controller keeps no reference to theta and theta_m (it copies theta); the other inputs it
        # may keep, and the input buffer changes with the next fmi2SetReal: those are copied
        args = dict(dtheta=v["dtheta"].copy() if self._measured else None)
        if self._ext_ref:
            args.update(theta_d=v["theta_d"].copy(), dtheta_d=v["dtheta_d"].copy(), ddtheta_d=v["ddtheta_d"].copy())
        for k in range(k0, k1):
            u = self._ctrl.step(k * ts, v["theta"], v["theta_m"], **args)
        self._out[self._u_slice] = u
        self._diag_pending = True
        return True

    def _outputs(self) -> np.ndarray:
        """The output buffer, with the diagnostics of the last step copied in if not done yet."""
        if self._diag_pending:
            diag = self._ctrl.diagnostics()
            for sl, key in self._out_map:
                if key in diag:
                    self._out[sl] = np.ravel(diag[key])
            self._diag_pending = False
        return self._out

    # ------------------------------------------------------------------ state
    def _lib_state(self) -> dict:
        return {"inputs": self._in.tolist(), "outputs": self._outputs().tolist(),
                "controller": None if self._ctrl is None else self._ctrl.get_state()}

    def _restore_lib_state(self, s: dict) -> None:
        self._in[:] = s["inputs"]
        self._out[:] = s["outputs"]
        self._diag_pending = False
        if s["controller"] is not None and self._ctrl is not None:
            self._ctrl.set_state(s["controller"])
