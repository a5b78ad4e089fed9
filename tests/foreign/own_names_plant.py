"""The rig of ``modelica_rig_plant`` with fjedr's own port names and SI units, and no fjedr parameter file.

Inputs ``u[1]`` (V), outputs ``theta[1]``, ``dtheta[1]``, ``theta_m[1]`` (rad, rad/s) and
``i_a[1]``: a user's plant that follows fjedr's naming, so it connects without a port map.
"""
import modelica_rig_plant as base


class OwnNamesRigPlant(base.ModelicaRigPlant):
    """Single-link rig with fjedr's port names (see the module docstring)."""

    description = "single-link flexible-joint rig with fjedr's port names (no fjedr parameter file)"
    COMMAND = ("u[1]", "motor terminal voltage [V]")
    NORMALISED = False
    OUTPUTS = (("theta[1]", 0, 1.0, "link angle [rad]"), ("dtheta[1]", 1, 1.0, "link velocity [rad/s]"),
               ("theta_m[1]", 2, 1.0, "motor angle [rad]"), ("i_a[1]", 4, 1.0, "armature current [A]"))
