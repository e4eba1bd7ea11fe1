"""Control allocation (thesis eq. 3.13, 3.17-3.22): pseudo-inverse, round trips, saturation."""

import importlib
import math

import numpy as np
import pytest

from onboard.airframe import Airframe, geometry_rotors
from onboard.control.allocation import AllocationError, Allocator, effectiveness_matrix

KN = 5.0e-6
KM = 0.016


def make_airframe(rotors, min_speed=100.0, max_speed=900.0, km=KM):
    return Airframe(name="t", kn=KN, km=km, max_speed=max_speed, min_speed=min_speed, rotors=tuple(rotors))


def random_octo(seed=7):
    rng = np.random.default_rng(seed)
    rotors = []
    for i in range(8):
        r = rng.uniform(0.15, 0.4)
        a = rng.uniform(0.0, 2.0 * math.pi)
        rotors.append((r * math.cos(a), r * math.sin(a), rng.uniform(-0.05, 0.05), 1.0 if i % 2 else -1.0))
    return rotors


GEOMETRIES = {
    "quad_plus": geometry_rotors("quad_plus", 0.17),
    "quad_x": geometry_rotors("quad_x", 0.25),
    "hexa_x": geometry_rotors("hexa_x", 0.3),
    "random_octo": random_octo(),
}


def test_quad_plus_pseudo_inverse_is_thesis_eq_3_18():
    # GIVEN the thesis's plus quad, l = 0.17 m, km = 0.016 m
    alloc = Allocator(make_airframe(geometry_rotors("quad_plus", 0.17)))
    # THEN F = B^+ [L M N T] has eq. 3.18's numbers
    eq_3_18 = np.array(
        [
            [0.0, 2.9412, -15.625, 0.25],
            [-2.9412, 0.0, 15.625, 0.25],
            [0.0, -2.9412, -15.625, 0.25],
            [2.9412, 0.0, 15.625, 0.25],
        ]
    )
    pinv = np.array(alloc.pseudo_inverse)
    np.testing.assert_allclose(pinv, eq_3_18, atol=5e-5)
    assert pinv[0, 1] == pytest.approx(1.0 / (2 * 0.17), rel=1e-12)
    assert pinv[1, 2] == pytest.approx(1.0 / (4 * 0.016), rel=1e-12)


def test_quad_plus_wrench_is_thesis_eq_3_13():
    l = 0.17
    alloc = Allocator(make_airframe(geometry_rotors("quad_plus", l)))
    n1, n2, n3, n4 = 400.0, 500.0, 600.0, 700.0
    L, M, N, T = alloc.wrench([n1, n2, n3, n4])
    assert L == pytest.approx(l * KN * (n4**2 - n2**2), rel=1e-12)
    assert M == pytest.approx(l * KN * (n1**2 - n3**2), rel=1e-12)
    assert N == pytest.approx(KM * KN * (-(n1**2) + n2**2 - n3**2 + n4**2), rel=1e-12)
    assert T == pytest.approx(KN * (n1**2 + n2**2 + n3**2 + n4**2), rel=1e-12)


def test_effectiveness_columns_are_r_cross_thrust_plus_drag():
    rotors = random_octo(3)
    b = effectiveness_matrix(make_airframe(rotors))
    for i, (x, y, z, s) in enumerate(rotors):
        torque = np.cross([x, y, z], [0.0, 0.0, -1.0])
        np.testing.assert_allclose(b[:3, i], torque + [0.0, 0.0, s * KM], atol=1e-15)
        assert b[3, i] == 1.0


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_allocate_then_wrench_round_trips_inside_feasible_set(name):
    # GIVEN a layout and wrenches well inside what the rotors can do
    af = make_airframe(GEOMETRIES[name])
    alloc = Allocator(af)
    rng = np.random.default_rng(11)
    t_lo, t_hi = alloc.thrust_range
    for _ in range(200):
        T = rng.uniform(t_lo + 0.4 * (t_hi - t_lo), t_lo + 0.6 * (t_hi - t_lo))
        tau = rng.normal(size=3) * np.array([0.05, 0.05, 0.01])
        # WHEN allocated and mapped back through the rotors
        n = alloc.allocate(*tau, T)
        assert not alloc.saturated and alloc.alpha == 1.0
        # THEN the same wrench comes out
        np.testing.assert_allclose(alloc.wrench(n), [*tau, T], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_allocation_is_the_minimum_norm_solution(name):
    af = make_airframe(GEOMETRIES[name], min_speed=0.0)
    alloc = Allocator(af)
    w = np.array([0.02, -0.03, 0.004, 0.5 * alloc.max_thrust])
    f = np.array(alloc.allocate_thrusts(*w))
    f_ref = np.linalg.lstsq(effectiveness_matrix(af), w, rcond=None)[0]
    np.testing.assert_allclose(f, f_ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_saturation_keeps_torque_direction_and_thrust(name):
    # GIVEN torques far beyond the rotors' authority at a feasible collective thrust
    af = make_airframe(GEOMETRIES[name])
    alloc = Allocator(af)
    rng = np.random.default_rng(5)
    t_lo, t_hi = alloc.thrust_range
    for _ in range(200):
        T = rng.uniform(t_lo + 0.05 * (t_hi - t_lo), t_hi - 0.05 * (t_hi - t_lo))
        tau = rng.normal(size=3) * np.array([3.0, 3.0, 1.0])
        n = alloc.allocate(*tau, T)
        # THEN every rotor stays in its range
        assert all(af.min_speed - 1e-9 <= v <= af.max_speed + 1e-9 for v in n)
        assert alloc.saturated and 0.0 < alloc.alpha < 1.0
        L, M, N, T_out = alloc.wrench(n)
        achieved = np.array([L, M, N])
        # AND the torque points where it was commanded
        cosine = achieved @ tau / (np.linalg.norm(achieved) * np.linalg.norm(tau))
        assert cosine > 0.999
        np.testing.assert_allclose(achieved, alloc.alpha * tau, rtol=1e-9, atol=1e-12)
        # AND the collective thrust is kept
        assert T_out == pytest.approx(T, rel=1e-9)
        # AND the torque was scaled no more than needed: one rotor sits at a limit
        f = np.array(alloc.allocate_thrusts(*tau, T))
        assert np.isclose(f, af.min_rotor_thrust, rtol=1e-9).any() or np.isclose(
            f, af.max_rotor_thrust, rtol=1e-9
        ).any()


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_infeasible_collective_is_shifted_into_range(name):
    af = make_airframe(GEOMETRIES[name])
    alloc = Allocator(af)
    t_lo, t_hi = alloc.thrust_range
    for T in (10.0 * t_hi, 0.0, -5.0):
        n = alloc.allocate(0.01, -0.02, 0.003, T)
        assert all(af.min_speed - 1e-9 <= v <= af.max_speed + 1e-9 for v in n)
        assert alloc.saturated
        expected = t_hi if T > t_hi else t_lo
        assert alloc.thrust == pytest.approx(expected)
        assert alloc.wrench(n)[3] == pytest.approx(expected, rel=1e-9)


def test_saturation_is_continuous_at_full_thrust():
    alloc = Allocator(make_airframe(GEOMETRIES["quad_x"]))
    t_hi = alloc.max_thrust
    below = np.array(alloc.allocate(0.01, 0.0, 0.0, t_hi * (1 - 1e-9)))
    above = np.array(alloc.allocate(0.01, 0.0, 0.0, t_hi * (1 + 1e-9)))
    np.testing.assert_allclose(below, above, rtol=1e-6)


def test_nan_input_never_reaches_the_motors():
    af = make_airframe(GEOMETRIES["quad_x"])
    alloc = Allocator(af)
    good = alloc.allocate(0.0, 0.0, 0.0, 0.5 * alloc.max_thrust)
    n = alloc.allocate(float("nan"), 0.0, float("inf"), float("nan"))
    assert alloc.invalid_input
    assert all(math.isfinite(v) for v in n)
    np.testing.assert_allclose(n, good)


def test_hover_speeds_give_pure_weight_compensation():
    for name, rotors in GEOMETRIES.items():
        alloc = Allocator(make_airframe(rotors))
        n = alloc.hover_speeds(0.8, g=9.81)
        np.testing.assert_allclose(alloc.wrench(n), [0.0, 0.0, 0.0, 0.8 * 9.81], atol=1e-12)
    quad = Allocator(make_airframe(GEOMETRIES["quad_x"]))
    assert quad.hover_speed(0.8, g=9.81) == pytest.approx(quad.hover_speeds(0.8, g=9.81)[0])
    assert quad.hover_speed(0.8, g=9.81) == pytest.approx(math.sqrt(0.8 * 9.81 / (4 * KN)))


def test_layout_without_independent_axes_is_refused():
    # all rotors on the x axis: no roll torque
    rotors = [(0.2, 0.0, 0.0, 1.0), (-0.2, 0.0, 0.0, -1.0), (0.4, 0.0, 0.0, -1.0), (-0.4, 0.0, 0.0, 1.0)]
    with pytest.raises(AllocationError, match="rank"):
        Allocator(make_airframe(rotors))


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_wrench_equals_the_sims_allocation_matrix(name):
    sim_airframe = importlib.import_module("sim.airframe")  # a dependency of the test extra: fail, never skip
    af = make_airframe(GEOMETRIES[name])
    alloc = Allocator(af)
    rotors = [sim_airframe.Rotor((x, y, z), "ccw" if s > 0 else "cw") for x, y, z, s in af.rotors]
    a = sim_airframe.allocation_matrix(rotors, KN, KM)
    n = np.random.default_rng(2).uniform(200.0, 800.0, size=af.n_rotors)
    np.testing.assert_allclose(alloc.wrench(list(n)), a @ n**2, rtol=1e-12, atol=1e-15)
