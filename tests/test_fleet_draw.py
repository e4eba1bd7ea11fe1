"""The random fleet's generator: every draw is a physical vehicle the onboard can fly, the same seed
gives the same fleet, and the distribution covers its documented ranges (docs/fleet.md)."""
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from harness.fleet.draw import (GYRO_NOISE_MAX, LAYOUTS, MASS_RANGE, MOTOR_GAIN_RANGE, MOTOR_T_RANGE, Parts,
                                motor_gains,
                                _hover_shares, airframe_text, draw_fleet, draw_vehicle, rotor_layout)
from onboard.airframe import loads_airframe
from onboard.control.allocation import Allocator
from sim.airframe import allocation_matrix
from sim.rigid_body import GRAVITY, inertia_tensor
from sim.vehicle_file import load_vehicle_text


def _check_physical(seed, index):
    v = draw_vehicle(seed, index)
    config = load_vehicle_text(v.text, source=v.draw["name"])   # the sim's own validation passes
    tensor = inertia_tensor(config.inertia, config.products)
    principal = np.linalg.eigvalsh(tensor)
    assert principal.min() > 0.0, "inertia not positive definite"
    a, b, c = principal
    for x, y, z in ((a, b, c), (b, c, a), (c, a, b)):
        assert x + y >= z * (1.0 - 1e-9), f"triangle inequality broken: {principal}"
    assert MASS_RANGE[0] <= config.mass <= MASS_RANGE[1]
    # the true thrust-to-weight with the true per-motor gains
    af = config.airframe
    gains = config.motors.gains or (config.motors.gain,) * len(af.rotors)
    full = sum(af.kn * (k * af.max_speed) ** 2 for k in gains)
    assert full / (config.mass * GRAVITY) >= 1.5
    # every rotor can carry its share of the level hover about the true CoM, with margin
    amat = allocation_matrix(af.rotors, af.kn, af.km, config.com)
    n2, *_ = np.linalg.lstsq(amat, np.array([0.0, 0.0, 0.0, config.mass * GRAVITY]), rcond=None)
    for n_sq, k in zip(n2, gains):
        assert 0.0 < n_sq <= (k * af.max_speed) ** 2 / 1.5
    # the rotor discs do not overlap
    hubs = [r.position for r in af.rotors]
    spacing = min(math.dist(p, q) for i, p in enumerate(hubs) for q in hubs[i + 1:])
    assert 2.0 * config.aero.rotor_radius <= spacing
    # the onboard's own allocation, from the [airframe] table alone, realises the hover thrust it
    # needs (the weakest gain makes it command more) with 5 % of m g l of roll and pitch torque and
    # 5 % of m g km of yaw torque on top, every rotor within 0 .. max_speed
    airframe = loads_airframe(airframe_text(v))
    alloc = Allocator(airframe)
    thrust = config.mass * GRAVITY / min(gains) ** 2
    arm = max(math.hypot(r[0], r[1]) for r in airframe.rotors)
    torques = (0.05 * config.mass * GRAVITY * arm,) * 2 + (0.05 * config.mass * GRAVITY * airframe.km,)
    for axis in range(3):
        for sign in (1.0, -1.0):
            wrench = [0.0, 0.0, 0.0]
            wrench[axis] = sign * torques[axis]
            speeds = alloc.allocate(*wrench, thrust)
            assert not alloc.saturated, f"{v.draw['name']}: cannot add torque {wrench} at hover"
            assert all(0.0 <= n <= airframe.max_speed for n in speeds)
            got = alloc.wrench(speeds)
            assert got[axis] == pytest.approx(wrench[axis], rel=1e-6, abs=1e-12)
            assert got[3] == pytest.approx(thrust, rel=1e-9)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(min_value=0, max_value=2**31 - 1), index=st.integers(min_value=0, max_value=500))
def test_every_draw_is_physical_and_flyable(seed, index):
    _check_physical(seed, index)


def test_the_fleets_of_the_shown_seeds_are_physical():
    for seed in (1, 2):
        for index in range(40):
            _check_physical(seed, index)


def test_the_same_seed_gives_the_same_fleet_and_a_bigger_fleet_starts_with_it():
    a = [v.text for v in draw_fleet(8, 7)]
    assert a == [v.text for v in draw_fleet(8, 7)]
    assert a[:5] == [v.text for v in draw_fleet(5, 7)]
    assert a != [v.text for v in draw_fleet(8, 8)]
    assert len(set(a)) == 8


def test_the_distribution_covers_its_ranges():
    draws = [v.draw for v in draw_fleet(300, 3)]
    assert {d["layout"] for d in draws} == set(LAYOUTS)
    assert sum(d["esc"] for d in draws) == 150                      # ESC telemetry on for half
    assert all((d["esc_rate_hz"] > 0) == d["esc"] for d in draws)
    assert all(10.0 <= d["esc_rate_hz"] <= 250.0 for d in draws if d["esc"])
    masses = [d["mass"] for d in draws]
    assert min(masses) < 0.25 and max(masses) > 4.0
    taus = [d["motor_tau"] for d in draws]
    assert MOTOR_T_RANGE[0] <= min(taus) < 0.007 and 0.08 < max(taus) <= MOTOR_T_RANGE[1]
    gains = [d["motor_gain"] for d in draws if d["esc"]]
    assert MOTOR_GAIN_RANGE[0] <= min(gains) < 0.82 and 1.08 < max(gains) <= MOTOR_GAIN_RANGE[1]
    # without ESC telemetry the common gain is folded into kn (docs/fleet.md): kn is the motors'
    # mean thrust constant, the realised gains' mean square is 1, the spread stays
    for d in draws:
        if not d["esc"]:
            gains = motor_gains(d["motor_gain"], d["motor_gain_spread"], d["spread_seed"], d["rotors"])
            assert sum(k * k for k in gains) / len(gains) == pytest.approx(1.0, abs=1e-12)
            assert 0.9 < d["motor_gain"] < 1.1
    assert all(0.0 <= d["motor_tau_spread"] <= 0.1 and 0.0 <= d["motor_gain_spread"] <= 0.1 for d in draws)
    noise = [d["gyro_noise"] for d in draws]
    assert min(noise) < 0.001 and 0.019 < max(noise) <= GYRO_NOISE_MAX
    assert all(d["gyro_quantization"] > 0 and d["aero"] for d in draws)
    offsets = [d["com_offset_pct_of_arm"] for d in draws]
    assert max(offsets) <= 2.0 and max(offsets) > 1.8
    tw = [d["thrust_to_weight"] for d in draws]
    assert min(tw) >= 1.6 and max(tw) <= 3.0


def test_the_drawn_com_offset_is_the_vehicles_and_the_inertia_follows_mass_and_size():
    for v in draw_fleet(60, 4):
        com = v.com
        assert math.hypot(com[0], com[1]) <= 0.02 * v.draw["arm_length"] * (1 + 1e-9)
        assert 100.0 * math.hypot(com[0], com[1]) / v.draw["arm_length"] == \
            pytest.approx(v.draw["com_offset_pct_of_arm"], rel=1e-6, abs=1e-9)
        assert com[2] > 0.0                  # the battery hangs below the rotor plane
        # J ~ m l^2: the radius of gyration about z is a fraction of the arm
        k_z = math.sqrt(v.inertia[2] / v.draw["mass"]) / v.draw["arm_length"]
        assert 0.3 < k_z < 1.0


def test_parts_match_closed_forms():
    box = Parts()
    box.box(2.0, (0.0, 0.0, 0.0), (0.3, 0.2, 0.1))
    m, c, j = box.properties()
    assert j[0][0] == pytest.approx(2.0 * (0.2**2 + 0.1**2) / 12)
    assert j[2][2] == pytest.approx(2.0 * (0.3**2 + 0.2**2) / 12)
    # a rod from the origin along x: J_yy about its end m L^2 / 3, about its centre m L^2 / 12
    rod = Parts()
    rod.rod(0.6, (0.0, 0.0, 0.0), (0.5, 0.0, 0.0))
    m, c, j = rod.properties()
    assert c == pytest.approx([0.25, 0.0, 0.0])
    assert j[1][1] == pytest.approx(0.6 * 0.5**2 / 12) and j[0][0] == pytest.approx(0.0, abs=1e-15)
    # two point masses: the parallel axis theorem and a product of inertia J_xz = -sum m x z about the CoM
    pts = Parts()
    pts.point(1.0, (0.1, 0.0, 0.2))
    pts.point(1.0, (-0.1, 0.0, -0.2))
    m, c, j = pts.properties()
    assert c == pytest.approx([0.0, 0.0, 0.0])
    assert j[1][1] == pytest.approx(2 * (0.1**2 + 0.2**2))
    assert j[0][2] == pytest.approx(-2 * 0.1 * 0.2)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_hover_shares_are_the_minimum_norm_allocation(layout):
    rotors, _ = rotor_layout(layout, 0.2)
    com = (0.003, -0.002, 0.0)
    shares = _hover_shares(rotors, com)
    from sim.airframe import Rotor
    amat = allocation_matrix([Rotor((x, y, 0.0), s) for x, y, s in rotors], 1.0, 1.0, com)
    ref, *_ = np.linalg.lstsq(amat, np.array([0.0, 0.0, 0.0, 1.0]), rcond=None)
    assert shares == pytest.approx(list(ref), rel=1e-9, abs=1e-12)
    assert all(s > 0 for s in shares)


def test_the_onboard_is_told_the_airframe_only():
    for v in draw_fleet(10, 5):
        table = tomllib.loads(airframe_text(v))
        assert set(table) == {"airframe"}
        assert set(table["airframe"]) <= {"name", "kn", "km", "max_speed", "min_speed", "geometry",
                                          "arm_length", "rotor"}
        assert tomllib.loads(v.text)["airframe"] == table["airframe"]
