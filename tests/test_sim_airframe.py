"""Airframes from geometry and the true allocation matrix (thesis fig. 3.1, eq. 3.13)."""
import numpy as np
import pytest

from sim.airframe import Rotor, allocation_matrix, hexa_x, quad_plus, quad_x

KN, KM, L = 8.39e-6, 0.016, 0.17
BUILDERS = [quad_plus, quad_x, hexa_x]


def loads_by_cross_product(rotors, n2):
    """Independent reference: sum of r x F and the reaction torques with numpy."""
    tau = np.zeros(3)
    thrust = 0.0
    for r, s in zip(rotors, n2):
        t = KN * s
        tau += np.cross(np.array(r.position), np.array([0.0, 0.0, -t]))
        tau[2] += (1.0 if r.spin == "ccw" else -1.0) * KM * t
        thrust += t
    return np.array([*tau, thrust])


def test_quad_plus_matches_thesis_eq_3_13():
    a = allocation_matrix(quad_plus(L), KN, KM)
    lk = L * KN
    expected = np.array([[0, -lk, 0, lk],
                         [lk, 0, -lk, 0],
                         [-KM * KN, KM * KN, -KM * KN, KM * KN],
                         [KN, KN, KN, KN]])
    np.testing.assert_allclose(a, expected, rtol=1e-12, atol=0)


def test_quad_plus_force_allocation_matches_eq_3_18():
    # eq. 3.18: F = A^-1 (L, M, N, T) with l = 0.17, km = 0.016 (in thrust units: kn = 1)
    a = allocation_matrix(quad_plus(0.17), 1.0, 0.016)
    expected = np.array([[0, 2.9412, -15.625, 0.25],
                         [-2.9412, 0, 15.625, 0.25],
                         [0, -2.9412, -15.625, 0.25],
                         [2.9412, 0, 15.625, 0.25]])
    np.testing.assert_allclose(np.linalg.inv(a), expected, atol=1e-4)


@pytest.mark.parametrize("builder", BUILDERS)
def test_allocation_matrix_agrees_with_cross_products(builder):
    rotors = builder(0.2)
    rng = np.random.default_rng(3)
    n2 = rng.uniform(1e4, 4e5, len(rotors))
    np.testing.assert_allclose(allocation_matrix(rotors, KN, KM) @ n2, loads_by_cross_product(rotors, n2),
                               rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("builder", BUILDERS)
def test_equal_speeds_give_pure_thrust(builder):
    rotors = builder(0.25)
    a = allocation_matrix(rotors, KN, KM)
    out = a @ np.full(len(rotors), 1e5)
    assert out[3] == pytest.approx(len(rotors) * KN * 1e5)
    np.testing.assert_allclose(out[:3], 0.0, atol=1e-15)


@pytest.mark.parametrize("builder", BUILDERS)
@pytest.mark.parametrize("axis", [0, 1, 2, 3])
def test_pure_axis_command_round_trips(builder, axis):
    # a pure roll (pitch, yaw, thrust) demand, allocated by the pseudo-inverse around hover,
    # produces exactly that and nothing else; rotor forces sum to the total thrust
    rotors = builder(0.2)
    a = allocation_matrix(rotors, KN, KM)
    demand = np.array([0.0, 0.0, 0.0, 3.0])
    demand[axis] += 0.005
    n2 = np.linalg.pinv(a) @ demand
    assert np.all(n2 > 0)
    np.testing.assert_allclose(a @ n2, demand, atol=1e-12)
    assert KN * n2.sum() == pytest.approx(demand[3])


def test_quad_x_and_hexa_x_layouts():
    qx = quad_x(0.25)
    assert [r.spin for r in qx] == ["ccw", "ccw", "cw", "cw"]
    assert qx[0].position[0] > 0 and qx[0].position[1] > 0  # 1 front-right
    for r in qx:
        assert np.hypot(*r.position[:2]) == pytest.approx(0.25)
    hx = hexa_x(0.275)
    angles = [np.degrees(np.arctan2(r.position[1], r.position[0])) % 360 for r in hx]
    np.testing.assert_allclose(angles, [90, 270, 330, 150, 30, 210], atol=1e-9)
    # spin alternates around the circle
    by_angle = [r.spin for _, r in sorted(zip(angles, hx), key=lambda t: t[0])]
    assert all(a != b for a, b in zip(by_angle, by_angle[1:] + by_angle[:1]))


def test_rotor_validates_spin_and_position():
    with pytest.raises(ValueError):
        Rotor((0.0, 0.0, 0.0), "left")
    with pytest.raises(ValueError):
        Rotor((0.0, float("nan"), 0.0), "cw")


def test_allocation_about_shifted_com():
    # moving the CoM forward makes the back rotor's pitch lever longer
    a = allocation_matrix(quad_plus(0.2), KN, KM, com=(0.05, 0.0, 0.0))
    assert a[1, 0] == pytest.approx(0.15 * KN)
    assert a[1, 2] == pytest.approx(-0.25 * KN)
