"""FMU state data: JSON-safe, non-finite floats kept, nothing but JSON accepted."""
import json

import numpy as np
import pytest

from fjedr.fmu_state import StateError, check_header, from_bytes, from_jsonable, header, jsonable, to_bytes


def test_round_trip_keeps_numbers_and_non_finite_values():
    state = {"W": np.arange(6.0).reshape(2, 3), "k": np.int64(7), "flag": np.bool_(True),
             "x": [np.float64(0.1), float("nan"), float("inf"), -float("inf")], "none": None, "s": "text"}
    data = to_bytes(jsonable(state))
    json.loads(data)                                   # strict JSON: no NaN tokens
    back = from_jsonable(from_bytes(data))
    assert back["W"] == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]] and back["k"] == 7 and back["flag"] is True
    assert back["x"][0] == 0.1 and np.isnan(back["x"][1]) and back["x"][2:] == [float("inf"), -float("inf")]
    assert back["none"] is None and back["s"] == "text"


def test_objects_that_are_not_data_are_refused():
    with pytest.raises(TypeError, match="not JSON-safe"):
        jsonable({"f": lambda: 0})


@pytest.mark.parametrize("data", [b"\x80\x04\x95", b"[1, 2]", b"{not json"])
def test_bytes_that_are_not_a_json_object_are_refused(data):
    with pytest.raises(StateError):
        from_bytes(data)


def test_header_names_the_fmu():
    h = header("fjedr_controller_n1", "abc")
    check_header(h, "fjedr_controller_n1")
    with pytest.raises(StateError, match="belongs to FMU"):
        check_header(h, "fjedr_plant_single_link_rig")
    with pytest.raises(StateError, match="version"):
        check_header(dict(h, version=99), "fjedr_controller_n1")
