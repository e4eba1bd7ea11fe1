"""Vehicle files: the shipped ones load, every class of bad file is refused naming the key."""
import math

import pytest

from sim.rigid_body import GRAVITY, inertia_problem
from sim.vehicle_file import (VehicleFileError, load_vehicle, load_vehicle_text, resolve_vehicle,
                              shipped_vehicles)

BASE = """
[vehicle]
name = "hummingbird"
mass = 0.298
inertia = [5.6e-3, 5.6e-3, 8.9e-3]
[motors]
time_constant = 0.05
gain = 0.9
[sensors]
gyro_noise = 0.0
[airframe]
name = "hummingbird-plus"
kn = 8.39e-6
km = 0.016
max_speed = 1000.0
min_speed = 0.0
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
"""


def refused(text):
    with pytest.raises(VehicleFileError) as e:
        load_vehicle_text(text)
    return e.value


def test_contract_example_loads():
    c = load_vehicle_text(BASE)
    assert c.mass == 0.298 and c.inertia == (5.6e-3, 5.6e-3, 8.9e-3) and c.products == (0, 0, 0)
    assert len(c.airframe.rotors) == 4 and c.airframe.rotors[1].spin == "ccw"
    assert c.motors.gain == 0.9 and c.battery.cells == 3


@pytest.mark.parametrize("name", ["hummingbird", "hexa", "hummingbird_products", "quad_aero", "hexa_untuned"])
def test_shipped_vehicles_load_and_can_hover(name):
    assert name in shipped_vehicles()
    c = load_vehicle(name)
    af = c.airframe
    n_hover = math.sqrt(c.mass * GRAVITY / (len(af.rotors) * af.kn))
    # hover well inside the reachable speed range
    assert 0.2 < n_hover / (c.motors.gain * af.max_speed) < 0.7


def test_hummingbird_uses_thesis_values():
    c = load_vehicle("hummingbird")
    assert c.mass == 0.298 and c.inertia == (5.6e-3, 5.6e-3, 8.9e-3)
    assert (c.motors.time_constant, c.motors.gain, c.airframe.km) == (0.05, 0.9, 0.016)
    # kn is the flight-measured 9.2038e-8 N/RPM^2 (sec. 6.4) in N/(rad/s)^2
    assert c.airframe.kn == pytest.approx(9.2038e-8 * (60 / (2 * math.pi)) ** 2, rel=1e-4)
    assert [r.position for r in c.airframe.rotors] == [(0.17, 0, 0), (0, 0.17, 0), (-0.17, 0, 0), (0, -0.17, 0)]


def test_products_vehicle_has_large_physical_products():
    c = load_vehicle("hummingbird_products")
    jyz, jxz, jxy = c.products
    assert abs(jxy) >= 0.1 * c.inertia[0] and abs(jxz) >= 0.1 * c.inertia[2] and abs(jyz) >= 0.1 * c.inertia[2]
    assert inertia_problem(c.inertia_tensor()) is None


def test_hexa_geometry():
    c = load_vehicle("hexa")
    assert c.airframe.geometry == "hexa_x" and len(c.airframe.rotors) == 6
    assert all(math.hypot(*r.position[:2]) == pytest.approx(0.275) for r in c.airframe.rotors)


def test_resolve_vehicle_accepts_path_and_name(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text(BASE)
    assert load_vehicle(p).name == "hummingbird"
    assert resolve_vehicle("hexa").name == "hexa.toml"
    with pytest.raises(VehicleFileError, match="no vehicle file"):
        resolve_vehicle("no_such_vehicle")


# -- unknown keys -----------------------------------------------------------------------------------
@pytest.mark.parametrize("text, key", [
    (BASE + "\n[extra]\nx = 1\n", "extra"),
    (BASE.replace("mass = 0.298", "mass = 0.298\nmas = 1.0"), "vehicle.mas"),
    (BASE.replace("gain = 0.9", "gain = 0.9\ndelay = 0.01"), "motors.delay"),
    (BASE.replace("gyro_noise = 0.0", "gyro_nosie = 0.0"), "sensors.gyro_nosie"),
    (BASE.replace('spin = "ccw"', 'spin = "ccw"\ntilt = 3.0', 1), "airframe.rotor[1].tilt"),
    (BASE.replace("km = 0.016", "km = 0.016\nkq = 1.0"), "airframe.kq"),
])
def test_unknown_key_is_refused(text, key):
    e = refused(text)
    assert e.key == key and "unknown key" in str(e) and key in str(e)


# -- wrong type -------------------------------------------------------------------------------------
@pytest.mark.parametrize("old, new, key", [
    ("mass = 0.298", 'mass = "heavy"', "vehicle.mass"),
    ("mass = 0.298", "mass = true", "vehicle.mass"),
    ("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", "inertia = 5.6e-3", "vehicle.inertia"),
    ("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", "inertia = [5.6e-3, 5.6e-3]", "vehicle.inertia"),
    ("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", 'inertia = [5.6e-3, "a", 8.9e-3]', "vehicle.inertia"),
    ('spin = "cw"', "spin = 1", "airframe.rotor[0].spin"),
    ('name = "hummingbird"', "name = 3", "vehicle.name"),
    ("gain = 0.9", "gain = [0.9]", "motors.gain"),
])
def test_wrong_type_is_refused(old, new, key):
    e = refused(BASE.replace(old, new, 1))
    assert e.key == key and key in str(e) and "must be" in str(e)


def test_wrong_type_of_integer_key():
    e = refused(BASE + "\n[battery]\ncells = 3.5\n")
    assert e.key == "battery.cells" and "integer" in str(e)


# -- missing ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("line, key", [
    ("mass = 0.298\n", "vehicle.mass"),
    ("inertia = [5.6e-3, 5.6e-3, 8.9e-3]\n", "vehicle.inertia"),
    ("time_constant = 0.05\n", "motors.time_constant"),
    ("kn = 8.39e-6\n", "airframe.kn"),
    ("max_speed = 1000.0\n", "airframe.max_speed"),
    ("min_speed = 0.0\n", "airframe.min_speed"),
    ('name = "hummingbird-plus"\n', "airframe.name"),
    ('spin = "cw"\n', "airframe.rotor[0].spin"),
])
def test_missing_required_value_is_refused(line, key):
    e = refused(BASE.replace(line, "", 1))
    assert e.key == key and "missing" in str(e)


def test_missing_section_and_rotors_are_refused():
    assert refused(BASE.replace("[motors]\ntime_constant = 0.05\ngain = 0.9\n", "")).key == "motors"
    no_rotors = BASE.split("[[airframe.rotor]]")[0]
    assert refused(no_rotors).key == "airframe.rotor"


# -- out of range -----------------------------------------------------------------------------------
@pytest.mark.parametrize("old, new, key, fragment", [
    ("mass = 0.298", "mass = -1", "vehicle.mass", "must be > 0 kg, got -1"),
    ("mass = 0.298", "mass = nan", "vehicle.mass", "finite"),
    ("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", "inertia = [5.6e-3, 0.0, 8.9e-3]", "vehicle.inertia", "> 0"),
    ("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", "inertia = [2e-3, 2e-3, 8.9e-3]", "vehicle.inertia", "triangle"),
    ("time_constant = 0.05", "time_constant = 0.0", "motors.time_constant", "> 0 s"),
    ("gain = 0.9", "gain = -0.9", "motors.gain", "> 0"),
    ("gyro_noise = 0.0", "gyro_noise = -0.1", "sensors.gyro_noise", ">= 0 rad/s"),
    ("kn = 8.39e-6", "kn = 0", "airframe.kn", "> 0"),
    ("km = 0.016", "km = -0.016", "airframe.km", "> 0"),
    ("max_speed = 1000.0", "max_speed = -5.0", "airframe.max_speed", "> 0"),
    ("min_speed = 0.0", "min_speed = 1000.0", "airframe.max_speed", "min_speed"),
    ("min_speed = 0.0", "min_speed = -1.0", "airframe.min_speed", ">= 0"),
    ('spin = "cw"', 'spin = "clockwise"', "airframe.rotor[0].spin", '"cw", "ccw"'),
    ("position = [0.17, 0.0, 0.0]", "position = [0.17, inf, 0.0]", "airframe.rotor[0].position", "finite"),
])
def test_out_of_range_value_is_refused(old, new, key, fragment):
    e = refused(BASE.replace(old, new, 1))
    assert e.key == key and fragment in str(e)


def test_products_that_break_positive_definiteness_are_refused():
    e = refused(BASE.replace("inertia = [5.6e-3, 5.6e-3, 8.9e-3]",
                             "inertia = [5.6e-3, 5.6e-3, 8.9e-3]\nproducts = [0.0, 0.0, 6e-3]"))
    assert e.key == "vehicle.products"


def test_battery_ranges():
    assert refused(BASE + "\n[battery]\ncells = 0\n").key == "battery.cells"
    assert refused(BASE + "\n[battery]\ncapacity_mah = -5.0\n").key == "battery.capacity_mah"
    assert refused(BASE + "\n[battery]\ninitial_charge = 1.5\n").key == "battery.initial_charge"


def test_degenerate_rotor_layout_is_refused():
    # all rotors on the x axis: no roll authority
    text = BASE.replace("position = [0.0, 0.17, 0.0]", "position = [0.3, 0.0, 0.0]")
    text = text.replace("position = [0.0, -0.17, 0.0]", "position = [-0.3, 0.0, 0.0]")
    e = refused(text)
    assert e.key == "airframe.rotor" and "rank" in str(e)


def test_geometry_alternative_and_conflicts():
    head = BASE.split("[[airframe.rotor]]")[0]
    c = load_vehicle_text(head + 'geometry = "quad_x"\narm_length = 0.2\n')
    assert [r.spin for r in c.airframe.rotors] == ["ccw", "ccw", "cw", "cw"]
    assert refused(head + 'geometry = "quad_x"\n').key == "airframe.arm_length"
    assert refused(head + 'geometry = "octo"\narm_length = 0.2\n').key == "airframe.geometry"
    assert refused(BASE.replace("min_speed = 0.0", 'min_speed = 0.0\ngeometry = "quad_plus"\narm_length = 0.2')
                   ).key == "airframe.geometry"


def test_toml_syntax_error_is_refused():
    assert "TOML" in str(refused(BASE + "\n[vehicle\n"))


# -- payload events ---------------------------------------------------------------------------------
def test_payload_events_parse_in_time_order():
    text = BASE + """
[[payload]]
time = 4.0
action = "drop"
mass = 0.05
[[payload]]
time = 2.0
action = "pickup"
mass = 0.05
inertia = [1e-5, 1e-5, 1e-5]
offset = [0.0, 0.0, 0.05]
"""
    c = load_vehicle_text(text)
    assert [(p.time, p.action) for p in c.payload] == [(2.0, "pickup"), (4.0, "drop")]


@pytest.mark.parametrize("body, key", [
    ('time = 1.0\naction = "throw"\nmass = 0.1\n', "payload[0].action"),
    ('time = -1.0\naction = "pickup"\nmass = 0.1\n', "payload[0].time"),
    ('time = 1.0\naction = "pickup"\nmass = 0.0\n', "payload[0].mass"),
    ('action = "pickup"\nmass = 0.1\n', "payload[0].time"),
    ('time = 1.0\naction = "drop"\nmass = 0.5\n', "payload[0].mass"),
    ('time = 1.0\naction = "pickup"\nmass = 0.1\ncolour = "red"\n', "payload[0].colour"),
])
def test_bad_payload_event_is_refused(body, key):
    assert refused(BASE + "\n[[payload]]\n" + body).key == key


# -- the optional effects: [aero], motor dead time and spread, gyro chain, ESC rate, CoM -------------
@pytest.mark.parametrize("text, key", [
    (BASE + "\n[aero]\nrotor_dag = 1.0\n", "aero.rotor_dag"),
    (BASE.replace("gain = 0.9", "gain = 0.9\ndeadtime = 0.01"), "motors.deadtime"),
    (BASE.replace("gyro_noise = 0.0", "gyro_noise = 0.0\nesc_rate = 50.0"), "sensors.esc_rate"),
    (BASE.replace("mass = 0.298", "mass = 0.298\ncog = [0.0, 0.0, 0.0]"), "vehicle.cog"),
])
def test_unknown_keys_of_the_new_tables_are_refused(text, key):
    e = refused(text)
    assert e.key == key and "unknown key" in str(e)


@pytest.mark.parametrize("old, new, key, words", [
    ("gain = 0.9", "gain = 0.9\ndead_time = -0.01", "motors.dead_time", "must be >= 0"),
    ("gain = 0.9", "gain = 0.9\ndead_time = 2.0", "motors.dead_time", "must be <= 1"),
    ("gain = 0.9", "gain = 0.9\ngains = [0.9, 0.9, 0.9]", "motors.gains", "one value per rotor (4), got 3"),
    ("gain = 0.9", "gain = 0.9\ngains = [0.9, 0.9, 3.0, 0.9]", "motors.gains", "element 2 must be <= 2"),
    ("gain = 0.9", "gain = 0.9\ntime_constants = []", "motors.time_constants", "empty"),
    ("gain = 0.9", "gain = 0.9\ngains = [0.9, 0.9, 0.9, 0.9]\ngain_spread = 0.1", "motors.gain_spread", "not both"),
    ("gain = 0.9", "gain = 0.9\ntime_constant_spread = 1.5", "motors.time_constant_spread", "must be <= 0.9"),
    ("gain = 0.9", "gain = 1.9\ngain_spread = 0.5\nspread_seed = 1", "motors.gain_spread", "must stay <= 2"),
    ("gain = 0.9", "gain = 0.9\nspread_seed = -1", "motors.spread_seed", "must be >= 0"),
    ("gyro_noise = 0.0", "gyro_noise = 0.0\nesc_rate_hz = -1.0", "sensors.esc_rate_hz", "must be >= 0"),
    ("gyro_noise = 0.0", "gyro_noise = 0.0\nesc_rate_hz = 5000.0", "sensors.esc_rate_hz", "must be <= 4000"),
    ("gyro_noise = 0.0", "gyro_noise = 0.0\ngyro_lowpass_hz = -5.0", "sensors.gyro_lowpass_hz", "must be >= 0"),
    ("gyro_noise = 0.0", "gyro_noise = 0.0\ngyro_delay = 0.5", "sensors.gyro_delay", "must be <= 0.1"),
    ("mass = 0.298", "mass = 0.298\ncom = [0.0, 0.0]", "vehicle.com", "array of 3 numbers"),
    ("mass = 0.298", "mass = 0.298\ncom = [0.0, 0.0, 2.0]", "vehicle.com", "within +-1"),
    ("mass = 0.298", "mass = 0.298\ncom = [0.0, 0.3, 0.0]", "vehicle.com", "negative thrust"),
])
def test_bad_values_of_the_new_keys_are_refused_in_one_line(old, new, key, words):
    e = refused(BASE.replace(old, new, 1))
    assert e.key == key and words in str(e) and "\n" not in str(e)


@pytest.mark.parametrize("aero, key, words", [
    ("enabled = 1\n", "aero.enabled", "true or false"),
    ("rotor_radius = 0.0\n", "aero.rotor_radius", "must be > 0"),
    ("rotor_drag = -1e-5\n", "aero.rotor_drag", "must be >= 0"),
    ("inflow_thrust = \"big\"\n", "aero.inflow_thrust", "must be a number"),
    ("body_drag_quadratic = [0.1, 0.1]\n", "aero.body_drag_quadratic", "array of 3 numbers"),
    ("body_drag_linear = [0.1, -0.1, 0.0]\n", "aero.body_drag_linear", "element 1 must be >= 0"),
    ("wind = [0.0, 80.0, 0.0]\n", "aero.wind", "within +-50"),
    ("air_density = 0.0\n", "aero.air_density", "must be > 0"),
])
def test_bad_aero_values_are_refused(aero, key, words):
    e = refused(BASE + "\n[aero]\n" + aero)
    assert e.key == key and words in str(e) and "\n" not in str(e)


def test_files_without_the_new_tables_have_everything_off():
    c = load_vehicle_text(BASE)
    assert c.aero is None and not c.aero_on and c.com == (0.0, 0.0, 0.0)
    assert (c.motors.dead_time, c.motors.time_constants, c.motors.gains) == (0.0, None, None)
    assert (c.sensors.esc_rate_hz, c.sensors.gyro_lowpass_hz, c.sensors.gyro_delay) == (250.0, 0.0, 0.0)


@pytest.mark.parametrize("name", ["quad_aero", "hexa_untuned"])
def test_the_third_party_vehicles_load_as_described(name):
    c = load_vehicle(name)
    if name == "quad_aero":
        assert c.mass == 0.5 and c.inertia == (3.65e-3, 3.68e-3, 7.03e-3) and c.motors.time_constant == 0.005
        assert c.aero_on and c.sensors.esc_rate_hz == 0.0 and c.airframe.geometry == "quad_x"
        assert c.airframe.arm_length == 0.17
    else:
        assert c.mass == 1.23 and c.inertia == (0.0121, 0.0134, 0.0229) and len(c.airframe.rotors) == 6
        assert (c.motors.time_constant, c.motors.gain, c.sensors.gyro_noise) == (0.03, 1.0, 0.004)
        assert (c.airframe.kn, c.airframe.km, c.airframe.max_speed, c.airframe.arm_length) == (1.05e-5, 0.0175, 950.0, 0.25)
        assert c.aero is None


def test_batch_plant_refuses_vehicles_with_effects_it_does_not_model():
    from sim.batch_plant import BatchPlant
    with pytest.raises(ValueError, match=r"does not model \[aero\]"):
        BatchPlant(load_vehicle("quad_aero"), 3)
    text = BASE.replace("gain = 0.9", "gain = 0.9\ndead_time = 0.01").replace(
        "gyro_noise = 0.0", "gyro_noise = 0.0\ngyro_lowpass_hz = 80.0")
    with pytest.raises(ValueError, match="motors.dead_time, sensors.gyro_lowpass_hz"):
        BatchPlant(load_vehicle_text(text), 3)
    BatchPlant(load_vehicle("hexa_untuned"), 3)  # nothing it cannot model
