"""FMI call-sequence fuzzing: random legal and illegal call sequences on every FMU, through fmpy.

hypothesis draws a sequence of FMI calls (mode changes in any order, inputs finite or
not, parameters before and after initialisation, outputs and constants written, unknown
value references read, communication steps that are normal, zero, negative, huge or NaN,
FMU states saved, restored, damaged); each call's status is compared with a small model
of the FMU's contract (docs/fmu.md, "FMU state, reset, errors"):

- a refused call returns fmi2Error (fmpy raises), an accepted one fmi2OK or fmi2Warning;
- mode changes follow FMI 2.0: setupExperiment / enterInitializationMode only after
  instantiation, exitInitializationMode only in initialisation, doStep and terminate
  only after it; reset returns to the instantiated mode with the start values;
- a doStep with a non-finite input, a negative or non-finite step, or more than
  MAX_SAMPLES_PER_STEP samples is refused and changes nothing;
- a state restores the mode and the inputs it was taken with.

The host process survives every sequence.  CI runs ``FJEDR_FUZZ_EXAMPLES`` (default 12)
sequences per FMU; a longer run: ``FJEDR_FUZZ_EXAMPLES=500 pytest tests/fmi/test_fuzz_fmi.py``.
"""
from __future__ import annotations

import math
import os

import pytest
from fmu_fixtures import all_fmu_names, fmu_dir, loaded  # noqa: F401

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

EXAMPLES = int(os.environ.get("FJEDR_FUZZ_EXAMPLES", "12"))
TS = 0.01
STEPS = (TS, TS / 2, 2 * TS, 0.0, -TS, 1e9, math.nan)

CALLS = st.one_of(
    st.just(("setup",)), st.just(("enter",)), st.just(("exit",)), st.just(("terminate",)), st.just(("reset",)),
    st.tuples(st.just("step"), st.sampled_from(STEPS)),
    st.tuples(st.just("input"), st.sampled_from((0.0, 0.3, -2.0, math.nan, math.inf))),
    st.just(("param",)), st.just(("output",)), st.just(("constant",)), st.just(("unknown",)),
    st.just(("get_state",)), st.just(("set_state",)), st.just(("bad_state",)),
)


TRANSITIONS = {
    "setup": ("instantiated", "instantiated", "setupExperiment"),
    "enter": ("instantiated", "initialization", "enterInitializationMode"),
    "exit": ("initialization", "step", "exitInitializationMode"),
    "terminate": ("step", "terminated", "terminate"),
}
"""Mode changes: call -> (the only mode it is allowed in, the mode after it, fmpy method)."""


class Model:
    """What the FMU must answer: its mode, the pending non-finite inputs, the time of the next step."""

    def __init__(self):
        self.mode, self.bad_input, self.t = "instantiated", False, 0.0

    def copy(self):
        m = Model()
        m.mode, m.bad_input, m.t = self.mode, self.bad_input, self.t
        return m


def _first(lf, causality: str, typ: str = "Real"):
    return next(v for v in lf.md.modelVariables if v.causality == causality and v.type == typ)


def _apply(lf, fmu, model: Model, call: tuple, saved: list) -> tuple[bool, bool]:
    """Run one call; returns (accepted by the FMU, accepted by the model)."""
    from fmpy.fmi1 import FMICallException

    kind = call[0]
    expect = True
    try:
        if kind in TRANSITIONS:
            before, after, method = TRANSITIONS[kind]
            expect = model.mode == before
            getattr(fmu, method)()
            if expect:
                model.mode = after
        elif kind == "reset":
            fmu.reset()
            model.__init__()
        elif kind == "step":
            dt = call[1]
            expect = (model.mode == "step" and not model.bad_input and math.isfinite(dt) and 0 <= dt <= 1e5 * TS)
            fmu.doStep(model.t, dt)
            if expect:
                model.t += dt
        elif kind == "input":
            v = _first(lf, "input")
            fmu.setReal([v.valueReference], [call[1]])
            model.bad_input = not math.isfinite(call[1])
        elif kind == "param":
            p = next(v for v in lf.md.modelVariables if v.causality == "parameter" and v.type == "Real"
                     and v.name != "Ts")
            expect = model.mode in ("instantiated", "initialization")
            fmu.setReal([p.valueReference], [float(p.start)])
        elif kind == "output":
            expect = False
            fmu.setReal([_first(lf, "output").valueReference], [1.0])
        elif kind == "constant":
            expect = False
            fmu.setInteger([lf.vr["n"]], [7])
        elif kind == "unknown":
            expect = False
            fmu.getReal([10_000_000])
        elif kind == "get_state":
            saved[:] = [fmu.getFMUstate(), model.copy()]
        elif kind == "set_state":
            if saved:
                fmu.setFMUstate(saved[0])
                back = saved[1].copy()
                model.mode, model.bad_input, model.t = back.mode, back.bad_input, back.t
        elif kind == "bad_state":
            expect = False
            blob = fmu.serializeFMUstate(fmu.getFMUstate()) if model.mode else b""
            fmu.deSerializeFMUstate(blob[: len(blob) // 3])
        return True, expect
    except FMICallException as exc:
        assert exc.status == 3, f"{call}: status {exc.status}, expected fmi2Error for a refusal"
        return False, expect


@pytest.mark.parametrize("name", all_fmu_names())
def test_random_call_sequences_get_the_right_status(fmu_dir, name):
    lf = loaded(fmu_dir, name)

    # most sequences start with the legal initialisation, so that the step-mode rules get exercised too
    prefix = st.sampled_from([(), (("setup",), ("enter",), ("exit",)), (("enter",), ("exit",))])

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(prefix, st.lists(CALLS, min_size=1, max_size=25))
    def run(start, calls):
        calls = list(start) + calls
        fmu = lf.instance("fuzz", init=False)
        model, saved, log = Model(), [], []
        try:
            for call in calls:
                got, want = _apply(lf, fmu, model, call, saved)
                log.append((call, got))
                assert got == want, f"{name}: {call} {'accepted' if got else 'refused'} after {log[:-1]}"
        finally:
            if saved:
                fmu.freeFMUstate(saved[0])
            fmu.freeInstance()
            lf.clear_messages()

    run()
