"""The parameter table, validate(), and MAVProxy-format parameter files."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavparm

from protocol.dialect import mavlink
from protocol.param_client import format_value, load_params, save_params
from protocol.params import PARAMS, ParamDef, ParamErrorCode, by_name, coerce, defaults, float32, index_of, validate

SETTINGS = settings(derandomize=True, deadline=None, max_examples=500)
names = st.sampled_from([p.name for p in PARAMS])
anything = st.one_of(st.floats(), st.integers(-(2**40), 2**40), st.floats(width=32))


def test_table_names_fit_mavlink_and_are_unique():
    assert len({p.name for p in PARAMS}) == len(PARAMS)
    assert all(1 <= len(p.name) <= 16 for p in PARAMS)


def test_table_holds_the_specified_parameters():
    expected = {
        "ARC_K": ("REAL32", -1.0, -1, 100), "ARC_K_TIME": ("REAL32", 0.7, 0.01, 10), "ARC_GAMMA": ("REAL32", 1.0, 0, 1000), "ARC_CTRL": ("INT32", 1, 0, 2),
        "ARC_REF_TAU": ("REAL32", 0.1, 0.005, 5), "ARC_PARAMS": ("INT32", 3, 3, 6), "ARC_MOD": ("INT32", 0, 0, 4),
        "MASS_LAMBDA": ("REAL32", 0.998, 0.9, 1), "MASS_INIT": ("REAL32", 1.0, 0.01, 100),
        "SYSID_THISMAV": ("INT32", 1, 1, 255),
    }
    for name, (ptype, default, lo, hi) in expected.items():
        p = by_name(name)
        assert (p.type, p.default, p.min, p.max) == (ptype, default, lo, hi)
    for name in ("ARC_THR_MIN", "ARC_MOT_TAU", "ARC_DZ", "ARC_SIGMA", "ARC_J_MIN", "ARC_J_MAX", "ARC_JXX_INIT",
                 "ARC_JYY_INIT", "ARC_JZZ_INIT", "ARC_P_RATE", "ARC_ATT_P", "ARC_ALT_P", "ARC_VZ_P", "MASS_R",
                 "MASS_P0", "MASS_MODE", "ARC_FS_LAND_S"):
        assert by_name(name).description


def test_lookup_helpers():
    assert PARAMS[index_of("ARC_GAMMA")].name == "ARC_GAMMA"
    with pytest.raises(KeyError):
        by_name("ARC_NOPE")
    assert defaults()["ARC_CTRL"] == 1 and isinstance(defaults()["ARC_CTRL"], int)


def test_mav_types_are_mavlinks():
    assert by_name("ARC_K").mav_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert by_name("ARC_CTRL").mav_type == mavlink.MAV_PARAM_TYPE_INT32


def test_error_codes_are_mav_param_error():
    for code in ParamErrorCode:
        assert getattr(mavlink, f"MAV_PARAM_ERROR_{code.name}") == code


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(name="A_NAME_LONGER_THAN_16"),
        dict(name="lower"),
        dict(name=""),
        dict(type="FLOAT"),
        dict(default=200.0),
        dict(type="INT32", default=0.5),
    ],
)
def test_malformed_definitions_are_refused(kwargs):
    fields = dict(name="OK", type="REAL32", default=1.0, min=0.0, max=10.0, unit="", description="d") | kwargs
    with pytest.raises(ValueError):
        ParamDef(**fields)


@pytest.mark.parametrize(
    "name, value, code",
    [
        ("ARC_K", 2.5, ParamErrorCode.NO_ERROR),
        ("ARC_K", 100.0, ParamErrorCode.NO_ERROR),
        ("ARC_K", 100.01, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", -1.01, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", math.nan, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", math.inf, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", -math.inf, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_K", "2.5", ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_NOPE", 1.0, ParamErrorCode.DOES_NOT_EXIST),
        ("ARC_CTRL", 2, ParamErrorCode.NO_ERROR),
        ("ARC_CTRL", 2.0, ParamErrorCode.NO_ERROR),
        ("ARC_CTRL", 1.5, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_CTRL", 3, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_PARAMS", 6, ParamErrorCode.NO_ERROR),
        ("ARC_PARAMS", 4, ParamErrorCode.VALUE_OUT_OF_RANGE),
        ("ARC_REF_TAU", float32(0.005), ParamErrorCode.NO_ERROR),  # 0.005 as a GCS sends it, a hair below 0.005
    ],
)
def test_validate(name, value, code):
    ok, got, message = validate(name, value)
    assert (ok, got) == (code == ParamErrorCode.NO_ERROR, code)
    assert ok or name in message


def test_read_only_is_refused_whatever_the_value():
    table = (ParamDef("ARC_VERSION", "INT32", 1, 0, 100, "", "firmware version", read_only=True),)
    assert validate("ARC_VERSION", 1, table)[:2] == (False, ParamErrorCode.READ_ONLY)


@SETTINGS
@given(names, anything)
def test_validate_never_accepts_a_value_outside_the_range_or_non_finite(name, value):
    p = by_name(name)
    ok, code, _ = validate(name, value)
    if ok:
        assert math.isfinite(value)
        if p.type == "INT32":
            assert float(value).is_integer() and p.min <= value <= p.max
        else:  # compared as the float32 that travels in PARAM_SET
            assert float32(p.min) <= float32(value) <= float32(p.max)
            assert p.min <= coerce(p, value) <= p.max or coerce(p, value) in (float32(p.min), float32(p.max))
        assert code == ParamErrorCode.NO_ERROR


@SETTINGS
@given(names, st.floats(0, 1))
def test_validate_accepts_every_value_inside_the_range(name, fraction):
    p = by_name(name)
    value = p.min + fraction * (p.max - p.min)
    if p.type == "INT32":
        value = round(value)
        if p.choices and value not in p.allowed:
            return
    assert validate(name, value)[0]


@SETTINGS
@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_format_value_reads_back_as_the_same_float32(value):
    assert float32(float(format_value(value))) == value


def test_parameter_file_round_trip_and_mavproxy_reads_it(tmp_path):
    # GIVEN values with awkward floats and ints
    values = defaults() | {"ARC_K": float32(2.7), "ARC_J_MIN": float32(3.3e-7), "ARC_CTRL": 2}
    path = tmp_path / "arc.parm"
    # WHEN saved (with the table's docs as comments)
    save_params(path, values, PARAMS)
    # THEN we read back the same numbers, and so does MAVProxy's parameter file reader
    loaded = load_params(path)
    assert {k: coerce(by_name(k), v) for k, v in loaded.items()} == values
    theirs = mavparm.MAVParmDict()
    assert theirs.load(str(path), check=False)
    assert {k: float32(theirs[k]) for k in values} == {k: float32(v) for k, v in values.items()}
    assert "# Nm/(rad/s): Controller gain K" in path.read_text()


def test_parameter_file_in_mavproxy_style_loads(tmp_path):
    path = tmp_path / "mavproxy.parm"
    path.write_text("# saved by MAVProxy\nARC_K            2.500000\nARC_CTRL,2  # comment\n\nSYSID_THISMAV 0x2A\n")
    assert load_params(path) == {"ARC_K": 2.5, "ARC_CTRL": 2.0, "SYSID_THISMAV": 42.0}


@pytest.mark.parametrize("text", ["ARC_K\n", "ARC_K 1 2\n", "ARC_K fast\n"])
def test_bad_parameter_file_lines_name_the_line(tmp_path, text):
    path = tmp_path / "bad.parm"
    path.write_text("# ok\n" + text)
    with pytest.raises(ValueError, match=":2:"):
        load_params(path)
