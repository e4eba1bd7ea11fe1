"""Airframe loading: only the [airframe] table is read, and it is validated."""

import importlib
import math
from pathlib import Path

import pytest

from onboard.airframe import Airframe, AirframeError, geometry_rotors, load_airframe, loads_airframe

VEHICLE_FILE = """
[vehicle]
mass = 0.298
inertia = [0.0035, 0.0035, 0.0065]
secret_of_the_sim = "onboard must not care"

[airframe]
name = "hummingbird"
kn = 5.1978e-6
km = 0.016
max_speed = 900.0
min_speed = 100.0
rotor_inertia = 3.0e-5

[[airframe.rotor]]
position = [0.17, 0.0, 0.0]
spin = "cw"
[[airframe.rotor]]
position = [0.0, 0.17, 0.0]
spin = "ccw"
[[airframe.rotor]]
position = [-0.17, 0.0, 0.0]
spin = "cw"
[[airframe.rotor]]
position = [0.0, -0.17, 0.0]
spin = "ccw"

[motors]
time_constant = 0.05
gain = 0.9
"""

BASE = """
name = "x"
kn = 1e-5
km = 0.02
max_speed = 1000.0
min_speed = 0.0
"""


def test_vehicle_file_reads_only_the_airframe_table(tmp_path):
    # GIVEN a full vehicle file with [vehicle] and [motors] tables the onboard must not use
    path = tmp_path / "hb.toml"
    path.write_text(VEHICLE_FILE)
    # WHEN it is loaded
    af = load_airframe(path)
    # THEN the airframe carries geometry and rotor constants only
    assert isinstance(af, Airframe)
    assert af.name == "hummingbird"
    assert af.kn == 5.1978e-6 and af.km == 0.016
    assert af.max_speed == 900.0 and af.min_speed == 100.0
    assert af.rotor_inertia == 3.0e-5
    assert af.rotors == (
        (0.17, 0.0, 0.0, -1.0),
        (0.0, 0.17, 0.0, 1.0),
        (-0.17, 0.0, 0.0, -1.0),
        (0.0, -0.17, 0.0, 1.0),
    )
    assert not hasattr(af, "mass") and not hasattr(af, "inertia")


def test_explicit_plus_rotors_equal_the_quad_plus_shorthand():
    af = loads_airframe(VEHICLE_FILE)
    assert af.rotors == geometry_rotors("quad_plus", 0.17)


def test_file_with_only_the_table_with_or_without_header(tmp_path):
    text = BASE + 'geometry = "quad_x"\narm_length = 0.25\n'
    bare = tmp_path / "bare.toml"
    bare.write_text(text)
    headed = tmp_path / "headed.toml"
    headed.write_text("[airframe]\n" + text)
    assert load_airframe(bare) == load_airframe(headed)
    assert load_airframe(bare).n_rotors == 4


@pytest.mark.parametrize("geometry,count", [("quad_plus", 4), ("quad_x", 4), ("hexa_x", 6)])
def test_shorthand_geometries_put_every_rotor_at_arm_length(geometry, count):
    af = loads_airframe(BASE + f'geometry = "{geometry}"\narm_length = 0.3\n')
    assert af.n_rotors == count
    for x, y, z, spin in af.rotors:
        assert math.hypot(x, y) == pytest.approx(0.3, abs=1e-12)
        assert z == 0.0
    # balanced yaw: as many cw as ccw rotors
    assert sum(r[3] for r in af.rotors) == 0.0


def test_quad_x_follows_px4_order():
    a = 0.3 / math.sqrt(2.0)
    rotors = geometry_rotors("quad_x", 0.3)
    expected = [(a, a, 1.0), (-a, -a, 1.0), (a, -a, -1.0), (-a, a, -1.0)]
    for (x, y, _z, s), (ex, ey, es) in zip(rotors, expected):
        assert (x, y, s) == pytest.approx((ex, ey, es))


def test_hexa_x_follows_px4_order():
    c = 0.3 * math.cos(math.radians(30.0))
    rotors = geometry_rotors("hexa_x", 0.3)
    expected = [(0, 0.3, -1), (0, -0.3, 1), (c, -0.15, -1), (-c, 0.15, 1), (c, 0.15, 1), (-c, -0.15, -1)]
    for (x, y, _z, s), (ex, ey, es) in zip(rotors, expected):
        assert (x, y, s) == pytest.approx((ex, ey, es), abs=1e-12)


def test_unknown_key_is_refused_by_name():
    with pytest.raises(AirframeError, match="'mass'"):
        loads_airframe("[airframe]\n" + BASE + 'geometry = "quad_x"\narm_length = 0.2\nmass = 1.0\n')


def test_unknown_rotor_key_is_refused_by_name():
    text = "[airframe]\n" + BASE + '[[airframe.rotor]]\nposition = [1, 0, 0]\nspin = "cw"\ntilt = 3\n'
    with pytest.raises(AirframeError, match="'tilt'"):
        loads_airframe(text)


@pytest.mark.parametrize(
    "change,message",
    [
        ("kn = -1.0", "kn"),
        ("km = 0.0", "km"),
        ("min_speed = 1000.0", "min_speed"),
        ("min_speed = -1.0", "min_speed"),
        ("max_speed = true", "max_speed"),
        ('name = ""', "name"),
    ],
)
def test_out_of_range_values_are_refused(change, message):
    key = change.split("=")[0].strip()
    lines = [line for line in BASE.strip().splitlines() if not line.startswith(key + " ")]
    text = "\n".join(lines + [change, 'geometry = "quad_x"', "arm_length = 0.2"])
    with pytest.raises(AirframeError, match=message):
        loads_airframe(text)


def test_missing_key_is_named():
    text = 'name = "x"\nkn = 1e-5\nmax_speed = 1000.0\nmin_speed = 0.0\ngeometry = "quad_x"\narm_length = 0.2\n'
    with pytest.raises(AirframeError, match="'km'"):
        loads_airframe(text)


def test_bad_spin_and_bad_position_are_refused():
    with pytest.raises(AirframeError, match="spin"):
        loads_airframe("[airframe]\n" + BASE + '[[airframe.rotor]]\nposition = [1, 0, 0]\nspin = "left"\n')
    with pytest.raises(AirframeError, match="position"):
        loads_airframe("[airframe]\n" + BASE + '[[airframe.rotor]]\nposition = [1, 0]\nspin = "cw"\n')


def test_rotor_list_and_geometry_together_are_refused():
    text = "[airframe]\n" + BASE + 'geometry = "quad_x"\narm_length = 0.2\n[[airframe.rotor]]\nposition = [1, 0, 0]\nspin = "cw"\n'
    with pytest.raises(AirframeError, match="not both"):
        loads_airframe(text)


def test_unknown_geometry_and_missing_layout_are_refused():
    with pytest.raises(AirframeError, match="octo_v"):
        loads_airframe(BASE + 'geometry = "octo_v"\narm_length = 0.2\n')
    with pytest.raises(AirframeError, match="rotor list"):
        loads_airframe(BASE)


def test_file_without_airframe_table_and_missing_file_raise(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text("[vehicle]\nmass = 1.0\n")
    with pytest.raises(AirframeError, match="no \\[airframe\\] table"):
        load_airframe(path)
    with pytest.raises(AirframeError, match="cannot read"):
        load_airframe(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[airframe\n")
    with pytest.raises(AirframeError, match="not valid TOML"):
        load_airframe(bad)


def test_airframe_is_frozen():
    af = loads_airframe(BASE + 'geometry = "quad_x"\narm_length = 0.2\n')
    with pytest.raises(Exception):
        af.kn = 2.0  # type: ignore[misc]
    assert af.max_rotor_thrust == pytest.approx(1e-5 * 1000.0**2)
    assert af.min_rotor_thrust == 0.0


# -- consistency with the sim (the truth): same shorthand geometries, every vehicle file loads --

SIM_VEHICLES = sorted((Path(__file__).parent.parent / "sim" / "vehicles").glob("*.toml"))


@pytest.mark.parametrize("geometry", ["quad_plus", "quad_x", "hexa_x"])
def test_shorthand_geometries_match_the_sims(geometry):
    sim_airframe = importlib.import_module("sim.airframe")  # a dependency of the test extra: fail, never skip
    ours = geometry_rotors(geometry, 0.23)
    theirs = sim_airframe.build_geometry(geometry, 0.23)
    assert len(ours) == len(theirs)
    for (x, y, z, s), rotor in zip(ours, theirs):
        assert (x, y, z) == pytest.approx(rotor.position, abs=1e-12)
        assert s == rotor.yaw_sign


@pytest.mark.parametrize("path", SIM_VEHICLES, ids=lambda p: p.name)
def test_every_sim_vehicle_file_loads(path):
    af = load_airframe(path)
    assert af.n_rotors >= 4 and af.kn > 0.0
