"""The columns of a run's result, the same for every engine.

One table, :data:`COLUMNS`, names every column a result may hold (``time`` first,
then per-joint columns ``name[i]``, matrix columns ``name[i,j]`` and scalars), with
its unit and meaning.  :func:`fjedr.sim.loop.simulate`, the fmpy master
:func:`fjedr.fmi.cosim.cosim`, libcosim (:func:`fjedr.fmi.external.run_libcosim`) and the
container FMU (:func:`fjedr.fmi.external.run_container`) all write these names;
``summary.json`` carries the units (:func:`units_of`), and docs/cosim.md lists
the table (``tests/core/test_result_schema.py`` checks that the docs and the table agree).

The FMUs name some quantities differently, for their own users:
:data:`FMU_RENAMES` maps them to the result names, and :data:`FMU_DROPPED` lists
the FMU outputs that are not result columns.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Column", "COLUMNS", "FMU_RENAMES", "FMU_DROPPED", "DIAGNOSTIC_RENAMES", "SUMMARY_UNITS", "base_name", "column_spec",
           "units_of", "result_column", "ordered", "markdown_table"]


@dataclass(frozen=True)
class Column:
    """One column (or family of columns) of a result.

    ``shape`` is ``"scalar"`` (``name``), ``"joint"`` (``name[i]``, i = 1..n) or
    ``"matrix"`` (``name[i,j]``).  ``source`` says where it comes from: the plant
    (true state, sensors), the controller (its command and diagnostics), or derived
    by the engine from both.
    """

    name: str
    unit: str
    shape: str
    source: str
    description: str


COLUMNS: tuple[Column, ...] = (
    Column("time", "s", "scalar", "engine", "communication point t_k = k * step (the row's sample time)"),
    # plant: true state at t_k (eqs. 1-3), the sensors, the voltage that reached the motor
    Column("theta", "rad", "joint", "plant", "true link angle at t_k"),
    Column("dtheta", "rad/s", "joint", "plant", "true link velocity at t_k"),
    Column("theta_m", "rad", "joint", "plant", "true motor angle at t_k (motor side of the transmission r)"),
    Column("dtheta_m", "rad/s", "joint", "plant", "true motor velocity at t_k (motor side of r)"),
    Column("i_a", "A", "joint", "plant", "armature current at t_k"),
    Column("tau_s", "N*m", "joint", "plant", "spring torque K (r theta_m - theta) at t_k, link side"),
    Column("energy", "J", "scalar", "plant", "stored energy at t_k: link and motor kinetic, spring, gravity, magnetic"),
    Column("theta_meas", "rad", "joint", "plant", "measured link angle: link sensor model (noise, quantum) of theta"),
    Column("theta_m_meas", "rad", "joint", "plant",
           "measured motor angle: motor sensor model (noise, quantum_m) of theta_m"),
    Column("u_applied", "V", "joint", "plant", "voltage sat(u) held at the motor over [t_k, t_k+1], eq. (4)"),
    # controller: command and the signals of eqs. (7)-(25) at t_k
    Column("u", "V", "joint", "controller", "command computed at t_k, clipped to +-u_max (eq. 15)"),
    Column("u_unsat", "V", "joint", "controller", "command before clipping to +-u_max"),
    Column("theta_d", "rad", "joint", "controller", "reference link angle used at t_k"),
    Column("e", "rad", "joint", "controller", "tracking error theta_meas - theta_d as the controller sees it, eq. (7)"),
    Column("dtheta_est", "rad/s", "joint", "controller",
           "link velocity the controller used at t_k (its estimate from theta_meas, or the measured input)"),
    Column("S", "rad/s", "joint", "controller", "filtered tracking error S = de + Lambda e, eq. (7)"),
    Column("e_theta", "rad", "joint", "controller", "motor position error theta_m_meas - theta_md"),
    Column("theta_md", "rad", "joint", "controller", "desired motor angle (fictitious control), eq. (13)"),
    Column("dtheta_md", "rad/s", "joint", "controller", "filtered derivative of theta_md used in eq. (15)"),
    Column("eta_hat", "V", "joint", "controller", "estimate of the residual uncertainty eta, eq. (19)"),
    Column("eta_obs", "V", "joint", "controller", "observer of eta - eta_hat from eq. (17) measured directly (tau_eta > 0)"),
    Column("g_hat", "rad", "joint", "controller", "estimate g_hat_i of r^-1 K^-1 g(theta), eq. (12)"),
    Column("D_hat", "s^2", "matrix", "controller", "estimate D_hat_i of r^-1 K^-1 D(theta), eq. (12)"),
    Column("C_hat", "s", "matrix", "controller", "estimate C_hat_i of r^-1 K^-1 C(theta, dtheta), eq. (12)"),
    Column("norm_W_D", "1", "scalar", "controller", "Frobenius norm of the weights W_D after the update at t_k"),
    Column("norm_W_C", "1", "scalar", "controller", "Frobenius norm of the weights W_C after the update at t_k"),
    Column("norm_W_g", "1", "scalar", "controller", "Frobenius norm of the weights W_g after the update at t_k"),
    Column("norm_W_eta", "1", "scalar", "controller", "Frobenius norm of the weights W_eta after the update at t_k"),
    # baseline (P-PI cascade) diagnostics
    Column("w_ref", "rad/s", "joint", "controller", "baseline: motor velocity reference of the P position loop"),
    Column("w", "rad/s", "joint", "controller", "baseline: filtered motor velocity of the PI velocity loop"),
    # LQG (model-based peer, fjedr.core.lqg) diagnostics
    Column("u_ff", "V", "joint", "controller", "lqg: flat feedforward voltage of the nominal model, held over the "
           "interval it is applied in"),
    Column("phi_hat", "V", "joint", "controller", "lqg: Kalman estimate of the voltage disturbance phi of eq. (3)"),
    Column("tau_hat", "N*m", "joint", "controller", "lqg: Kalman estimate of an unmodelled link torque (q_tau > 0)"),
    Column("e_int", "rad*s", "joint", "controller", "lqg: integral of the estimated link error (anti-windup)"),
    # derived by the engine
    Column("V_tracking", "J", "scalar", "engine",
           "S/e_theta part of V of eq. (21) with the true D(theta): 1/2 S^T D S + 1/2 e_theta^T rK Kb_hat e_theta "
           "(FAT controller only)"),
)
"""Every result column, in the order results are written."""

_BY_NAME = {c.name: c for c in COLUMNS}

FMU_RENAMES: dict[tuple[str, str], str] = {
    ("plant", "theta_true"): "theta",
    ("plant", "theta_m_true"): "theta_m",
    ("plant", "theta"): "theta_meas",
    ("plant", "theta_m"): "theta_m_meas",
    ("controller", "theta_d_used"): "theta_d",
    ("controller", "dtheta_used"): "dtheta_est",
}
"""(FMU role, FMU variable base name) -> result column base name (``[i]`` suffixes kept)."""

FMU_DROPPED: frozenset[tuple[str, str]] = frozenset({("plant", "sample")})
"""FMU outputs that are not result columns (the plant's sample index k = round(t / Ts))."""

DIAGNOSTIC_RENAMES: dict[str, str] = {"dtheta": "dtheta_est"}
"""Controller diagnostics key -> result column base name, where the two differ."""


SUMMARY_UNITS: dict[str, str] = {
    "ts": "s", "controller_ts": "s", "stop_time": "s", "rms_error": "rad", "max_abs_error": "rad",
    "max_abs_u": "V", "u_max": "V", "saturation_fraction": "1", "saturation_fraction_after_2s": "1",
    "wall_time_s": "s", "max_abs_theta_difference_vs_inprocess": "rad",
}
"""Units of the metrics of ``summary.json`` (per joint where the value is a list)."""


def base_name(column: str) -> str:
    """``theta[2]`` -> ``theta``; ``D_hat[1,2]`` -> ``D_hat``; ``time`` -> ``time``."""
    return column.partition("[")[0]


def column_spec(column: str) -> Column:
    """The :class:`Column` of a column name; ``KeyError`` naming it if the schema has none."""
    try:
        return _BY_NAME[base_name(column)]
    except KeyError:
        raise KeyError(f"result column {column!r} is not in fjedr.core.result_schema.COLUMNS") from None


def units_of(columns) -> dict[str, str]:
    """``{column: unit}`` for the given column names (``time`` included if given), then the summary metrics."""
    return {**{c: column_spec(c).unit for c in columns}, **SUMMARY_UNITS}


def result_column(role: str, fmu_name: str) -> str | None:
    """The result column of an FMU output ``fmu_name`` of ``role`` ("plant" / "controller"); None if dropped."""
    base, sep, idx = fmu_name.partition("[")
    if (role, base) in FMU_DROPPED:
        return None
    return FMU_RENAMES.get((role, base), base) + sep + idx


def ordered(columns: dict) -> dict:
    """``columns`` re-ordered as :data:`COLUMNS`, then by index (``[1]``, ``[2]``, ``[1,2]`` ...); unknown names raise."""
    rank = {c.name: k for k, c in enumerate(COLUMNS)}

    def key(name: str):
        column_spec(name)
        idx = name.partition("[")[2].rstrip("]")
        return rank[base_name(name)], tuple(int(i) for i in idx.split(",") if i)

    return {k: columns[k] for k in sorted(columns, key=key)}


def markdown_table() -> str:
    """The schema as a Markdown table (column, unit, source, meaning), as docs/cosim.md shows it."""
    def label(c: Column) -> str:
        return {"scalar": f"`{c.name}`", "joint": f"`{c.name}[i]`", "matrix": f"`{c.name}[i,j]`"}[c.shape]

    rows = ["| column | unit | from | meaning |", "|---|---|---|---|"]
    rows += [f"| {label(c)} | {c.unit} | {c.source} | {c.description} |" for c in COLUMNS]
    return "\n".join(rows)
