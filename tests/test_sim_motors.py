"""Motors: PT1 actuator dynamics (thesis sec. 3.4), loads, propeller gyroscopic effect (eq. 3.4)."""
import math

import numpy as np
import pytest

from sim.airframe import allocation_matrix, quad_plus
from sim.motors import Motors
from sim.rigid_body import RigidBody, inertia_tensor

KN, KM = 8.39e-6, 0.016


def make(**kw):
    args = dict(kn=KN, km=KM, time_constant=0.05, gain=0.9, min_speed=0.0, max_speed=1000.0)
    args.update(kw)
    return Motors(quad_plus(0.17), **args)


@pytest.mark.parametrize("dt", [0.001, 0.0025, 0.01])
def test_step_response_reaches_63_percent_of_gain_times_command_at_T(dt):
    m = make()
    for _ in range(int(round(0.05 / dt))):
        m.step([500.0] * 4, dt)
    assert m.speeds[0] == pytest.approx(0.9 * 500.0 * (1 - math.exp(-1)), rel=1e-12)


def test_settles_at_gain_times_command():
    m = make()
    for _ in range(2000):
        m.step([400.0, 500.0, 600.0, 700.0], 0.001)
    np.testing.assert_allclose(m.speeds, [360.0, 450.0, 540.0, 630.0], rtol=1e-12)


def test_without_dynamics_speed_equals_command_exactly():
    m = make(dynamics=False)
    m.step([123.0, 456.0, 0.0, 999.0], 0.001)
    assert m.speeds == [123.0, 456.0, 0.0, 999.0]


def test_command_is_clamped_to_speed_range():
    m = make(min_speed=100.0, dynamics=False)
    m.step([50.0, 2000.0, 100.0, 1000.0], 0.001)
    assert m.speeds == [100.0, 1000.0, 100.0, 1000.0]


def test_loads_equal_allocation_matrix_times_mean_square_speed():
    m = make(dynamics=False)
    n = np.array([300.0, 310.0, 290.0, 305.0])
    m.step(list(n), 0.001)
    m.step(list(n), 0.001)  # constant speeds: step mean = value
    out = allocation_matrix(quad_plus(0.17), KN, KM) @ n ** 2
    np.testing.assert_allclose([m.L, m.M, m.N, m.thrust], out, rtol=1e-12)
    np.testing.assert_allclose(m.rotor_thrusts(), KN * n ** 2, rtol=1e-12)


def test_propeller_gyroscopic_torque_matches_eq_3_4():
    # eq. 3.4: tau = Jr w x (0, 0, 1) sum (-1)^i n_i (rotors 2, 4 ccw)
    jr = 3e-5
    m = make(dynamics=False, rotor_inertia=jr, gyro=True)
    n = [300.0, 420.0, 310.0, 400.0]
    m.step(n, 0.001)
    m.step(n, 0.001)
    omega_sum = -n[0] + n[1] - n[2] + n[3]
    j = inertia_tensor((5.6e-3, 5.6e-3, 8.9e-3))
    w = np.array([0.4, -0.3, 0.0])
    body = RigidBody(0.3, j, rotational_only=True, rates=tuple(w))
    dt = 1e-7
    body.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dt, m.hz)
    w_dot = (np.array(body.rates) - w) / dt
    jn = np.array(j)
    tau_gyro = jn @ w_dot + np.cross(w, jn @ w)
    expected = jr * np.cross(w, [0.0, 0.0, 1.0]) * omega_sum
    np.testing.assert_allclose(tau_gyro, expected, rtol=1e-5, atol=1e-12)
    assert tau_gyro[0] == pytest.approx(jr * w[1] * omega_sum, rel=1e-5)   # L = +Jr q Omega


def test_gyroscopic_term_off_by_default():
    m = make(rotor_inertia=3e-5)
    m.step([300.0, 420.0, 310.0, 400.0], 0.001)
    assert m.hz == 0.0


# -- dead time and per-motor spread ---------------------------------------------------------------

@pytest.mark.parametrize("dead_time", [0.012, 0.0123])  # a whole number of steps, and not
def test_a_step_command_appears_exactly_after_the_dead_time(dead_time):
    # GIVEN rotors at rest with a dead time D, stepped at 1 kHz with a step command at t = 0
    m = make(dead_time=dead_time)
    dt, c, k, tau = 0.001, 500.0, 0.9, 0.05
    speeds = []
    for _ in range(100):
        m.step([c] * 4, dt)
        speeds.append(m.speeds[0])
    # THEN n(t) = 0 up to D, then exactly the PT1 from D: K c (1 - exp(-(t - D) / T))
    for j, n in enumerate(speeds, start=1):
        t = j * dt
        expected = 0.0 if t <= dead_time else k * c * (1.0 - math.exp(-(t - dead_time) / tau))
        assert n == pytest.approx(expected, rel=1e-12, abs=1e-12), j
    assert speeds[12] > 0.0 and speeds[10] == 0.0  # 13 ms: moving; 11 ms: not yet


def test_dead_time_without_dynamics_delays_the_command_by_whole_steps():
    m = make(dynamics=False, dead_time=0.003)
    out = []
    for j in range(6):
        m.step([100.0 * (j + 1)] * 4, 0.001)
        out.append(m.speeds[0])
    assert out == [0.0, 0.0, 0.0, 100.0, 200.0, 300.0]


def test_dead_time_holds_the_initial_speeds_until_the_first_command_arrives():
    m = make(dead_time=0.01, initial_speeds=[300.0] * 4)
    for _ in range(10):
        m.step([0.0] * 4, 0.001)
    assert m.speeds == pytest.approx([300.0] * 4, rel=1e-12)
    m.step([0.0] * 4, 0.001)
    assert m.speeds[0] < 300.0


def test_per_motor_time_constants_and_gains():
    # GIVEN four motors with their own T_i and K_i
    taus, gains = [0.02, 0.03, 0.05, 0.08], [0.8, 0.9, 1.0, 1.1]
    m = make(time_constants=taus, gains=gains)
    for _ in range(30):
        m.step([500.0] * 4, 0.001)
    # THEN each follows its own PT1 exactly
    for n, tau, k in zip(m.speeds, taus, gains):
        assert n == pytest.approx(k * 500.0 * (1.0 - math.exp(-0.03 / tau)), rel=1e-12)
    # and the loads are the allocation times the step mean of n^2 as before
    assert m.thrust > 0.0 and m.L != 0.0


def test_general_step_with_nominal_lists_matches_the_plain_step():
    plain = make()
    general = make(time_constants=[0.05] * 4, gains=[0.9] * 4)
    for j in range(200):
        cmd = [300.0 + 50.0 * math.sin(0.05 * j + i) for i in range(4)]
        plain.step(cmd, 0.001)
        general.step(cmd, 0.001)
        assert general.speeds == pytest.approx(plain.speeds, rel=1e-13)
        assert (general.thrust, general.L, general.M, general.N) == pytest.approx(
            (plain.thrust, plain.L, plain.M, plain.N), rel=1e-12, abs=1e-15)
