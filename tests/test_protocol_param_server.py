"""The parameter server as a state machine: messages in, messages out (decoded like received ones)."""
import math

import pytest

from protocol.dialect import mavlink, new_mav
from protocol.param_server import ParamServer, param_id_bytes
from protocol.params import PARAMS, ParamDef, ParamErrorCode, by_name, float32, index_of

GCS = (255, 190)
_gcs_mav = new_mav(*GCS)
_vehicle_mav = new_mav(1, 1)


def received(msg):
    """``msg`` as the vehicle decodes it off the wire from the GCS."""
    return _vehicle_mav.decode(bytearray(msg.pack(_gcs_mav)))


def param_set(name, value, target=(1, 1)):
    return received(mavlink.MAVLink_param_set_message(*target, param_id_bytes(name), value, mavlink.MAV_PARAM_TYPE_REAL32))


def read(name="", index=-1, target=(1, 1)):
    return received(mavlink.MAVLink_param_request_read_message(*target, param_id_bytes(name), index))


def types(out):
    return [m.get_type() for m in out]


def test_request_list_streams_every_parameter_in_paced_batches():
    server = ParamServer()
    assert server.handle(received(mavlink.MAVLink_param_request_list_message(1, 1))) == []
    streamed = []
    while server.streaming:
        batch = server.poll(4)
        assert 1 <= len(batch) <= 4
        streamed += batch
    assert server.poll(4) == []
    assert [m.param_index for m in streamed] == list(range(len(PARAMS)))
    assert [m.param_id for m in streamed] == [p.name for p in PARAMS]
    assert {m.param_count for m in streamed} == {len(PARAMS)}


def test_read_by_name_and_by_index():
    server = ParamServer()
    (by_name_answer,) = server.handle(read("ARC_GAMMA"))
    (by_index_answer,) = server.handle(read("IGNORED", index_of("ARC_CTRL")))
    assert (by_name_answer.param_id, by_name_answer.param_value) == ("ARC_GAMMA", 1.0)
    assert (by_index_answer.param_id, by_index_answer.param_type) == ("ARC_CTRL", mavlink.MAV_PARAM_TYPE_INT32)


@pytest.mark.parametrize("request_msg", [read("ARC_NOPE"), read(index=len(PARAMS))])
def test_read_of_a_missing_parameter_is_a_param_error(request_msg):
    (error,) = ParamServer().handle(request_msg)
    assert error.get_type() == "PARAM_ERROR"
    assert error.error == ParamErrorCode.DOES_NOT_EXIST
    assert (error.target_system, error.target_component) == GCS


def test_accepted_set_stores_float32_value_echoes_it_and_calls_on_set():
    calls = []
    server = ParamServer(on_set=lambda name, value: calls.append((name, value)))
    (echo,) = server.handle(param_set("ARC_K", 2.7))
    assert echo.get_type() == "PARAM_VALUE" and echo.param_value == float32(2.7)
    assert server.values["ARC_K"] == float32(2.7)
    assert calls == [("ARC_K", float32(2.7))]


def test_int32_values_travel_cast_to_float_and_are_stored_as_int():
    server = ParamServer()
    (echo,) = server.handle(param_set("ARC_CTRL", 2.0))
    assert echo.param_value == 2.0 and echo.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert server.values["ARC_CTRL"] == 2 and isinstance(server.values["ARC_CTRL"], int)


@pytest.mark.parametrize(
    "name, value",
    [("ARC_K", 150.0), ("ARC_K", -2.0), ("ARC_K", math.nan), ("ARC_K", math.inf), ("ARC_K", -math.inf),
     ("ARC_CTRL", 1.5), ("ARC_PARAMS", 4.0), ("MASS_LAMBDA", 0.5)],
)
def test_refused_set_echoes_the_unchanged_value_then_param_error(name, value):
    calls = []
    server = ParamServer(on_set=lambda *a: calls.append(a))
    before = dict(server.values)
    echo, error = server.handle(param_set(name, value))
    assert (echo.get_type(), echo.param_id, echo.param_value) == ("PARAM_VALUE", name, float(before[name]))
    assert (error.get_type(), error.param_id, error.param_index) == ("PARAM_ERROR", name, index_of(name))
    assert error.error == ParamErrorCode.VALUE_OUT_OF_RANGE
    assert server.values == before and calls == []


def test_unknown_parameter_set_gets_param_error_only():
    (error,) = ParamServer().handle(param_set("ARC_NOPE", 1.0))
    assert (error.get_type(), error.error, error.param_index) == ("PARAM_ERROR", ParamErrorCode.DOES_NOT_EXIST, -1)


def test_read_only_parameter_refused():
    table = PARAMS + (ParamDef("ARC_VERSION", "INT32", 3, 0, 100, "", "firmware version", read_only=True),)
    server = ParamServer(table)
    echo, error = server.handle(param_set("ARC_VERSION", 4.0))
    assert (echo.param_value, error.error) == (3.0, ParamErrorCode.READ_ONLY)
    assert server.param_count == len(PARAMS) + 1


def test_explain_adds_the_reason_in_words():
    out = ParamServer(explain=True).handle(param_set("ARC_K", 150.0))
    assert types(out) == ["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"]
    assert "ARC_K" in out[2].text and "100" in out[2].text


def test_messages_for_another_system_or_component_are_ignored():
    server = ParamServer(system_id=1, component_id=1)
    assert server.handle(param_set("ARC_K", 2.0, target=(2, 1))) == []
    assert server.handle(param_set("ARC_K", 2.0, target=(1, 5))) == []
    assert types(server.handle(param_set("ARC_K", 2.0, target=(1, 0)))) == ["PARAM_VALUE"]  # 0: all components
    assert server.values["ARC_K"] == 2.0


def test_initial_values_override_defaults_and_are_validated():
    assert ParamServer(values={"ARC_K": 3.0}).values["ARC_K"] == 3.0
    with pytest.raises(ValueError, match="ARC_K"):
        ParamServer(values={"ARC_K": 300.0})
    with pytest.raises(ValueError, match="ARC_NOPE"):
        ParamServer(values={"ARC_NOPE": 1.0})


def test_defaults_are_what_is_served():
    server = ParamServer()
    for p in PARAMS:
        (answer,) = server.handle(read(p.name))
        assert answer.param_value == float32(by_name(p.name).default)
