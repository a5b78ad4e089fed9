"""Fuzzing with hypothesis: hostile archives, parameter files and command lines.

Properties: the process survives (no exception escapes but the documented ones), a
refusal is one line ``fjedr: error: ...`` with exit 2, and nothing is written outside
the test's folder.

Examples per test: the ``ci`` profile (default, bounded for CI) or the ``long`` one with
``FJEDR_FUZZ=long`` (``FJEDR_FUZZ=long python -m pytest -q tests/test_fuzz_files.py``,
about 20 minutes on 2 cores).
"""
from __future__ import annotations

import os
import tomllib
import warnings
import zipfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_run import run_cli
from fjedr.core.params import MODELS_DIR, ParamError
from fjedr.core.safezip import extract
from fjedr.fmi.ssp import read_ssd

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
settings.register_profile("long", max_examples=1000, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
FUZZ = settings.get_profile("long" if os.environ.get("FJEDR_FUZZ") == "long" else "ci")


def assert_ok_or_one_line_error(rc, err):
    assert rc in (0, 2), (rc, err)
    assert "Traceback" not in err
    if rc == 2:
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("fjedr: error: "), err


def snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# ------------------------------------------------------------------------------------------- archives
NAME_PARTS = st.sampled_from(["..", ".", "", "a", "resources", "SystemStructure.ssd", "x.fmu", "C:", "/",
                              "\\", "..\\..", "b\x00c", "/tmp", "~", "é"])
MEMBER_NAMES = st.lists(NAME_PARTS, min_size=1, max_size=5).map("/".join)


@FUZZ
@given(names=st.lists(MEMBER_NAMES, min_size=1, max_size=6),
       data=st.lists(st.binary(max_size=64), min_size=6, max_size=6))
def test_hostile_archives_never_write_outside(names, data, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("arch")
    (tmp / "inner" / "deeper").mkdir(parents=True)
    archive = tmp / "inner" / "deeper" / "hostile.ssp"
    with zipfile.ZipFile(archive, "w") as z, warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # zipfile warns about duplicate names: part of the attack
        for name, blob in zip(names, data):
            z.writestr(zipfile.ZipInfo(name), blob)
    before = snapshot(tmp)
    dest = tmp / "inner" / "deeper" / "out"
    try:
        extract(archive, dest)
    except ParamError:  # ArchiveError, LimitError: refused with a message
        pass
    else:
        for p in dest.rglob("*"):
            assert dest.resolve() in p.resolve().parents
    after = snapshot(tmp)
    assert {p for p in after - before if not p.startswith(os.path.join("inner", "deeper", "out"))} == set()
    try:
        read_ssd(archive)
    except ParamError:  # SspError, ArchiveError, LimitError
        pass


# ------------------------------------------------------------------------------------------- parameter files
SHIPPED = tomllib.loads((MODELS_DIR / "single_link_rig.toml").read_text())
KEYS = [("rigid", k) for k in SHIPPED["rigid"]] + [("joint", k) for k in SHIPPED["joint"]] + \
       [("measurement", k) for k in SHIPPED.get("measurement", {"noise_std": 0})] + [("n",), ("name",)]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300, 1e300]),
    st.integers(min_value=-2**70, max_value=2**70),
    st.text(max_size=8), st.booleans(),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=3),
    st.lists(st.sampled_from([0.0, 1e308, 1e-300, -1.0]), min_size=1, max_size=2),
)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def plant_text(edits) -> str:
    data = {"rigid": dict(SHIPPED["rigid"]), "joint": dict(SHIPPED["joint"]),
            "measurement": dict(SHIPPED.get("measurement", {}))}
    top = {"name": SHIPPED["name"], "n": SHIPPED["n"]}
    for key, value in edits:
        if len(key) == 1:
            top[key[0]] = value
        else:
            data[key[0]][key[1]] = value
    lines = [f"{k} = {toml_value(v)}" for k, v in top.items()]
    for table, entries in data.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in entries.items()]
    return "\n".join(lines) + "\n"


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(KEYS), VALUES), min_size=1, max_size=3))
def test_hostile_plant_files(edits, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("plant")
    plant = tmp / "plant.toml"
    plant.write_text(plant_text(edits))
    before = snapshot(tmp)
    rc, _, err = run_cli(["simulate", "--plant", str(plant), "--stop-time", "0.05", "--out", str(tmp / "o")], capsys)
    assert_ok_or_one_line_error(rc, err)
    new = snapshot(tmp) - before
    assert all(p.startswith("o") for p in new)
    if rc == 0:
        assert {"o/result.csv", "o/summary.json"} <= new


@FUZZ
@given(blob=st.binary(max_size=256))
def test_random_bytes_as_a_plant_file(blob, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("bytes")
    (tmp / "p.toml").write_bytes(blob)
    rc, _, err = run_cli(["simulate", "--plant", str(tmp / "p.toml"), "--stop-time", "0.05",
                          "--out", str(tmp / "o")], capsys)
    assert rc == 2 and not (tmp / "o").exists()
    assert_ok_or_one_line_error(rc, err)


# ------------------------------------------------------------------------------------------- command lines
NUMBERS = st.sampled_from(["0.01", "0.05", "0.015", "1e-9", "1e9", "0", "-1", "nan", "inf", "abc", "", "1e-300",
                           "0.003", "1e308"])


@FUZZ
@given(ts=NUMBERS, stop=NUMBERS, plant=st.sampled_from(["single_link_rig", "", "nope", "/dev/zero", "/", "."]),
       controller=st.sampled_from(["baseline", "fat", "paper", "", "/dev/null", "nope.toml"]))
def test_hostile_command_lines(ts, stop, plant, controller, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("cli")
    rc, _, err = run_cli(["simulate", "--ts", ts, "--stop-time", stop, "--plant", plant, "--controller", controller,
                          "--out", str(tmp / "o")], capsys)
    assert_ok_or_one_line_error(rc, err)
    assert set(snapshot(tmp)) <= {"o", "o/result.csv", "o/summary.json"}
