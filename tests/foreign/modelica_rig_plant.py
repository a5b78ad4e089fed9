"""A single-link flexible-joint rig as a Modelica tool would export it (test plant, pythonfmu).

Not generated from fjedr's models and importing nothing from fjedr: its own names
(``motor.v``, ``link.phi``, ``link.w``, ``motor.phi``), degrees, and a normalised
-1..1 voltage command (``driver.V_max`` volts at 1).  No FMU state get/set.

Physics: eqs. (1)-(4) of the paper for one link hanging in gravity, theta = 0 down::

    (I + m lc^2) ddtheta + m g0 lc sin(theta) = K (r theta_m - theta)
    J ddtheta_m + B dtheta_m + r K (r theta_m - theta) = Km i_a
    La di_a + Ra i_a + Kb dtheta_m = V_max * clip(v, -1, 1)

integrated over each communication step with the command held, by classical RK4 in
``substeps`` equal substeps (default 20 per step: h = 0.5 ms at a 10 ms step, below
the electrical time constant La/Ra = 1 ms: the loop matches fjedr's to 1.5e-10 rad).
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real

_PARAMETERS = (
    # name, start (the single-link rig of the paper, SI units), description
    ("link.m", 0.353, "link mass [kg]"),
    ("link.lc", 0.15, "pivot to centre of mass [m]"),
    ("link.I", 2.65e-3, "link inertia about its centre of mass [kg.m2]"),
    ("world.g", 9.81, "gravity [m/s2]"),
    ("spring.c", 2.0, "joint spring stiffness [N.m/rad]"),
    ("motor.J", 2.0e-3, "rotor inertia (output side) [kg.m2]"),
    ("motor.d", 5.0e-3, "viscous friction (output side) [N.m.s/rad]"),
    ("gear.ratio", 1.0, "transmission ratio r"),
    ("motor.k_t", 0.234, "torque constant [N.m/A]"),
    ("motor.k_e", 0.26, "back-emf constant [V.s/rad]"),
    ("motor.L", 2.5e-3, "armature inductance [H]"),
    ("motor.R", 2.5, "armature resistance [Ohm]"),
    ("driver.V_max", 12.0, "voltage at command 1 [V]"),
)

_DEG = 180.0 / math.pi


class ModelicaRigPlant(Fmi2Slave):
    """Single-link flexible-joint rig with Modelica-style names (see the module docstring)."""

    author = "fjedr tests"
    description = "single-link flexible-joint rig, Modelica-style names, degrees, normalised command"
    COMMAND = ("motor.v", "normalised voltage command, -1..1")
    NORMALISED = True
    """The command is -1..1 (driver.V_max volts at 1); False: volts, clipped to +-driver.V_max."""
    OUTPUTS = (("link.phi", 0, _DEG, "link angle [deg], 0 = hanging down"),
               ("link.w", 1, _DEG, "link angular velocity [deg/s]"),
               ("motor.phi", 2, _DEG, "motor angle [deg]"),
               ("motor.i", 4, 1.0, "armature current [A]"))
    """(name, state index, scale from SI, description) of each output."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.p = {name: value for name, value, _ in _PARAMETERS}
        self.substeps = 20
        self.x = [0.0] * 5  # theta, dtheta, theta_m, dtheta_m, i_a (rad, rad/s, rad, rad/s, A)
        self.v = 0.0
        for name, _, doc in _PARAMETERS:
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        description=doc, getter=lambda n=name: self.p[n],
                                        setter=lambda value, n=name: self.p.__setitem__(n, value)))
        self.register_variable(Integer("substeps", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed, description="RK4 substeps per step",
                                       getter=lambda: self.substeps,
                                       setter=lambda value: setattr(self, "substeps", int(value))))
        self.register_variable(Real(self.COMMAND[0], causality=Fmi2Causality.input, start=0.0,
                                    description=self.COMMAND[1],
                                    getter=lambda: self.v, setter=lambda value: setattr(self, "v", value)))
        for name, j, scale, doc in self.OUTPUTS:
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.exact, description=doc,
                                        getter=lambda j=j, s=scale: self.x[j] * s))

    def _rhs(self, x, volts):
        p = self.p
        th, dth, thm, dthm, ia = x
        r = p["gear.ratio"]
        tau_s = p["spring.c"] * (r * thm - th)
        ddth = (tau_s - p["link.m"] * p["world.g"] * p["link.lc"] * math.sin(th)) / (p["link.I"] + p["link.m"] * p["link.lc"] ** 2)
        ddthm = (p["motor.k_t"] * ia - p["motor.d"] * dthm - r * tau_s) / p["motor.J"]
        dia = (volts - p["motor.R"] * ia - p["motor.k_e"] * dthm) / p["motor.L"]
        return (dth, ddth, dthm, ddthm, dia)

    def do_step(self, current_time, step_size):
        v_max = self.p["driver.V_max"]
        volts = v_max * min(1.0, max(-1.0, self.v)) if self.NORMALISED else min(v_max, max(-v_max, self.v))
        h = step_size / self.substeps
        x = self.x
        for _ in range(self.substeps):
            k1 = self._rhs(x, volts)
            k2 = self._rhs([a + 0.5 * h * b for a, b in zip(x, k1)], volts)
            k3 = self._rhs([a + 0.5 * h * b for a, b in zip(x, k2)], volts)
            k4 = self._rhs([a + h * b for a, b in zip(x, k3)], volts)
            x = [a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        self.x = x
        return all(math.isfinite(a) for a in x)
