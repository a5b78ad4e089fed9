"""Build the native plant FMUs ``fjedr_plant_native_<model>.fmu`` (FMI 2.0 co-simulation, C only).

One definition of the variables, as for the native controller (:mod:`fjedr.native.fmu`): the
modelDescription.xml is the one the pythonfmu plant FMU of the same model gets (names, value
references, units, ranges, start values, output dependencies), with only the FMU identity
changed.  The C table ``fjp_vars.h`` is generated from that XML, with the mapping of the FMU
parameters onto ``plant_params`` and the stage matrices of the default parameters at the
default step Ts, computed by :class:`fjedr.integrate.Integrator` (the Python plant FMU's own
numbers; other parameters or steps get plant.c's own, see docs/native.md).

Closed-form models (``single_link``, ``planar_2link``) and URDF arms that are serial chains of revolute
joints: their tables (:mod:`fjedr.native.urdf`, Pinocchio's model of the file) are generated into
``fjp_vars.h``; the String parameter ``rigid.urdf`` keeps the pythonfmu FMU's name and start value and
accepts only that value (the tables are compiled in).

    from fjedr.native.plant_fmu import build_native_plants
    paths = build_native_plants("build/fmu")
"""
from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .._version import __version__
from .native_common import (build_fmi2, build_parallel, c_rows, c_str, c_variables, content_guid, native_fmi2_xml,
                            python_description, source_hash, store_sizes)
from .native.plant_lib import PLANT_KINDS
from .native.urdf import chain_tables
from .fmu_build import plant_models
from ..core.params import load_plant
from . import fmu_build
from ..core.integrate import Integrator
from ..core.plant import Plant

__all__ = ["build_native_plants", "plant_model_description", "plant_vars_header", "native_plant_models",
           "PLANT_FMU_SOURCES"]

PLANT_FMU_SOURCES = ("fmi2_plant.c", "fmi2_common.h", "plant.c", "plant.h")
_X0 = ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")
_REAL_PARAMS = {
    # FMU parameter base name -> plant_params field (vector fields get [j])
    **{f"rigid.{k}": k for k in ("m", "lc", "I", "m1", "m2", "l1", "lc1", "lc2", "I1", "I2", "g0")},
    **{f"joint.{k}": k for k in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra", "u_max")},
    "measurement.noise_std": "noise_std", "measurement.quantum": "quantum", "measurement.quantum_m": "quantum_m",
    "disturbance.amplitude": "dist_amplitude", "disturbance.frequency": "dist_frequency",
    "disturbance.t0": "dist_t0",
}
_INT_PARAMS = {"measurement.seed": "meas_seed", "disturbance.kind": "dist_kind", "disturbance.seed": "dist_seed"}
_OUT_BLOCKS = ("theta", "theta_m", "theta_true", "dtheta", "theta_m_true", "dtheta_m", "i_a", "tau_s", "u_applied")


def native_plant_models() -> list[str]:
    """The shipped plant models the C plant has (closed-form ones and serial revolute URDF arms): one native FMU each."""

    return [m for m in plant_models() if load_plant(m).kind in PLANT_KINDS]


def _plant_spec(model: str):

    return next(s for s in fmu_build.fmu_specs(n_values=(), models=[model]) if s.kind == "plant")


def plant_model_description(model: str, sources_hash: str) -> tuple[bytes, str, ET.Element, object]:
    """(modelDescription.xml bytes, GUID, root, spec) of the native plant FMU of ``model``."""

    spec = _plant_spec(model)
    root = python_description(spec)
    name = f"fjedr_plant_native_{model}"
    guid = content_guid(root, sources_hash)
    description = "native C " + root.get("description", "")[0].lower() + root.get("description", "")[1:]
    xml = native_fmi2_xml(root, name, guid, description, f"fjedr {__version__} (fjedr.native.plant_fmu, C99)",
                          "fmi2_plant.c")
    return xml, guid, root, spec


def _c_array(name: str, values, ctype: str = "double") -> str:
    vals = [repr(float(v)) if ctype == "double" else str(int(v)) for v in np.ravel(values)] or ["0"]
    lines = [", ".join(vals[i:i + 6]) for i in range(0, len(vals), 6)]
    return f"static const {ctype} {name}[{len(vals)}] = {{\n    " + ",\n    ".join(lines) + "\n};"


def _build_plan(model: str, ts: float):
    """(substeps, G, Y_new, Y_err) of the Python plant at its default parameters for intervals ts."""

    m, stages, Y_new, Y_err = Integrator(Plant(load_plant(model))).plan(float(ts))
    return m, np.concatenate([np.asarray(g, float).ravel() for g in stages]), np.asarray(Y_new, float), \
        np.asarray(Y_err, float)


def _check_ports(inputs: list, outputs: list, parameters: list, n: int, kind: str) -> None:
    """The plant FMU's inputs, outputs and parameters are the ones fmi2_plant.c maps (ValueError naming what changed)."""
    if inputs != ["u"] * n + ["phi"] * n:
        raise ValueError(f"inputs of the plant FMU changed ({inputs}); fmi2_plant.c expects u[1..n], phi[1..n]")
    expected_out = [b for b in _OUT_BLOCKS for _ in range(n)] + ["energy", "sample"]
    if outputs != expected_out:
        raise ValueError(f"outputs of the plant FMU changed ({outputs}); fmi2_plant.c expects {expected_out}")
    known = set(_REAL_PARAMS) | set(_INT_PARAMS) | {"Ts"} | {f"x0.{b}" for b in _X0} | \
        ({"rigid.urdf"} if kind == "urdf" else set())
    unknown = [b for b in parameters if b not in known]
    if unknown:
        raise ValueError(f"parameters {unknown} of the plant FMU are not mapped by the native plant FMU")


def _urdf_fill(model: str, n: int) -> list[str]:
    """C lines that fill plant_params with the chain tables of the model's URDF (Pinocchio's model of it)."""
    tables, fill = chain_tables(load_plant(model), n), ["    int i, k;"]
    for field, values, width in (("urdf_R", tables.R, 9), ("urdf_p", tables.p, 3), ("urdf_axis", tables.axis, 3),
                                 ("urdf_com", tables.com, 3), ("urdf_I", tables.inertia, 9)):
        fill += [f"    {{ {_c_array('T', values).removeprefix('static ')}",
                 f"      for (i = 0; i < {n}; ++i) for (k = 0; k < {width}; ++k) "
                 f"p->{field}[i][k] = T[i * {width} + k]; }}"]
    fill += [f"    {{ {_c_array('T', tables.mass).removeprefix('static ')}",
             f"      for (i = 0; i < {n}; ++i) p->urdf_mass[i] = T[i]; }}", "    (void)k;"]
    return fill


def plant_vars_header(root: ET.Element, model: str, n: int, kind: str, guid: str, ts: float) -> str:
    """``fjp_vars.h``: variable table, storage, parameter mapping and the default plan, from a modelDescription."""
    variables = c_variables(root, ("Real", "Integer", "String"), "native plant FMU")
    inputs = [v.base for v in variables if v.causality == "input"]
    outputs = [v.base for v in variables if v.causality == "output"]
    rpar, ipar, strs = {}, {}, {}
    for vr, v in enumerate(variables):
        if v.causality == "parameter":
            {"rpar": rpar, "ipar": ipar, "str": strs}[v.store].setdefault(v.base, []).append((v.index, vr))
    strings = [v.start_text for v in variables if v.store == "str"]  # fixed at build time (the URDF file of an arm)
    rows, counts = c_rows(variables, "FJP"), store_sizes(variables)
    _check_ports(inputs, outputs, list(rpar) + list(ipar) + list(strs), n, kind)
    fill = []
    for base, field in _REAL_PARAMS.items():
        for j, (idx, _) in enumerate(rpar.get(base, [])):
            fill.append(f"    p->{field}{f'[{j}]' if base.startswith('joint.') else ''} = rpar[{idx}];")
    for base, field in _INT_PARAMS.items():
        for idx, _ in ipar.get(base, []):
            fill.append(f"    p->{field} = ipar[{idx}];")
    if kind == "urdf":  # the tables of Pinocchio's model of the file, compiled in
        fill = _urdf_fill(model, n) + fill
    x0 = [f"    x[{b * n + j}] = rpar[{rpar[f'x0.{name}'][j][0]}];" for b, name in enumerate(_X0) for j in range(n)]
    x0_names = ", ".join(c_str(f"x0.{name}[{j + 1}]") for name in _X0 for j in range(n))
    plan_par = [(idx, vr) for base in rpar if base.startswith(("rigid.", "joint.")) for idx, vr in rpar[base]]
    m, G, Y_new, Y_err = _build_plan(model, ts)
    ts_idx = rpar["Ts"][0][0]
    lines = [
        "/* fjp_vars.h - generated by fjedr.native.plant_fmu from the plant FMU's modelDescription.xml;",
        " * do not edit (rebuild with `fjedr build-fmu --native`). */",
        "#ifndef FJP_VARS_H", "#define FJP_VARS_H", "",
        f"#define PLANT_NMAX {n}", '#include "plant.h"', "",
        f"#define FJP_MODEL_NAME {c_str(root.get('modelName'))}", f"#define FJP_GUID {c_str(guid)}",
        f"#define FJP_N {n}", f"#define FJP_KIND {PLANT_KINDS[kind]}",
        f"#define FJP_NVARS {len(rows)}", f"#define FJP_NRPAR {max(counts['rpar'], 1)}",
        f"#define FJP_NIPAR {max(counts['ipar'], 1)}", f"#define FJP_NIN {counts['in']}",
        f"#define FJP_NOUT {counts['out']}", f"#define FJP_OUT_UAPPLIED {8 * n}", f"#define FJP_OUT_ENERGY {9 * n}",
        f"#define FJP_UMAX_INDEX {rpar['joint.u_max'][0][0]}", f"#define FJP_TS(rpar) ((rpar)[{ts_idx}])", "",
        "enum { FJP_REAL, FJP_INT, FJP_STRING };", "enum { FJP_PAR, FJP_IN, FJP_OUT, FJP_CONST };",
        f"#define FJP_NSTRINGS {len(strings)}",
        f"static const char *const FJP_STRINGS[{max(len(strings), 1)}] = "
        f"{{{', '.join(c_str(v) for v in strings) or c_str('')}}};",
        "typedef struct { const char *name; int type; int kind; int index; double start; } fjp_var;", "",
        "/* indexed by value reference */", "static const fjp_var FJP_VARS[FJP_NVARS] = {", *rows, "};", "",
        "static void fjp_params(const double *rpar, const int *ipar, plant_params *p)", "{",
        "    plant_default_params(p, FJP_KIND);", "    p->n = FJP_N;", *fill, "    (void)ipar;", "}", "",
        "static void fjp_x0(const double *rpar, double *x)", "{", *x0, "}", "",
        f"static const char *const FJP_X0_NAMES[{5 * n}] = {{{x0_names}}};", "#define FJP_X0_NAME(i) (FJP_X0_NAMES[(i)])",
        "",
        "/* the stage matrices of the default parameters for intervals of the default Ts (fjedr.integrate) */",
        "#define FJP_HAS_PLAN 1", f"#define FJP_PLAN_DT {float(ts)!r}", f"#define FJP_PLAN_M {int(m)}",
        f"#define FJP_NPLANPAR {len(plan_par)}",
        _c_array("FJP_PLANPAR", [i for i, _ in plan_par], "int"),
        _c_array("FJP_PLANPAR_VR", [v for _, v in plan_par], "int"),
        _c_array("FJP_PLAN_G", G), _c_array("FJP_PLAN_YNEW", Y_new), _c_array("FJP_PLAN_YERR", Y_err), "",
        "#endif", ""]
    return "\n".join(lines)


def build_native_plants(out_dir, models=None, platforms=None) -> list[Path]:
    """Build ``fjedr_plant_native_<model>.fmu`` for each of ``models`` (default: every shipped model the C plant has)
    into ``out_dir`` (``platforms``: as :func:`fjedr.build.native_fmu.build_native`)."""
    jobs = []
    for model in (native_plant_models() if models is None else models):
        params = load_plant(model)
        xml, guid, root, spec = plant_model_description(model, source_hash(PLANT_FMU_SOURCES))
        generated = {"fjp_vars.h": plant_vars_header(root, model, params.n, params.kind, guid, float(spec.attrs["TS"]))}
        jobs.append(functools.partial(build_fmi2, Path(out_dir) / f"{root.get('modelName')}.fmu", xml,
                                      PLANT_FMU_SOURCES, generated, "fmi2_plant.c", platforms))
    return build_parallel(jobs)
