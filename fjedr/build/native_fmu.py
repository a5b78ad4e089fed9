"""Build the native controller FMUs ``fjedr_controller_native_n<k>.fmu`` (FMI 2.0 co-simulation, C only).

One definition of the variables: the modelDescription.xml is the one the pythonfmu controller
FMU gets (the same ``ControllerSlave`` registration, completed by
:func:`fjedr.build.fmu_build.postprocess`: names, value references, units, ranges, start values),
with only the FMU identity changed (model name, GUID, no execution tool, ``<SourceFiles>``).
The C table of variables, ``fjv_vars.h``, is generated from that XML.  Parameters whose
name the C code does not map (:data:`PARAM_FIELDS`) are refused at
``fmi2ExitInitializationMode`` unless they keep their start value.

The FMU holds ``sources/`` (``fmi2_fat.c``, which includes ``fmi2_common.h`` and ``fat.c``; compile that one file
with the FMI 2.0 headers, also shipped) and ``binaries/linux64`` (host C compiler),
``binaries/win64`` and ``binaries/darwin64`` (universal x86_64 + arm64) cross-compiled with
``python -m ziglang cc`` when the ``ziglang`` package is installed (extra ``native``).

    from fjedr.build.native_fmu import build_native
    paths = build_native("build/fmu")                 # n = 1, 2, 3
"""
from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

from .._version import __version__
from . import fmu_build
from .native import DIAG_KEYS, state_size
from .native_common import (NATIVE_PLATFORMS, build_fmi2, build_parallel, c_rows, c_str, c_variables,
                            content_guid, native_fmi2_xml, python_description, source_hash, store_sizes)
from .native_common import fmi_headers_dir  # noqa: F401 - the FMI headers' folder, where it was

__all__ = ["build_native", "model_description", "vars_header", "PARAM_FIELDS", "NATIVE_PLATFORMS", "FMI_FUNCTIONS"]

FMU_SOURCES = ("fmi2_fat.c", "fmi2_common.h", "fmi_live.h", "fat.c", "fat.h")
PARAM_FIELDS = {
    # FMU parameter base name -> (fat_params field, per joint)
    "Ts": ("ts", False), "r": ("r", True), "u_max": ("u_max", True), "K_D": ("K_D", True),
    "Kb_hat": ("Kb_hat", True), "alpha": ("alpha", True), "Lambda": ("Lambda", True), "Q_D": ("Q_D", True),
    "Q_C": ("Q_C", True), "Q_g": ("Q_g", True), "Q_eta": ("Q_eta", True), "sigma_D": ("sigma_D", True),
    "sigma_C": ("sigma_C", True), "sigma_g": ("sigma_g", True), "sigma_eta": ("sigma_eta", True),
    "omega": ("omega", False), "velocity": ("velocity", False), "tau_v": ("tau_v", False),
    "tau_md": ("tau_md", False), "D_hat0": ("D_hat0", True), "C_hat0": ("C_hat0", True),
    "g_hat0": ("g_hat0", True), "eta_hat0": ("eta_hat0", True), "reference.kind": ("ref_kind", False),
    "reference.offset": ("ref_offset", True), "reference.amplitude": ("ref_amplitude", True),
    "reference.frequency": ("ref_frequency", True), "reference.q0": ("ref_q0", True),
    "reference.q1": ("ref_q1", True), "reference.t0": ("ref_t0", False), "reference.t1": ("ref_t1", False),
    "regressor": ("regressor", False), "hold_saturated": ("hold_saturated", False),
    "tau_eta": ("tau_eta", False), "tau_m": ("tau_m", False), "Tm_hat": ("Tm_hat", True),
    "tau_lead": ("tau_lead", False), "Q_g_order_power": ("Q_g_order_power", False),
}
"""The parameters the C code implements: FMU base name -> fat_params field (and whether per joint)."""
PYTHON_ONLY = ("step_impl",)
"""Trailing variables of the pythonfmu controller FMU that the native FMU leaves out (it is the C step)."""
FMI_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus")
"""Every function an FMI 2.0 co-simulation binary exports."""
_INPUT_ORDER = ("theta", "theta_m", "dtheta", "theta_d", "dtheta_d", "ddtheta_d")
_OUTPUT_KEY = {"theta_d_used": "theta_d", "dtheta_used": "dtheta"}


# --------------------------------------------------------------------------- the one variable list
def python_model_description(n: int) -> tuple[ET.Element, object]:
    """The modelDescription root of the pythonfmu controller FMU for ``n`` joints, and its spec."""
    spec = next(s for s in fmu_build.fmu_specs(n_values=(n,), models=()) if s.kind == "controller")
    return python_description(spec), spec


def model_description(n: int, sources_hash: str) -> tuple[bytes, str, ET.Element]:
    """(modelDescription.xml bytes, GUID, root) of the native FMU for ``n`` joints."""
    root, spec = python_model_description(n)
    name = f"fjedr_controller_native_n{n}"
    guid = content_guid(root, sources_hash)
    variables = root.find("ModelVariables")
    tail = list(variables)[-len(PYTHON_ONLY):]
    if [sv.get("name") for sv in tail] != list(PYTHON_ONLY):
        raise ValueError(f"the pythonfmu controller must register {PYTHON_ONLY} last; its last variables are "
                         f"{[sv.get('name') for sv in tail]}")
    for sv in tail:  # last, so no other value reference or ModelStructure index changes
        variables.remove(sv)
    description = f"native C {spec.attrs['DESCRIPTION'][0].lower()}{spec.attrs['DESCRIPTION'][1:]}"
    xml = native_fmi2_xml(root, name, guid, description, f"fjedr {__version__} (fjedr.build.native_fmu, C99)",
                          "fmi2_fat.c")
    return xml, guid, root


# --------------------------------------------------------------------------- the C table
def vars_header(root: ET.Element, n: int, beta: int, guid: str) -> str:
    """``fjv_vars.h``: variable table, storage sizes and the parameter mapping, from a modelDescription."""
    variables = c_variables(root, ("Real", "Integer", "Boolean"), "native FMU")
    inputs = [v.base for v in variables if v.causality == "input"]
    outputs = [v.base for v in variables if v.causality == "output"]
    offsets = {}
    for v in variables:
        if v.causality == "parameter":
            offsets.setdefault(v.base, (v.store, v.index))
    unsupported = [i for i, v in enumerate(variables) if v.causality == "parameter" and v.base not in PARAM_FIELDS]
    rows, counts = c_rows(variables, "FJV"), store_sizes(variables)
    expected_in = [b for b in _INPUT_ORDER for _ in range(n)]
    if inputs != expected_in:
        raise ValueError(f"inputs of the controller FMU changed ({inputs}); fat_step_io expects {expected_in}")
    sizes = {"vec": n, "mat": n * n, "scalar": 1}
    expected_out = [k for k, shape in DIAG_KEYS for _ in range(sizes[shape])]
    if [_OUTPUT_KEY.get(b, b) for b in outputs] != expected_out:
        raise ValueError(f"outputs of the controller FMU changed ({outputs}); fat_diagnostics writes {expected_out}")
    missing = [k for k in PARAM_FIELDS if k not in offsets]
    if missing:
        raise ValueError(f"parameters {missing} of the native FMU are not in the controller FMU's description")
    fill = []
    for base, (field, vec) in PARAM_FIELDS.items():
        store, idx = offsets[base]
        if vec:
            fill.append(f"    for (j = 0; j < {n}; ++j) p->{field}[j] = {store}[{idx} + j];")
        else:
            fill.append(f"    p->{field} = {store}[{idx}];")
    ts_store, ts_idx = offsets["Ts"]
    fat_state = state_size(n, beta)
    lines = [
        "/* fjv_vars.h - generated by fjedr.build.native_fmu from the controller FMU's modelDescription.xml;",
        " * do not edit (rebuild with `fjedr build-fmu --native`). */",
        "#ifndef FJV_VARS_H", "#define FJV_VARS_H", "",
        f"#define FAT_NMAX {n}", f"#define FAT_BETA_MAX {beta}", '#include "fat.h"', "",
        f"#define FJV_MODEL_NAME {c_str(root.get('modelName'))}", f"#define FJV_GUID {c_str(guid)}",
        f"#define FJV_N {n}", f"#define FJV_BETA {beta}",
        f"#define FJV_NVARS {len(rows)}", f"#define FJV_NRPAR {max(counts['rpar'], 1)}",
        f"#define FJV_NIPAR {max(counts['ipar'], 1)}", f"#define FJV_NIN {counts['in']}",
        f"#define FJV_NOUT {counts['out']}", f"#define FJV_FAT_STATE {fat_state}",
        f"#define FJV_TS(rpar) ((rpar)[{ts_idx}])", "",
        "enum { FJV_REAL, FJV_INT, FJV_BOOL }; /* FJV_BOOL is stored as 0/1 in ipar */", "enum { FJV_PAR, FJV_IN, FJV_OUT, FJV_CONST };",
        "typedef struct { const char *name; int type; int kind; int index; double start; } fjv_var;", "",
        "/* indexed by value reference */", "static const fjv_var FJV_VARS[FJV_NVARS] = {", *rows, "};", "",
        "/* parameters the C code does not implement: refused unless at their start value */",
        f"#define FJV_NUNSUPPORTED {len(unsupported)}",
        "static const int FJV_UNSUPPORTED[" + str(max(len(unsupported), 1)) + "] = {"
        + (", ".join(map(str, unsupported)) or "0") + "};", "",
        "static void fjv_params(const double *rpar, const int *ipar, fat_params *p)", "{", "    int j;",
        "    (void)ipar;", f"    fat_default_params(p, {n}, {beta}, rpar[{ts_idx}]);", *fill, "    (void)j;", "}", "",
        "#endif", ""]
    assert ts_store == "rpar"
    return "\n".join(lines)


# --------------------------------------------------------------------------- build
def build_native(out_dir, n_values=(1, 2, 3), platforms=None) -> list[Path]:
    """Build ``fjedr_controller_native_n<k>.fmu`` for each k in ``n_values`` into ``out_dir`` (``platforms``: the FMI
    binaries folders, default :func:`~fjedr.build.native_common.default_platforms`)."""
    jobs = []
    for n in n_values:
        xml, guid, root = model_description(n, source_hash(FMU_SOURCES))
        beta = int(next(sv for sv in root.find("ModelVariables") if sv.get("name") == "beta")[0].get("start"))
        generated = {"fjv_vars.h": vars_header(root, n, beta, guid)}
        jobs.append(functools.partial(build_fmi2, Path(out_dir) / f"{root.get('modelName')}.fmu", xml, FMU_SOURCES,
                                      generated, "fmi2_fat.c", platforms))
    return build_parallel(jobs)
