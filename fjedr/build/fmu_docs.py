"""The FMU reference page docs/fmu.md, generated from each built modelDescription.xml."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .._version import __version__
from ..core.atomic import write_text
from ..core.resources import checkout_dir
from .specs import FmuSpec

__all__ = ["write_docs", "reference_markdown", "DEFAULT_DOCS"]

DEFAULT_DOCS = None if checkout_dir() is None else checkout_dir() / "docs" / "fmu.md"
"""The port reference a build regenerates by default: docs/fmu.md of the checkout (None, i.e. none, when installed)."""

# --------------------------------------------------------------------------- documentation
NAME_GROUP = re.compile(r"^(?P<base>.*?)\[(?P<idx>[0-9,]+)\]$")


def _read_md(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _rows(root: ET.Element) -> dict[str, list[dict]]:
    """Variables of a modelDescription grouped by base name (``K_D[1..3]`` is one row)."""
    groups: dict[str, dict] = {}
    order = []
    for sv in root.find("ModelVariables"):
        typ = sv[0]
        m = NAME_GROUP.match(sv.get("name"))
        base = m.group("base") if m else sv.get("name")
        desc = re.sub(r" \(joint \d+\)$|, entry \(\d+,\d+\)$", "", sv.get("description", ""))
        key = (base, sv.get("causality"))
        if key not in groups:
            groups[key] = {"base": base, "idx": [], "type": typ.tag, "causality": sv.get("causality"),
                           "variability": sv.get("variability"), "unit": typ.get("unit", ""),
                           "start": [], "min": typ.get("min", ""), "max": typ.get("max", ""), "desc": desc}
            order.append(key)
        g = groups[key]
        if m:
            g["idx"].append(m.group("idx"))
        g["start"].append(typ.get("start", ""))
    by_causality: dict[str, list[dict]] = {}
    for key in order:
        g = groups[key]
        by_causality.setdefault(g["causality"], []).append(g)
    return by_causality


def _name_cell(g: dict) -> str:
    if not g["idx"]:
        return f"`{g['base']}`"
    if "," in g["idx"][0]:
        n = int(g["idx"][-1].split(",")[0])
        return f"`{g['base']}[i,j]`, i, j = 1..{n}"
    return f"`{g['base']}[i]`, i = 1..{len(g['idx'])}"


def _start_cell(g: dict) -> str:
    s = g["start"]
    if len(set(s)) == 1:
        return s[0] if len(s) == 1 else f"{s[0]} (all)"
    return ", ".join(s)


def _table(groups: list[dict], with_start: bool = True, with_limits: bool = False) -> list[str]:
    head = ["name", "type", "unit"] + (["start"] if with_start else []) + (["min", "max"] if with_limits else []) \
        + ["variability", "description"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        cells = [_name_cell(g), g["type"], g["unit"]] + ([_start_cell(g)] if with_start else []) \
            + ([g["min"], g["max"]] if with_limits else []) + [g["variability"], g["desc"].replace("|", "\\|")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def reference_markdown(fmus: list[Path], specs: list[FmuSpec] | None = None) -> str:
    """The generated part of docs/fmu.md: ports and parameters of every FMU, from its modelDescription."""
    out = []
    for fmu in fmus:
        root = _read_md(fmu)
        co = root.find("CoSimulation")
        de = root.find("DefaultExperiment")
        rows = _rows(root)
        out += [f"### `{fmu.name}`", "", root.get("description", ""), "",
                f"- modelIdentifier `{co.get('modelIdentifier')}`, FMI 2.0 co-simulation, "
                f"DefaultExperiment {de.get('startTime')} .. {de.get('stopTime')} s, step {de.get('stepSize')} s",
                f"- {sum(len(g['start']) for g in rows.get('input', []))} inputs, "
                f"{sum(len(g['start']) for g in rows.get('output', []))} outputs, "
                f"{sum(len(g['start']) for g in rows.get('parameter', []))} parameters", ""]
        out += ["Inputs:", ""] + _table(rows.get("input", [])) + [""]
        out += ["Outputs:", ""] + _table(rows.get("output", [])) + [""]
        out += ["Parameters (all `fixed`: set them before `fmi2ExitInitializationMode`):", ""]
        out += _table(rows.get("parameter", []), with_limits=True) + [""]
        if rows.get("local"):
            out += ["Structural constants:", ""] + _table(rows["local"]) + [""]
    return "\n".join(line for line in out if line is not None)


def write_docs(fmus: list[Path], path=DEFAULT_DOCS, specs: list[FmuSpec] | None = None) -> Path:
    """Write docs/fmu.md: the user guide followed by the generated port and parameter reference."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = _GUIDE.replace("{version}", __version__).rstrip() + "\n\n" + reference_markdown(fmus, specs).rstrip() + "\n"
    return write_text(path, text)


_GUIDE = """\
# FMUs: ports, parameters, timing and deployment

<!-- Generated by fjedr.build.fmu_docs.write_docs (python build_fmu.py); edit the text in fjedr/build/fmu_docs.py. -->

`python build_fmu.py` (or `fjedr.build.fmu_build.build_all(out_dir)`) builds, with pythonfmu 0.7.0,
FMI 2.0 co-simulation FMUs into `build/fmu/` and regenerates this page:

- `fjedr_controller_n1.fmu`, `fjedr_controller_n2.fmu`, `fjedr_controller_n3.fmu`: the FAT
  robust adaptive voltage controller (`fjedr.core.controller.FatController`) for 1, 2, 3 joints;
- `fjedr_plant_<model>.fmu`: one plant per `models/<model>.toml` with a `[rigid]` table
  (`fjedr.core.plant.Plant` integrated by `fjedr.core.integrate.Integrator`).

FMI 2.0 has no arrays: vectors are scalar variables with structured names, 1-based,
`theta[1]`, `u[2]`, `D_hat[1,2]` (row, column).  Parameter names are the keys of the TOML
files (`K_D`, `reference.kind`, `joint.K`, `rigid.m`, `measurement.quantum`), so an error
message of the library names the FMU variable.  Units are declared in `<UnitDefinitions>` in
Modelica syntax (`N.m/rad`, `kg.m2`, `rad/s2`) with their SI base exponents.  Text settings
with a fixed set of values are Integer codes (`velocity`: 1 = measured, 2 = estimated;
`reference.kind`: 1 = sinusoid, 2 = quintic, 3 = external; `disturbance.kind`: 1 = none, ...).
Structural choices (n, and beta of the Fourier basis) are fixed per built FMU and shown as
constants.  Every parameter is `fixed`: the FMU builds the library object from the
parameters in `fmi2ExitInitializationMode`; a value set later is ignored with an error
message.

## Timing (what a master must do to reproduce `fjedr.sim.loop.simulate`)

`fjedr.sim.loop.simulate` is the in-process oracle: at t_k = k Ts it measures the plant state
x_k (sensor sample k), computes the command u_k = controller(t_k, y_k) and holds it over
[t_k, t_k+1] (zero-order hold, `sat(u_k)` applied, `phi(t_k)` held).  The FMUs implement
exactly that with these rules:

- **Plant**: the outputs at a communication point t are those of the state at t: after
  initialisation the state x0 (parameters `x0.*`), after `fmi2DoStep(t, dt)` the state at
  t + dt.  `theta[i]`, `theta_m[i]` are the measured angles (sensor model of the TOML:
  noise, quantisation) with sample index **k = round(t / Ts)** (output `sample`), the same
  index `simulate` uses for x_k.  `fmi2DoStep(t, dt)` integrates over [t, t + dt] with the
  inputs set before the call held: `u` (saturated to ±`joint.u_max` inside, eq. 4) and
  `phi` + built-in disturbance at t.  A step within 1e-9 Ts of Ts is taken as exactly Ts.
- **Controller**: `fmi2DoStep(t, dt)` runs the controller at each sample instant
  t_k = k Ts in [t, t + dt) (t_k computed as k * Ts from the step count) with the inputs
  set before the call, and sets its outputs to the result.  With dt = Ts that is one
  sample: **reading `u` after `fmi2DoStep(t_k, Ts)` gives u_k, computed from the inputs
  at t_k**.  Between sample instants (dt < Ts) the outputs are held.  The outputs have no
  direct feedthrough (`dependencies=""`): they change only in `fmi2DoStep`.

So the master order per macro step k, which reproduces `simulate` bit for bit, is
(Gauss-Seidel, controller first):

```
for k = 0 .. N-1, t_k = k*Ts:
    y_k = plant.get(theta, theta_m [, dtheta])        # state x_k, sample k
    controller.set(y_k); controller.doStep(t_k, Ts)
    u_k = controller.get(u)
    plant.set(u = u_k);  plant.doStep(t_k, Ts)        # x_k -> x_k+1
```

Row k of a result (time t_k) then holds the plant outputs at t_k and the u_k read after the
controller's step at t_k, as in `simulate`.  A **Jacobi** master (all FMUs step, then values
are exchanged once after all have stepped) applies u_k
over [t_k+1, t_k+2]: one sample of extra delay.  No FMU design can avoid that with one
exchange per step, because u_k depends on y_k, which exists only after the plant's step
ending at t_k; such a master reproduces `simulate` with a one-sample transport delay on u.

What the hosts do (each measured against `simulate` in the tests):

| host | stepping order | loop delay | test |
|---|---|---|---|
| `fjedr cosim` (fmpy), default | Gauss-Seidel, controller first | as `simulate` (bit for bit) | `tests/fmi/test_cosim.py` |
| `fjedr cosim --order jacobi` | Jacobi | one sample more: `simulate(delay=1)` | `tests/fmi/test_cosim.py` |
| the C host of `tests/chost/` | Gauss-Seidel, controller first | as `simulate` (bit for bit) | `tests/fmi/test_c_host.py` |
| libcosim (`libcosimpy`) | Jacobi (all FMUs step in parallel) | one sample more | `tests/fmi/test_independent_masters.py` |
| `fmucontainer` container FMU | sequential or parallel, as built | as `simulate` / one sample more | `tests/fmi/test_independent_masters.py` |
| `ecos` | Jacobi | one sample more | not tested here (needs libtbb) |
| Simulink / Dymola / OpenModelica | the block execution order | as `simulate` if the controller block runs first, else one sample more | not tested here |

With `fmpy simulate` the controller FMU alone behaves the same way: the inputs of the CSV
row at t are set before `doStep(t, Ts)`, and the output row recorded at t + Ts is the command
computed from them; the row at the start time shows the start values (zeros).

```
fmpy simulate build/fmu/fjedr_controller_n1.fmu --input-file in.csv --output-interval 0.01 \\
    --stop-time 2 --output-file out.csv
```

`in.csv` has a `time` column and the input columns (`theta[1]`, `theta_m[1]`, ...); always pass
`--output-interval` equal to Ts (without it fmpy enlarges the step until there are at most
1000 steps).  The matrix outputs `D_hat[i,j]`, `C_hat[i,j]` have a comma in their names: the
header of fmpy's output CSV quotes them, but `fmpy.util.read_csv` splits at every comma, so
read such files with a CSV reader that honours quotes or pass `--output-variables`.

## Use in a Simulink-like tool

- Import the controller FMU as a co-simulation block with **sample time Ts** (parameter
  `Ts`, default 0.01 s); set the same Ts on the plant block (or use a faster plant step,
  the controller then holds its command between samples).
- Wire plant `theta[i]` -> controller `theta[i]`, plant `theta_m[i]` -> controller
  `theta_m[i]`, controller `u[i]` -> plant (or amplifier) `u[i]`.  For the measured-velocity
  variant set `velocity = 1` and wire `dtheta[i]`; for an external trajectory set
  `reference.kind = 3` and wire `theta_d[i]`, `dtheta_d[i]`, `ddtheta_d[i]`.
- The controller block must execute before the plant block in each sample (the order
  above).  If the tool steps the plant first, or feeds the controller output to the plant
  only at the next sample, the loop has one sample more delay than `simulate`; fix the
  execution order (block priorities) where the tool allows it.
- Set the gains (`K_D`, `Kb_hat`, `alpha`, `Lambda`, `Q_*`, `sigma_*`), `omega`,
  `u_max`, `r`, `Ts`, the differentiator time constants `tau_v`, `tau_md` and the reference
  as block parameters; condition (28) of the paper is checked at initialisation.

## What a host needs (a tested recipe per host family)

pythonfmu FMUs embed CPython: the FMU runs its Python code in the interpreter of a Python
host, or starts one.  The FMU carries its Python code (`fjedr`, the thin wrapper,
pythonfmu's runtime) and `models/` in `resources/`, but not numpy/scipy (nor `pin` for the
URDF arm): the interpreter must have them.  `pythonfmu deploy -f X.fmu` installs the FMU's
`resources/requirements.txt` into the Python that runs the command.

On Linux, `binaries/linux64/<id>.so` is a small native loader (`fmu_src/fjedr_fmi_loader.c`,
compiled by the build) in front of pythonfmu's binary (`<id>_pythonfmu.so`).  It loads
libpython with `RTLD_GLOBAL` unless the process already has it (so **no `LD_PRELOAD`**),
starts the interpreter, forwards every FMI call, turns what the FMU logs into the status
of the call (below), checks serialized states and the GUID, and prevents the abort at
exit of pythonfmu 0.7.0 (below).  The libpython it loads is, in this order: the file named
by `FJEDR_LIBPYTHON`, the libpython of the interpreter that built the FMU, the soname
(`libpython3.X.so.1.0`) on the library search path.

- **Python hosts** (fmpy, libcosimpy, `fjedr cosim`): nothing more; the host's interpreter
  is used.  Tested by every FMU test (`tests/build/test_fmu_*.py`, `tests/fmi/test_cosim.py`).
- **C/C++ hosts on Linux** (OMSimulator, ecos, your own master): make numpy/scipy
  importable, nothing else:

  ```
  export PYTHONPATH=$(python3 -c 'import site; print(site.getsitepackages()[0])')   # e.g. a venv's site-packages
  export FJEDR_LIBPYTHON=/path/to/libpython3.11.so.1.0   # only if the FMU was built on another machine
  ```

  `.pth` files of that folder are read by the FMU (the `pin` wheel is found only through
  `cmeel.pth`).  Tested by `tests/fmi/test_c_host.py`: a C99 host (`tests/chost/fjedr_host.c`,
  dlopen + the FMI 2.0 calls, every status checked) runs every shipped loop with exactly
  this environment, reproduces `fjedr.sim.loop.simulate` bit for bit, terminates, frees and
  exits 0, also with both FMUs freed and loaded again in one process.
- **Simulink-like tools on Linux** (Simulink's FMU Import block, Dymola, OpenModelica,
  Amesim): they are C/C++ hosts; start the tool from a shell with the `PYTHONPATH` above
  (and `FJEDR_LIBPYTHON` if needed).  Set the block's sample time to Ts and the execution
  order of the previous section.
- **Windows** (Simulink, Dymola, ...): the FMU ships `binaries/win64/<id>.dll`, pythonfmu's
  binary **without** the loader: the directory holding `python3X.dll` of a matching CPython
  3 must be on `PATH` (or next to the host executable), `PYTHONHOME` set to that Python
  and `PYTHONPATH` to its site-packages, with numpy/scipy installed (`pythonfmu deploy`).
  There, refusals are logged with status error but pythonfmu's own status is returned
  (`fmi2ExitInitializationMode` and `fmi2SetFMUstate` return fmi2OK, a refused
  `fmi2DoStep` fmi2Discard); check the log, or use the Linux binaries for a status-driven
  host.  (Not tested here: no Windows host on this machine.)
- Several fjedr FMUs in one process share one interpreter: the first FMU loaded provides
  the `fjedr` package and the thin wrapper modules for all (each FMU script and class has a
  unique name, so any combination can be instantiated together).  FMUs from different
  builds warn when this happens; rebuild them together.

**The abort at exit (fixed).**  A C host that had loaded a plant FMU aborted after
`fmi2FreeInstance` had returned, at `exit` (`free(): corrupted unsorted chunks` in
libgfortran's `close_units`, bundled with scipy).  valgrind shows the cause in pythonfmu
0.7.0: it keeps the interpreter handle in a static `std::shared_ptr` and releases it twice
at exit, by the C++ static destructor (which frees the shared control block) and by its ELF
destructor `finalizePythonInterpreter`, which then decrements counters inside the freed
block; those writes hit glibc's free-list pointers and the next `free` at exit aborts.
The loader registers an exit handler that runs before both and empties the handle, and
it owns the interpreter, so nothing is finalised twice (the interpreter is not finalised
at exit, as in a host that embeds Python and exits).

## Status codes, FMU state, reset, errors

Every failure is reported by the call where it happens, with a log message naming the
variable (messages reach the host only if it instantiated the FMU with logging on; the
return status does not depend on that):

| failure | call | status |
|---|---|---|
| parameter out of range, condition (28), unknown code | `fmi2ExitInitializationMode` (and every later `fmi2DoStep`) | fmi2Error |
| non-finite input (NaN, ±Inf) | the `fmi2DoStep` that would use it (state unchanged) | fmi2Error |
| negative or non-finite step, step of more than `MAX_SAMPLES_PER_STEP` = 100000 samples Ts (e.g. `doStep(0, 1e9)`, or Ts = 1e-300 then `doStep(0, 0.01)`) | `fmi2DoStep` (refused at once, state unchanged) | fmi2Error |
| bytes that are not a state of this FMU (random, truncated, another FMU, another n, other layout version, CRC mismatch) | `fmi2DeSerializeFMUstate` | fmi2Error |
| a well-formed state that does not fit (wrong shapes) | `fmi2SetFMUstate` (applied all or nothing: nothing changes) | fmi2Error |
| unknown value reference, wrong type | `fmi2Get*` / `fmi2Set*` | fmi2Error |
| setting an output, a constant or a fixed parameter after initialisation | `fmi2Set*` (value ignored) | fmi2Error |
| illegal call sequence (`fmi2DoStep` before initialisation, `fmi2ExitInitializationMode` twice, `fmi2Terminate` before initialisation) | that call (ignored) | fmi2Error |
| a GUID of another build | `fmi2Instantiate` | NULL |
| several samples in one step (inputs held) | `fmi2DoStep` (once) | fmi2Warning |

A refused call leaves the instance usable (an FMI 2.0 host may retry from a saved state).
On Linux the loader gives these statuses: every call returns the worse of pythonfmu's
status and the worst status the FMU logged during the call.  With logging off, messages
are not kept: the Python-side queue is drained after every call and capped at
`LOG_QUEUE_MAX` = 200 entries if a host never drains it.  `tests/fmi/test_fmu_status.py`
checks every row from fmpy and from the C host; `tests/fmi/test_fuzz_fmi.py` runs random legal
and illegal call sequences on every FMU against this table (`FJEDR_FUZZ_EXAMPLES=500` for a
longer run than CI's 12 per FMU).

- The plant outputs are declared `initial="exact"` with the start values of the default
  initial state (x0 = 0); with other `x0.*` parameters they take the values of that state
  at `fmi2ExitInitializationMode`.
- `canGetAndSetFMUstate` and `canSerializeFMUstate` are true.  The state is the whole
  internal state as JSON (no pickle): parameters, inputs, outputs and the controller state
  (`FatController.get_state()`: weights, differentiator memories, sample counter), or the
  plant state vector, time and sample counter.  Serialized, it is one header line
  `FJEDR-FMU-STATE <version> <modelIdentifier> <CRC-32> <length>` and the JSON
  (`fjedr.fmi.fmu_state`).  Restoring it continues bit-identically; a state with other
  parameters rebuilds the library object first.
- `fmi2Reset` returns to the state after instantiation (parameters at their start values);
  a new initialisation then reproduces the first run.
- The GUID is a content hash (SHA-256) of the modelDescription.xml without its `guid` and
  `generationDateAndTime` and of every file in `resources/`: the same sources build the
  same GUID, any change to a variable, a start value, a bundled module or a model file a
  new one (`fjedr.build.fmu_build.content_guid`).
- Nothing raised inside the Python code escapes into pythonfmu (that would be `fmi2Fatal`
  and destroy the instance): the host process survives every bad input.

## Reference (generated from each modelDescription.xml, fjedr {version})
"""
