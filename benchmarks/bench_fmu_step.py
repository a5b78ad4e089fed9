"""Cost of one co-simulation step of the controller FMU, as a ratio to an empty pass-through FMU.

    python benchmarks/bench_fmu_step.py [--fmu-dir build/fmu] [--steps 2000] [--rounds 7]
    python benchmarks/bench_fmu_step.py --fmu-dir build/fmu --soak 1000000


For n = 1 and n = 3 joints, one step is ``setReal(inputs) + doStep(t_k, Ts) +
getReal(outputs)`` on an fmpy ``FMU2Slave``, timed for

* ``fjedr_controller_n<k>.fmu`` (built by ``build_fmu.py``; built into a temporary
  directory if ``--fmu-dir`` does not hold it), and
* a pass-through PythonFMU FMU built here, with the same number of inputs and
  outputs, whose ``do_step`` only copies inputs to outputs, behind the same native
  loader as the fjedr FMUs: the per-step floor of any PythonFMU FMU under fmpy (FMI
  call, loader, Python entry, variable getters/setters).

Two I/O patterns: "loop" sets the inputs a closed loop connects (theta, theta_m)
and reads u; "all" sets every input and reads every output (what ``fjedr cosim``
records).  Both FMUs are timed alternately in the same run, ``--rounds`` times
``--steps`` steps each; the medians are compared.  The in-process
``FatController.step`` + ``diagnostics`` cost is printed for reference.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

TS = 0.01

_PASSTHROUGH = '''\
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

N_IN = {n_in}
N_OUT = {n_out}


class {cls}(Fmi2Slave):
    """Pass-through: output j = input (j mod N_IN) of the last step; nothing else."""

    description = "benchmark floor: {n_in} inputs copied to {n_out} outputs"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._in = [0.0] * N_IN
        self._out = [0.0] * N_OUT
        for j in range(N_IN):
            self.register_variable(Real(f"x[{{j + 1}}]", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda j=j: self._in[j],
                                        setter=lambda v, j=j: self._in.__setitem__(j, v)))
        for j in range(N_OUT):
            self.register_variable(Real(f"y[{{j + 1}}]", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.discrete, initial=Fmi2Initial.exact,
                                        getter=lambda j=j: self._out[j]))

    def do_step(self, current_time, step_size):
        x, y = self._in, self._out
        for j in range(N_OUT):
            y[j] = x[j % N_IN]
        return True
'''


def build_passthrough(n_in: int, n_out: int, out_dir: Path, tag: str) -> Path:
    """A PythonFMU FMU with ``n_in`` inputs ``x[j]`` and ``n_out`` outputs ``y[j]`` (unique module name)."""
    from pythonfmu.builder import FmuBuilder

    from fjedr.build.fmu_build import add_loader

    name = f"fjedr_bench_passthrough_{tag}"
    src = out_dir / f"{name}.py"
    src.write_text(_PASSTHROUGH.format(n_in=n_in, n_out=n_out, cls=name))
    before = list(sys.path)
    try:
        fmu = Path(FmuBuilder.build_FMU(src, dest=out_dir / f"{name}.fmu"))
        add_loader(fmu)  # the same native front as the fjedr FMUs, so the floor includes it too
        return fmu
    finally:
        sys.path[:] = before
        sys.modules.pop(name, None)


class Instance:
    """One initialised FMU2Slave."""

    def __init__(self, path: Path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        from fjedr.fmi.slave import guard_pythonfmu

        self.md = read_model_description(str(path), validate=False)
        self.dir = extract(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        guard_pythonfmu(self.dir)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=path.stem)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.k = 0

    def refs(self, causality: str, names=None) -> list[int]:
        return [v.valueReference for v in self.md.modelVariables
                if v.causality == causality and (names is None or v.name in names)]

    def run(self, steps: int, in_vr: list[int], out_vr: list[int], inputs: np.ndarray) -> float:
        """Seconds per step of setReal + doStep + getReal over ``steps`` steps."""
        fmu, k0 = self.fmu, self.k
        rows = [list(r) for r in inputs[k0:k0 + steps]]
        t0 = time.perf_counter()
        for i, row in enumerate(rows):
            fmu.setReal(in_vr, row)
            fmu.doStep((k0 + i) * TS, TS)
            fmu.getReal(out_vr)
        dt = time.perf_counter() - t0
        self.k += steps
        return dt / steps

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def loop_inputs(total: int, width: int, n: int) -> np.ndarray:
    """Smooth plausible angles (theta, theta_m per joint first), zeros for the other inputs."""
    t = np.arange(total)[:, None] * TS
    j = np.arange(1, n + 1)[None, :]
    theta = 1.0 - 0.5 * np.sin(0.4 * np.pi * t) + 0.05 * j
    x = np.zeros((total, width))
    x[:, :n] = theta
    x[:, n:2 * n] = theta * 1.01
    return x


def library_cost(n: int, steps: int) -> float:
    """Seconds per in-process FatController.step + diagnostics with the FMU's default parameters."""
    from fjedr.core.controller import FatController
    from fjedr.build.fmu_build import controller_defaults

    params, _ = controller_defaults(n)
    ctrl = FatController(params, n, TS)
    x = loop_inputs(steps, 2 * n, n)
    t0 = time.perf_counter()
    for k in range(steps):
        ctrl.step(k * TS, x[k, :n], x[k, n:])
        ctrl.diagnostics()
    return (time.perf_counter() - t0) / steps


def io_counts(fmu: Path) -> tuple[int, int]:
    from fmpy import read_model_description

    md = read_model_description(str(fmu), validate=False)
    return (sum(v.causality == "input" for v in md.modelVariables),
            sum(v.causality == "output" for v in md.modelVariables))


def bench(n: int, controller_fmu: Path, passthrough_fmu: Path, steps: int, rounds: int) -> dict:
    ctrl = Instance(controller_fmu)
    pt = Instance(passthrough_fmu)
    n_in, n_out = len(ctrl.refs("input")), len(ctrl.refs("output"))
    loop_in = [f"theta[{i + 1}]" for i in range(n)] + [f"theta_m[{i + 1}]" for i in range(n)]
    loop_out = [f"u[{i + 1}]" for i in range(n)]
    patterns = {
        # controller: value references in the order of the input columns; pass-through: the first ones
        "loop": ((ctrl.refs("input", loop_in), [ctrl.vars[u].valueReference for u in loop_out]),
                 (pt.refs("input")[:2 * n], pt.refs("output")[:n])),
        "all": ((ctrl.refs("input"), ctrl.refs("output")), (pt.refs("input"), pt.refs("output"))),
    }
    # controller inputs in modelDescription order: theta[1..n], theta_m[1..n], then the others
    total = (rounds * len(patterns) + 1) * steps
    xc = loop_inputs(total, n_in, n)
    out = {"n": n, "inputs": n_in, "outputs": n_out}
    warm = steps // 4 or 1
    for inst, (vr_in, vr_out) in ((ctrl, patterns["all"][0]), (pt, patterns["all"][1])):
        inst.run(warm, vr_in, vr_out, xc)
    for name, ((c_in, c_out), (p_in, p_out)) in patterns.items():
        tc, tp = [], []
        for _ in range(rounds):
            tc.append(ctrl.run(steps, c_in, c_out, xc[:, :len(c_in)]))
            tp.append(pt.run(steps, p_in, p_out, xc[:, :len(p_in)]))
        out[name] = {"controller_us": 1e6 * statistics.median(tc), "passthrough_us": 1e6 * statistics.median(tp)}
        out[name]["ratio"] = out[name]["controller_us"] / out[name]["passthrough_us"]
    out["library_us"] = 1e6 * library_cost(n, steps)
    ctrl.close()
    pt.close()
    return out


def _rss_mb() -> float:
    """Resident set size of this process, MB (Linux /proc)."""
    import os

    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(fmu_dir: Path, steps: int, loop: str = "single_link_rig") -> int:
    """The Gauss-Seidel loop through both FMUs for ``steps`` macro steps: RSS growth and drift.

    RSS is read after a warm-up of ``steps // 10`` steps and then at every tenth of the
    run; afterwards :func:`fjedr.sim.loop.simulate` runs the same loop in-process and the
    link angle and command at those checkpoints are compared (they must be identical).
    """
    from fjedr.core.controller import FatController
    from fjedr.core.params import load_plant
    from fjedr.sim.loop import simulate
    from fjedr.fmi.ssp import bindings_for, fmu_parameter_values, loop_controller_params

    params = loop_controller_params(loop)
    ctrl_path, plant_path = fmu_dir / "fjedr_controller_n1.fmu", fmu_dir / f"fjedr_plant_{loop}.fmu"
    if bindings_for(ctrl_path, fmu_parameter_values(params)):
        raise SystemExit(f"soak: the controller FMU's defaults are not the {loop} preset; pick a loop whose are")
    c, p = Instance(ctrl_path), Instance(plant_path)
    vr = lambda inst, *names: [inst.vars[n].valueReference for n in names]  # noqa: E731
    y_out, y_in = vr(p, "theta[1]", "theta_m[1]"), vr(c, "theta[1]", "theta_m[1]")
    u_out, u_in, th = vr(c, "u[1]"), vr(p, "u[1]"), vr(p, "theta_true[1]")
    tenth = max(1, steps // 10)
    marks, rss = {}, []
    t0 = time.perf_counter()
    for k in range(steps):
        if k % tenth == 0:
            marks[k] = p.fmu.getReal(th)[0]
            if k:
                rss.append(_rss_mb())
        c.fmu.setReal(y_in, p.fmu.getReal(y_out))
        c.fmu.doStep(k * TS, TS)
        u = c.fmu.getReal(u_out)
        p.fmu.setReal(u_in, u)
        p.fmu.doStep(k * TS, TS)
    wall = time.perf_counter() - t0
    c.close()
    p.close()
    ref = simulate(load_plant(loop), FatController(params, 1, TS), stop_time=steps * TS, ts=TS)
    theta_ref = ref.joint("theta", 1)[:, 0]
    drift = max(abs(v - theta_ref[k]) for k, v in marks.items())
    print(f"soak {loop}: {steps} macro steps through fmpy ({wall:.1f} s, {1e6 * wall / steps:.1f} us per step)")
    print(f"RSS after warm-up {rss[0]:.1f} MB, then " + ", ".join(f"{r:.1f}" for r in rss[1:]) +
          f" MB: growth {rss[-1] - rss[0]:+.2f} MB (target < 5 MB)")
    print(f"max |theta_FMU - theta_simulate| at the {len(marks)} checkpoints: {drift:.3g} rad (target 0)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu-dir", default=str(REPO / "build" / "fmu"), help="directory of the controller FMUs")
    ap.add_argument("--steps", type=int, default=2000, help="steps per timed round (default 2000)")
    ap.add_argument("--rounds", type=int, default=7, help="alternating rounds per FMU (default 7)")
    ap.add_argument("--soak", type=int, metavar="STEPS", default=0,
                    help="instead: run the single_link_rig loop through both FMUs for STEPS macro steps and "
                         "report RSS growth and drift against simulate (e.g. 1000000)")
    args = ap.parse_args(argv)
    if args.soak:
        if not (Path(args.fmu_dir) / "fjedr_plant_single_link_rig.fmu").exists():
            raise SystemExit(f"soak: build the FMUs first (python build_fmu.py --out {args.fmu_dir})")
        return soak(Path(args.fmu_dir), args.soak)
    with tempfile.TemporaryDirectory(prefix="fjedr_bench_fmu_") as tmp:
        work = Path(tmp)
        fmu_dir = Path(args.fmu_dir)
        if not all((fmu_dir / f"fjedr_controller_n{n}.fmu").exists() for n in (1, 3)):
            from fjedr.build.fmu_build import build_all

            fmu_dir = work / "fmu"
            build_all(fmu_dir, docs=None, n_values=(1, 3), models=[])
        print(f"fmpy FMU2Slave, Ts = {TS} s, {args.rounds} alternating rounds of {args.steps} steps, medians; "
              f"controller FMUs from {fmu_dir}")
        print(f"{'n':>2} {'I/O':<5} {'in':>3} {'out':>4} {'controller':>11} {'pass-through':>13} {'ratio':>6}"
              f"   in-process FatController.step+diagnostics")
        # build every pass-through FMU before any FMU is loaded: a loaded PythonFMU FMU puts its own
        # resources (with a pythonfmu copy that has no binaries) first on sys.path
        fmus = {n: fmu_dir / f"fjedr_controller_n{n}.fmu" for n in (1, 3)}
        floors = {n: build_passthrough(*io_counts(fmus[n]), work, f"n{n}") for n in (1, 3)}
        for n in (1, 3):
            r = bench(n, fmus[n], floors[n], args.steps, args.rounds)
            for name in ("loop", "all"):
                c = r[name]
                n_i, n_o = (2 * n, n) if name == "loop" else (r["inputs"], r["outputs"])
                print(f"{n:>2} {name:<5} {n_i:>3} {n_o:>4} {c['controller_us']:>8.1f} us {c['passthrough_us']:>10.1f} us "
                      f"{c['ratio']:>5.2f}x   {r['library_us']:.1f} us")
        print("target: ratio <= 1.5x at n = 1")
    return 0


if __name__ == "__main__":
    sys.exit(main())
