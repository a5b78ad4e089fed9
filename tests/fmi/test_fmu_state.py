"""FMU state data: JSON-safe, non-finite floats kept; serialized with a checked header, nothing else accepted."""
import json
import zlib

import numpy as np
import pytest

from fjedr.fmi.fmu_state import MAGIC, VERSION, StateError, check_header, from_bytes, from_jsonable, header, jsonable, \
    to_bytes

MODEL = "fjedr_controller_n1"


def _state(**extra):
    return jsonable(dict(header(MODEL, "abc"), **extra))


def test_round_trip_keeps_numbers_and_non_finite_values():
    state = {"W": np.arange(6.0).reshape(2, 3), "k": np.int64(7), "flag": np.bool_(True),
             "x": [np.float64(0.1), float("nan"), float("inf"), -float("inf")], "none": None, "s": "text"}
    data = to_bytes(_state(**state))
    head, payload = data.split(b"\n", 1)
    json.loads(payload)                                # strict JSON: no NaN tokens
    assert head == MAGIC + f"{VERSION} {MODEL} {zlib.crc32(payload):08x} {len(payload)}".encode()
    back = from_jsonable(from_bytes(data, MODEL))
    assert back["W"] == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]] and back["k"] == 7 and back["flag"] is True
    assert back["x"][0] == 0.1 and np.isnan(back["x"][1]) and back["x"][2:] == [float("inf"), -float("inf")]
    assert back["none"] is None and back["s"] == "text"


def test_objects_that_are_not_data_are_refused():
    with pytest.raises(TypeError, match="not JSON-safe"):
        jsonable({"f": lambda: 0})


def _damaged():
    good = to_bytes(_state(x=[1.0, 2.0]))
    flipped = bytearray(good)
    flipped[-3] ^= 0x01
    return {
        "pickle": (b"\x80\x04\x95", "header"),
        "bare json": (b'{"format": "fjedr.fmu-state"}', "header"),
        "random": (bytes(np.random.default_rng(1).integers(0, 256, 200, dtype=np.uint8)), "header"),
        "truncated": (good[:len(good) // 2], "truncated"),
        "padded": (good + b" ", "truncated"),
        "bit flip": (bytes(flipped), "CRC-32"),
        "other FMU": (to_bytes(dict(_state(), model="fjedr_controller_n2")), "belongs to FMU fjedr_controller_n2"),
        "other version": (good.replace(f" {VERSION} ".encode(), b" 1 ", 1), "version 1"),
        "not an object": (MAGIC + f"{VERSION} {MODEL} {zlib.crc32(b'[1]'):08x} 3\n[1]".encode(), "JSON object"),
    }


@pytest.mark.parametrize("case", list(_damaged()))
def test_bytes_that_are_not_a_state_of_this_fmu_are_refused(case):
    data, reason = _damaged()[case]
    with pytest.raises(StateError, match=reason):
        from_bytes(data, MODEL)


def test_header_names_the_fmu():
    h = header(MODEL, "abc")
    check_header(h, MODEL)
    with pytest.raises(StateError, match="belongs to FMU"):
        check_header(h, "fjedr_plant_single_link_rig")
    with pytest.raises(StateError, match="version"):
        check_header(dict(h, version=99), MODEL)
