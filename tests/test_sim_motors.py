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
