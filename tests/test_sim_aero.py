"""Rotor and body aerodynamics (sim/aero.py) against closed forms: roll and yaw damping decay
rates, the thrust change of a rotor at a known axial inflow, rotor drag on a translating vehicle,
body drag, and the defaults' blade-element / momentum formulas and their scaling with size."""
import math

import numpy as np
import pytest

from sim.aero import AIR_DENSITY, default_coefficients, default_radius
from sim.rigid_body import GRAVITY
from sim.vehicle import Vehicle
from sim.vehicle_file import load_vehicle, load_vehicle_text

HB_TEXT = open(load_vehicle("hummingbird").source).read()


def hb_with(aero: str, extra: str = ""):
    """The Hummingbird (quad-plus, l = 0.17 m) with an [aero] table."""
    return load_vehicle_text(HB_TEXT + extra + "\n[aero]\n" + aero)


def decay_rate(samples, dt):
    """Least-squares slope of log|x| against time (1/s, positive for a decay)."""
    t = np.arange(len(samples)) * dt
    slope, _ = np.polyfit(t, np.log(np.abs(samples)), 1)
    return -slope


def test_roll_rate_decays_at_the_inflow_damping_over_jxx():
    # GIVEN the Hummingbird on the test stand, rotors held at hover speed (thrust-neutral torques),
    # rolling at 1 rad/s, with the inflow term on (rotor drag on too: no lever arm in roll, rz = 0)
    c = hb_with("rotor_radius = 0.1016\n")
    v = Vehicle(c, rotational_only=True, hovering=True, rates=(1.0, 0.0, 0.0))
    u = v.hover_controls()
    n = v.hover_speeds()
    # D = sum_i c_a n_i r_y,i^2: only rotors 2 and 4 (y = +-0.17 m) have a lever arm in roll
    d_x = sum(c.aero.inflow_thrust * ni * r.position[1] ** 2 for ni, r in zip(n, c.airframe.rotors))
    assert d_x == pytest.approx(v.aero.damping(n)[0], rel=1e-12)
    expected = d_x / c.inertia[0]
    # WHEN it rolls freely for 2 s
    p = []
    for _ in range(2000):
        v.step(u, 0.001)
        p.append(v.rates[0])
    # THEN p(t) = p0 exp(-D t / Jxx): the fitted decay rate within 2 %, no other axis excited
    assert decay_rate(p, 0.001) == pytest.approx(expected, rel=0.02)
    assert p[-1] == pytest.approx(math.exp(-expected * 2.0), rel=0.02)
    assert expected > 0.3  # a real decay (~0.64 /s here), not a rounding effect
    assert max(abs(v.rates[1]), abs(v.rates[2])) < 1e-9


def test_without_aero_the_roll_rate_does_not_decay():
    v = Vehicle(load_vehicle("hummingbird"), rotational_only=True, hovering=True, rates=(1.0, 0.0, 0.0))
    u = v.hover_controls()
    for _ in range(1000):
        v.step(u, 0.001)
    assert v.rates[0] == pytest.approx(1.0, abs=1e-9)


def test_yaw_rate_decays_at_the_rotor_drag_damping_over_jzz():
    # GIVEN yawing at 2 rad/s with only rotor drag (inflow term 0): each hub moves in-plane at r wz
    c = hb_with("rotor_drag = 1.0e-4\ninflow_thrust = 0.0\n")
    v = Vehicle(c, rotational_only=True, hovering=True, rates=(0.0, 0.0, 2.0))
    u = v.hover_controls()
    n = v.hover_speeds()
    d_z = sum(1.0e-4 * ni * (r.position[0] ** 2 + r.position[1] ** 2) for ni, r in zip(n, c.airframe.rotors))
    expected = d_z / c.inertia[2]
    r = []
    for _ in range(2000):
        v.step(u, 0.001)
        r.append(v.rates[2])
    # THEN r(t) = r0 exp(-D_z t / Jzz) within 2 %
    assert decay_rate(r, 0.001) == pytest.approx(expected, rel=0.02)
    assert expected > 0.3  # ~0.38 /s


def test_thrust_change_of_a_rotor_at_a_known_axial_inflow():
    # GIVEN the test stand (the velocity is frozen, so the inflow is known exactly): descending at
    # 1.5 m/s, level, no rotation, body drag off
    c = hb_with("inflow_thrust = 2.0e-4\nrotor_drag = 0.0\nbody_drag_quadratic = [0.0, 0.0, 0.0]\n")
    v = Vehicle(c, rotational_only=True, hovering=True, velocity=(0.0, 0.0, 1.5))
    n = v.hover_speeds()
    # WHEN one step is taken at hover speeds
    v.step(v.hover_controls(), 0.001)
    # THEN each rotor's thrust grows by c_a n v_axial (descending: more thrust), no torque
    fx, fy, fz = v.aero.force
    assert fz == pytest.approx(-sum(2.0e-4 * ni * 1.5 for ni in n), rel=1e-12)
    assert (fx, fy) == (0.0, 0.0)
    np.testing.assert_allclose(v.aero.torque, 0.0, atol=1e-15)


def test_climbing_vehicle_loses_thrust_and_decelerates_as_the_formula_says():
    # GIVEN a free vehicle at hover speeds climbing at 2 m/s, inflow term only
    c = hb_with("inflow_thrust = 2.0e-4\nrotor_drag = 0.0\nbody_drag_quadratic = [0.0, 0.0, 0.0]\n")
    v = Vehicle(c, hovering=True, position=(0.0, 0.0, -5.0), velocity=(0.0, 0.0, -2.0))
    n = v.hover_speeds()
    v.step(v.hover_controls(), 0.001)
    # THEN a_z = g - (m g + sum c_a n v_axial) / m with v_axial = -2 m/s: it slows its climb
    expected = GRAVITY - (c.mass * GRAVITY + sum(2.0e-4 * ni * -2.0 for ni in n)) / c.mass
    assert v.acceleration[2] == pytest.approx(expected, rel=1e-9)
    assert v.acceleration[2] > 0.5


def test_rotor_drag_on_a_vehicle_translating_at_known_speed():
    # GIVEN the test stand moving forward-right at (3, -1) m/s, rotor drag only
    c = hb_with("rotor_drag = 1.0e-4\ninflow_thrust = 0.0\nbody_drag_quadratic = [0.0, 0.0, 0.0]\n")
    v = Vehicle(c, rotational_only=True, hovering=True, velocity=(3.0, -1.0, 0.0))
    n = v.hover_speeds()
    v.step(v.hover_controls(), 0.001)
    # THEN F = -c_d sum(n_i) v_perp, and no torque (hubs in the CoM's plane)
    s = sum(n)
    np.testing.assert_allclose(v.aero.force, (-1.0e-4 * s * 3.0, 1.0e-4 * s * 1.0, 0.0), rtol=1e-12)
    np.testing.assert_allclose(v.aero.torque, 0.0, atol=1e-15)


def test_rotor_drag_above_the_com_pitches_a_forward_flying_vehicle_nose_up():
    # GIVEN the CoM 5 cm below the rotor plane (hubs at r_z = -0.05 m), flying forward at 4 m/s
    c = load_vehicle_text(HB_TEXT.replace("inertia = [5.6e-3, 5.6e-3, 8.9e-3]",
                                          "inertia = [5.6e-3, 5.6e-3, 8.9e-3]\ncom = [0.0, 0.0, 0.05]")
                          + "\n[aero]\nrotor_drag = 1.0e-4\ninflow_thrust = 0.0\nbody_drag_quadratic = [0.0, 0.0, 0.0]\n")
    v = Vehicle(c, rotational_only=True, hovering=True, velocity=(4.0, 0.0, 0.0))
    n = v.hover_speeds()
    v.step(v.hover_controls(), 0.001)
    # THEN M = r_z F_x = (-0.05)(-c_d sum n 4) > 0 (nose up)
    assert v.aero.torque[1] == pytest.approx(0.05 * 1.0e-4 * sum(n) * 4.0, rel=1e-12)


def test_body_drag_linear_and_quadratic():
    c = hb_with("rotor_drag = 0.0\ninflow_thrust = 0.0\nbody_drag_linear = [0.1, 0.2, 0.3]\n"
                "body_drag_quadratic = [0.01, 0.02, 0.03]\n")
    v = Vehicle(c, rotational_only=True, hovering=True, velocity=(2.0, 0.0, -1.0))
    v.step(v.hover_controls(), 0.001)
    sp = math.sqrt(5.0)
    np.testing.assert_allclose(v.aero.force, (-(0.1 + 0.01 * sp) * 2.0, 0.0, (0.3 + 0.03 * sp) * 1.0), rtol=1e-12)


def test_wind_is_airspeed_and_body_axes_follow_the_attitude():
    # GIVEN a vehicle at rest yawed 90 deg (nose east) in a 5 m/s wind from the north (blowing south)
    from sim.rigid_body import quat_from_euler
    c = hb_with("rotor_drag = 0.0\ninflow_thrust = 0.0\nbody_drag_linear = [0.1, 0.2, 0.0]\n"
                "body_drag_quadratic = [0.0, 0.0, 0.0]\nwind = [-5.0, 0.0, 0.0]\n")
    v = Vehicle(c, rotational_only=True, hovering=True, quaternion=quat_from_euler(0.0, 0.0, math.pi / 2))
    v.step(v.hover_controls(), 0.001)
    # THEN the airspeed is 5 m/s north, which is body -y (body y points south, right of the nose):
    # v_b = R^T (v - wind) = (0, -5, 0), drag -0.2 * (-5) = +1 N along body y
    np.testing.assert_allclose(v.aero.force, (0.0, 1.0, 0.0), atol=1e-12)


def test_disabled_aero_table_changes_nothing():
    plain = Vehicle(load_vehicle("hummingbird"), hovering=True, position=(0, 0, -2), rates=(0.5, -0.2, 0.3))
    off = Vehicle(hb_with("enabled = false\nrotor_drag = 1.0\n"), hovering=True, position=(0, 0, -2),
                  rates=(0.5, -0.2, 0.3))
    assert off.aero is None
    u = plain.hover_controls()
    for _ in range(300):
        plain.step(u, 0.001)
        off.step(u, 0.001)
    assert plain.state == off.state


# -- the defaults ---------------------------------------------------------------------------------

def test_default_inflow_coefficient_is_blade_element_momentum_theory():
    # GIVEN a rotor of radius R, thrust constant kn
    r, kn = 0.1, 8.0e-6
    d = default_coefficients(r, kn, 1000.0)
    a = math.pi * r * r
    ct = kn / (AIR_DENSITY * a * r * r)
    lam = math.sqrt(ct / 2.0)
    sa = 0.1 * 5.7
    # THEN dT/dv_c = rho A n R dC_T/dlambda_c with dC_T/dlambda_c = -2 sigma a lambda_h / (16 lambda_h + sigma a)
    n = 300.0
    dtdv = AIR_DENSITY * a * n * r * (-2.0 * sa * lam / (16.0 * lam + sa))
    assert -d["inflow_thrust"] * n == pytest.approx(dtdv, rel=1e-12)
    # and it is bounded by the momentum-theory limit T / v_h (stiff blades)
    t, v_h = kn * n * n, n * math.sqrt(kn / (2.0 * AIR_DENSITY * a))
    assert d["inflow_thrust"] * n < t / v_h
    assert default_coefficients(r, kn, 1000.0, solidity=1e3)["inflow_thrust"] * n == pytest.approx(t / v_h, rel=1e-3)


def test_default_inflow_coefficient_by_finite_difference_of_bet_and_momentum():
    # GIVEN BET thrust C_T(theta, lambda) and momentum inflow solved at a climb speed, at fixed n and pitch
    r, kn, rho = 0.12, 1.2e-5, AIR_DENSITY
    d = default_coefficients(r, kn, 900.0)
    a, sa, n = math.pi * r * r, 0.1 * 5.7, 400.0
    theta = d["theta"]

    def thrust(v_c):
        lc = v_c / (n * r)
        li = d["lambda_h"]
        for _ in range(200):  # C_T(BET) = 2 lambda_i (lambda_c + lambda_i) by fixed-point iteration
            ct = sa / 2.0 * (theta / 3.0 - (lc + li) / 2.0)
            li = 0.5 * li + 0.5 * (-lc / 2.0 + math.sqrt(lc * lc / 4.0 + ct / 2.0))
        return sa / 2.0 * (theta / 3.0 - (lc + li) / 2.0) * rho * a * (n * r) ** 2

    assert thrust(0.0) == pytest.approx(kn * n * n, rel=1e-9)  # theta reproduces kn at hover
    slope = (thrust(0.01) - thrust(-0.01)) / 0.02
    # THEN the thrust falls with climb speed at c_a n
    assert slope == pytest.approx(-d["inflow_thrust"] * n, rel=1e-3)


def test_defaults_scale_with_rotor_size():
    # GIVEN rotors at the same thrust coefficient: kn scales as R^4
    small, large = default_coefficients(0.05, 8e-6 / 16, 2000.0), default_coefficients(0.1, 8e-6, 1000.0)
    # THEN c_a scales as sqrt(A kn) ~ R^3 and c_d as R^3 (rho pi R^3 at fixed C_T)
    assert large["inflow_thrust"] / small["inflow_thrust"] == pytest.approx(8.0, rel=1e-9)
    assert large["rotor_drag"] / small["rotor_drag"] == pytest.approx(8.0, rel=1e-9)
    assert large["ct"] == pytest.approx(small["ct"], rel=1e-12)


def test_default_radius_from_kn_is_capped_by_hub_spacing_and_tip_speed():
    assert default_radius(8.39e-6, 1000.0) == pytest.approx((8.39e-6 / (0.015 * AIR_DENSITY * math.pi)) ** 0.25)
    assert default_radius(8.39e-6, 1000.0, hub_spacing=0.2) == pytest.approx(0.095)
    assert default_radius(8.39e-6, 5000.0) == pytest.approx(0.7 * 340.0 / 5000.0)


def test_enabled_with_no_numbers_gives_the_defaults_and_numbers_override():
    c = hb_with("enabled = true\n")
    r = c.aero.rotor_radius
    d = default_coefficients(r, c.airframe.kn, c.airframe.max_speed, span=2 * (0.17 + r))
    assert (c.aero.rotor_drag, c.aero.inflow_thrust, c.aero.flapping) == (d["rotor_drag"], d["inflow_thrust"], 0.0)
    assert c.aero.body_drag_quadratic == d["body_drag_quadratic"]
    assert 0.05 < r < 0.15
    c2 = hb_with("rotor_drag = 3.0e-5\n")
    assert c2.aero.rotor_drag == 3.0e-5 and c2.aero.inflow_thrust == d["inflow_thrust"]


def test_flapping_adds_to_the_in_plane_coefficient():
    c = hb_with("rotor_radius = 0.1\nrotor_drag = 1.0e-5\nflapping = 0.5\ninflow_thrust = 0.0\n"
                "body_drag_quadratic = [0.0, 0.0, 0.0]\n")
    v = Vehicle(c, rotational_only=True, hovering=True, velocity=(2.0, 0.0, 0.0))
    n = v.hover_speeds()
    v.step(v.hover_controls(), 0.001)
    # the tilted thrust kn n^2 a1, a1 = 0.5 v / (n R), in-plane: 0.5 kn n v / R per rotor
    expected = -sum(1.0e-5 * ni * 2.0 + c.airframe.kn * ni * ni * 0.5 * 2.0 / (ni * 0.1) for ni in n)
    assert v.aero.force[0] == pytest.approx(expected, rel=1e-12)


def test_quad_aero_hovers_with_its_aero_on():
    v = Vehicle(load_vehicle("quad_aero"), hovering=True, position=(0.0, 0.0, -5.0))
    assert v.aero is not None
    u = v.hover_controls()
    for _ in range(2000):
        v.step(u, 0.001)
    np.testing.assert_allclose(v.position, (0.0, 0.0, -5.0), atol=1e-9)
    # and its roll damping is substantial: Jxx / D_x about 1 s
    d = v.aero.damping(v.hover_speeds())
    assert 0.5 < v.config.inertia[0] / d[0] < 2.0
