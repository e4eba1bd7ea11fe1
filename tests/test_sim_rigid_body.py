"""Rigid body (thesis eq. 3.1-3.3): RK4 accuracy, conservation laws, closed forms, ground contact."""
import math

import numpy as np
import pytest

from sim.rigid_body import (GRAVITY, RigidBody, inertia_problem, inertia_tensor, invert_symmetric,
                            principal_moments, quat_from_euler, quat_to_dcm, quat_to_euler)

# asymmetric tensor with products (entries of eq. 5.2), physical
J_ASYM = inertia_tensor((5.6e-3, 7.1e-3, 9.9e-3), (-1.0e-3, 1.1e-3, 0.8e-3))


def test_asymmetric_tensor_is_physical():
    assert inertia_problem(J_ASYM) is None


def test_torque_free_body_conserves_energy_and_world_angular_momentum():
    # GIVEN an asymmetric body with products of inertia tumbling about no principal axis
    body = RigidBody(1.0, J_ASYM, rotational_only=True, rates=(3.0, -2.0, 1.5),
                     quaternion=quat_from_euler(0.3, -0.2, 1.0))
    e0 = body.kinetic_energy()
    h0 = np.array(body.world_angular_momentum())
    w0 = np.array(body.rates)
    # WHEN it spins torque-free for 10 s at 1 kHz
    for _ in range(10_000):
        body.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001)
    # THEN the rates changed a lot (the cross term acts) but energy and momentum are conserved
    assert np.linalg.norm(np.array(body.rates) - w0) > 0.1
    assert abs(body.kinetic_energy() - e0) / e0 < 1e-9
    h = np.array(body.world_angular_momentum())
    assert abs(np.linalg.norm(h) - np.linalg.norm(h0)) / np.linalg.norm(h0) < 1e-9
    assert np.linalg.norm(h - h0) / np.linalg.norm(h0) < 1e-8


def test_constant_torque_about_principal_axis_gives_linear_rate():
    j = inertia_tensor((5.6e-3, 5.6e-3, 8.9e-3))
    body = RigidBody(0.3, j, rotational_only=True)
    tau = 2e-3
    for _ in range(1500):
        body.step(0.0, 0.0, 0.0, 0.0, tau, 0.0, 0.001)
    p, q, r = body.rates
    assert q == pytest.approx(tau / 5.6e-3 * 1.5, rel=1e-12)
    assert abs(p) < 1e-15 and abs(r) < 1e-15
    # and the attitude is the integral: pitch = 1/2 (tau/J) t^2
    assert quat_to_euler(body.quaternion)[1] == pytest.approx(0.5 * tau / 5.6e-3 * 1.5 ** 2, rel=1e-9)


def test_euler_cross_term_matches_closed_form_derivative():
    # w_dot = J^-1 (tau - w x J w): compare one tiny step with numpy's evaluation
    body = RigidBody(1.0, J_ASYM, rotational_only=True, rates=(1.0, 2.0, -0.5))
    tau = np.array([1e-3, -2e-3, 0.5e-3])
    w = np.array(body.rates)
    jn = np.array(J_ASYM)
    expected = np.linalg.solve(jn, tau - np.cross(w, jn @ w))
    dt = 1e-7
    body.step(0.0, 0.0, 0.0, *tau, dt)
    measured = (np.array(body.rates) - w) / dt
    np.testing.assert_allclose(measured, expected, rtol=1e-5)


def test_rk4_is_fourth_order():
    def run(dt, t_end=1.0):
        body = RigidBody(1.0, J_ASYM, rotational_only=True, rates=(4.0, -3.0, 2.0))
        for _ in range(int(round(t_end / dt))):
            body.step(0.0, 0.0, 0.0, 1e-3, 0.0, -1e-3, dt)
        return np.array(body.rates + body.quaternion)
    ref = run(0.0005)
    e1 = np.linalg.norm(run(0.02) - ref)
    e2 = np.linalg.norm(run(0.01) - ref)
    assert 10.0 < e1 / e2 < 22.0  # 2^4 = 16


def test_constant_yaw_rate_rotates_attitude():
    body = RigidBody(1.0, inertia_tensor((1e-2, 1e-2, 2e-2)), rotational_only=True, rates=(0, 0, 0.5))
    for _ in range(2000):
        body.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001)
    assert quat_to_euler(body.quaternion)[2] == pytest.approx(1.0, abs=1e-12)
    assert math.fsum(v * v for v in body.quaternion) == pytest.approx(1.0, abs=1e-15)


def test_free_fall_and_thrust_along_body_minus_z():
    body = RigidBody(2.0, inertia_tensor((1e-2, 1e-2, 2e-2)), position=(0, 0, -100))
    for _ in range(1000):
        body.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001)
    assert body.position[2] == pytest.approx(-100 + 0.5 * GRAVITY, rel=1e-12)
    assert body.velocity[2] == pytest.approx(GRAVITY, rel=1e-12)
    # rolled by 90 deg (right side down) body z points west, so thrust along body -z pushes east (+y)
    q = quat_from_euler(math.pi / 2, 0.0, 0.0)
    body = RigidBody(1.0, inertia_tensor((1e-2, 1e-2, 2e-2)), position=(0, 0, -100), quaternion=q)
    body.step(0.0, 0.0, -5.0, 0.0, 0.0, 0.0, 0.001)
    r = np.array(quat_to_dcm(q))
    expected = r @ np.array([0, 0, -5.0]) + np.array([0, 0, GRAVITY])
    np.testing.assert_allclose(body.acceleration, expected, atol=1e-9)
    assert expected[1] == pytest.approx(5.0)


def test_rests_on_ground_until_thrust_exceeds_weight():
    body = RigidBody(1.0, inertia_tensor((1e-2, 1e-2, 2e-2)), quaternion=quat_from_euler(0.2, 0.1, 0.7))
    assert body.on_ground
    r, p, y = quat_to_euler(body.quaternion)
    assert (r, p) == (0.0, 0.0) and y == pytest.approx(0.7)  # levelled, yaw kept
    for _ in range(100):
        body.step(0.0, 0.0, -0.9 * GRAVITY, 0.01, 0.0, 0.0, 0.001)
    assert body.on_ground and body.position == (0.0, 0.0, 0.0) and body.rates == (0.0, 0.0, 0.0)
    for _ in range(100):
        body.step(0.0, 0.0, -1.1 * GRAVITY, 0.0, 0.0, 0.0, 0.001)
    assert not body.on_ground and body.position[2] < 0.0
    # falling back: touches down without penetrating
    for _ in range(2000):
        body.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001)
    assert body.on_ground and body.position[2] == 0.0 and body.velocity == (0.0, 0.0, 0.0)


def test_rotational_only_freezes_translation_and_ignores_gravity_and_ground():
    body = RigidBody(1.0, inertia_tensor((1e-2, 1e-2, 2e-2)), rotational_only=True, position=(1, 2, 3))
    assert not body.on_ground
    for _ in range(100):
        body.step(1.0, 2.0, -30.0, 1e-3, 0.0, 0.0, 0.001)
    assert body.position == (1.0, 2.0, 3.0) and body.velocity == (0.0, 0.0, 0.0)
    assert body.rates[0] > 0.0


def test_inverse_and_principal_moments_match_numpy():
    np.testing.assert_allclose(np.array(invert_symmetric(J_ASYM)), np.linalg.inv(np.array(J_ASYM)),
                               rtol=1e-12)
    np.testing.assert_allclose(principal_moments(J_ASYM), np.linalg.eigvalsh(np.array(J_ASYM)), rtol=1e-12)


@pytest.mark.parametrize("diag, products, fragment", [
    ((1.0, 1.0, 2.5), (0, 0, 0), "triangle"),
    ((1.0, -1.0, 1.0), (0, 0, 0), "> 0"),
    ((1.0, 1.0, 1.0), (0.0, 0.0, 1.5), "positive definite"),
])
def test_unphysical_tensors_are_named(diag, products, fragment):
    assert fragment in inertia_problem(inertia_tensor(diag, products))


def test_principal_triangle_inequality_checked_beyond_diagonal():
    # the diagonal passes the triangle inequality, but the principal moments do not
    j = inertia_tensor((1.0, 1.0, 1.0), (0.0, 0.0, 0.9))
    assert inertia_problem(j) is not None and "principal" in inertia_problem(j)
