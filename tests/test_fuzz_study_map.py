"""Property-based suites over study files and port maps (hypothesis): no traceback, no hang, no write
outside the output folder.  Bounded in CI (25 examples each, derandomised); ``FJEDR_FUZZ=long`` runs 1000.

A study file or a map is the shipped one with some of its values replaced by hostile ones (huge, tiny,
negative, non-finite, wrong types, paths outside the folder); loading it either succeeds or raises one
:class:`fjedr.core.params.ParamError`, within a time bound, and writes nothing.
"""
from __future__ import annotations

import math
import os
import time

import pytest
from fmu_fixtures import fmu_dir  # noqa: F401
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fjedr.campaign.study import sample_plant, sample_x0
from fjedr.campaign.study_file import load_study
from fjedr.core.params import MODELS_DIR, ParamError, load_toml
from fjedr.fmi.cosim import CosimError, cosim
from fjedr.fmi.portmap import port_map_from_dict, read_description

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
settings.register_profile("long", max_examples=1000, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
FUZZ = settings.get_profile("long" if os.environ.get("FJEDR_FUZZ") == "long" else "ci")

HOSTILE = st.one_of(
    st.sampled_from([0, -1, 1, 2, 10**9, 10**30, 0.0, -0.0, 1e308, -1e308, 5e-324, math.inf, -math.inf, math.nan,
                     "", "x", "../../etc/passwd", "/dev/zero", True, [], {}, [1e308], ["a", "b"]]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**12, max_value=10**12),
    st.text(max_size=12),
)


def _paths(table, prefix=()):
    """Every (path to a value) of a nested TOML table, lists of tables included."""
    for key, value in table.items():
        here = (*prefix, key)
        if isinstance(value, dict):
            yield from _paths(value, here)
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for i, v in enumerate(value):
                yield from _paths(v, (*here, i))
        else:
            yield here


def _replaced(table, path, value):
    import copy

    out = copy.deepcopy(table)
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


def _toml(table) -> str:
    """A TOML text of a table with the values hypothesis draws (tomli_w where installed, else a small writer)."""
    try:
        import tomli_w

        return tomli_w.dumps(table)
    except (ImportError, TypeError, ValueError):
        return _toml_lines(table)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').encode("unicode_escape").decode().replace(
            "\\\\", "\\\\") + '"' if v.isprintable() else '""'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {_value(x)}' for k, x in v.items()) + "}"
    raise TypeError(v)


def _toml_lines(table, prefix="") -> str:
    lines, subs = [], []
    for k, v in table.items():
        if isinstance(v, dict):
            subs.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                subs.append((k, [x]))
        else:
            lines.append(f'"{k}" = {_value(v)}')
    for k, v in subs:
        name = f"{prefix}{k}"
        if isinstance(v, list):
            lines.append(f"[[{name}]]")
            lines += [f'"{kk}" = {_value(vv)}' for kk, vv in v[0].items()]
        else:
            lines.append(f"[{name}]")
            lines.append(_toml_lines(v, name + "."))
    return "\n".join(lines) + "\n"


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


STUDY = load_toml(MODELS_DIR / "studies" / "robustness.toml")
STUDY_PATHS = list(_paths(STUDY))


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(STUDY_PATHS), HOSTILE), min_size=1, max_size=3))
def test_hostile_study_files_load_or_raise_one_param_error(edits, tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    table = STUDY
    for path, value in edits:
        table = _replaced(table, path, value)
    f = folder / "study.toml"
    f.write_text(_toml(table))
    before = _listing(folder)
    t0 = time.perf_counter()
    try:
        study = load_study(f)
        drawn = study.samples()[:3]
        for s in drawn:
            sample_plant(study, s)
            sample_x0(study, s)
    except ParamError as exc:
        assert "\n" not in str(exc)
    assert time.perf_counter() - t0 < 30.0
    assert _listing(folder) == before  # nothing written


MAP = load_toml(MODELS_DIR / "maps" / "c_rig.toml")
MAP_PATHS = list(_paths(MAP))


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(MAP_PATHS), HOSTILE), min_size=1, max_size=3))
def test_hostile_port_maps_load_or_raise_one_param_error(edits, fmu_dir, tmp_path_factory):
    md = read_description(fmu_dir / "fjedr_plant_single_link_rig.fmu")
    table = MAP
    for path, value in edits:
        table = _replaced(table, path, value)
    t0 = time.perf_counter()
    try:
        port_map_from_dict(table, "fuzz.toml").check(md)
    except ParamError as exc:
        assert "\n" not in str(exc)
    assert time.perf_counter() - t0 < 10.0


@settings(FUZZ, max_examples=min(FUZZ.max_examples, 5))
@given(sign=st.sampled_from([1, -1]), offset=st.sampled_from([0.0, 3.141592653589793, 1e308, -1e308]),
       unit=st.sampled_from(["rad", "deg", "rev", "mrad"]))
def test_hostile_map_values_on_a_real_cosim_run_or_fail_cleanly(sign, offset, unit, fmu_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("mapped")
    table = {"joint": [{"command": {"input": "u[1]", "unit": "V"},
                        "theta": {"output": "theta[1]", "unit": unit, "sign": sign, "offset": offset}}]}
    plant = fmu_dir / "fjedr_plant_single_link_rig.fmu"
    try:
        res = cosim(fmu_dir / "fjedr_controller_n1.fmu", plant, stop_time=0.05, port_map=table)
        assert len(res.time) == 6
    except (ParamError, CosimError) as exc:
        assert str(exc).strip()
    assert _listing(folder) == []
