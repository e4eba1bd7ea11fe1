"""The MRAC law (thesis eq. 5.19-5.21), its reference model and the calibration manoeuvre,
checked on a closed-form rotational plant J w_dot + w x J w = tau (eq. 3.2) integrated here."""

import math
import random

import numpy as np
import pytest

from onboard.modes.calibration_manoeuvre import IN_FLIGHT, TEST_STAND, CalibrationManoeuvre
from onboard.control.mrac import RateMRAC
from onboard.control.reference_model import FirstOrderReference

J_HUMMINGBIRD = (5.6e-3, 5.6e-3, 8.9e-3)  # thesis sec. 5.3.1


class RotationalPlant:
    """Euler's equation with a full tensor, RK4, optional first-order torque lag and gyro noise
    (plain floats: numpy on 3-vectors cost ~90 % of a closed-loop test's time; the numpy form is
    test_rotational_plant_is_eulers_equation_in_numpy's reference)."""

    def __init__(self, inertia, lag=0.0, noise=0.0, seed=1):
        J = np.array(inertia, dtype=float) if np.ndim(inertia) == 2 else np.diag(inertia)
        self.J = tuple(tuple(float(x) for x in row) for row in J)
        self.Jinv = tuple(tuple(float(x) for x in row) for row in np.linalg.inv(J))
        self.w = [0.0, 0.0, 0.0]
        self.torque = [0.0, 0.0, 0.0]
        self.lag = lag
        self.noise = noise
        self.rng = random.Random(seed)

    def _f(self, p, q, r, L, M, N):
        """J^-1 (tau - w x J w)."""
        (a, b, c), (d, e, f), (g, h, i) = self.J
        hx, hy, hz = a * p + b * q + c * r, d * p + e * q + f * r, g * p + h * q + i * r
        ux, uy, uz = L - (q * hz - r * hy), M - (r * hx - p * hz), N - (p * hy - q * hx)
        (a, b, c), (d, e, f), (g, h, i) = self.Jinv
        return a * ux + b * uy + c * uz, d * ux + e * uy + f * uz, g * ux + h * uy + i * uz

    def step(self, tau_cmd, dt):
        tq = self.torque
        if self.lag > 0:
            a = 1.0 - math.exp(-dt / self.lag)
            for k in range(3):
                tq[k] += (float(tau_cmd[k]) - tq[k]) * a
        else:
            tq[0], tq[1], tq[2] = (float(x) for x in tau_cmd)
        L, M, N = tq
        p, q, r = self.w
        f = self._f
        h = 0.5 * dt
        k1 = f(p, q, r, L, M, N)
        k2 = f(p + h * k1[0], q + h * k1[1], r + h * k1[2], L, M, N)
        k3 = f(p + h * k2[0], q + h * k2[1], r + h * k2[2], L, M, N)
        k4 = f(p + dt * k3[0], q + dt * k3[1], r + dt * k3[2], L, M, N)
        s = dt / 6.0
        self.w = [p + s * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
                  q + s * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
                  r + s * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])]

    def gyro(self):
        if self.noise:
            return [x + self.rng.gauss(0.0, self.noise) for x in self.w]
        return list(self.w)


def test_rotational_plant_is_eulers_equation_in_numpy():
    # the same RK4 step written with numpy, on a full tensor with products and a lagged torque
    tensor = np.array([[6e-3, 1.2e-3, -9e-4], [1.2e-3, 7e-3, 8e-4], [-9e-4, 8e-4, 1.0e-2]])
    inv = np.linalg.inv(tensor)
    plant = RotationalPlant(tensor, lag=0.05)
    w, torque, dt = np.zeros(3), np.zeros(3), 1e-3

    def f(w, tau):
        return inv @ (tau - np.cross(w, tensor @ w))

    for k in range(2000):
        tau = np.array([1e-3 * math.sin(0.01 * k), 2e-3 * math.cos(0.013 * k), -1e-3 + 5e-4 * math.sin(0.02 * k)])
        torque += (tau - torque) * (1.0 - math.exp(-dt / 0.05))
        k1 = f(w, torque)
        k2 = f(w + 0.5 * dt * k1, torque)
        k3 = f(w + 0.5 * dt * k2, torque)
        k4 = f(w + dt * k3, torque)
        w = w + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        plant.step(tau, dt)
    assert np.min(np.abs(w)) > 0.01   # it really rotates, about all three axes
    assert np.allclose(plant.w, w, rtol=1e-12, atol=1e-15)
    assert np.allclose(plant.torque, torque, rtol=1e-12, atol=1e-18)


def fly(controller, plant, rates_des, duration, dt=1e-3, every=None):
    """Close the loop for ``duration`` s; rates_des(t) -> (3,). Returns sampled (t, estimate, V)."""
    samples = []
    for k in range(int(round(duration / dt))):
        t = k * dt
        des = rates_des(t)
        p, q, r = plant.gyro()
        tau = controller.update(des[0], des[1], des[2], p, q, r, dt, True)
        plant.step(tau, dt)
        if every and k % every == 0:
            samples.append((t, list(controller.estimate)))
    return samples


def stand_rates(manoeuvre):
    def rates(t):
        axis, rate, _ = manoeuvre.setpoint(t)
        out = [0.0, 0.0, 0.0]
        if axis >= 0:
            out[axis] = rate
        return out
    return rates


def test_reference_model_matches_the_continuous_step_response():
    ref = FirstOrderReference(0.1)
    dt = 1e-3
    for _ in range(100):
        ref.step(1.0, -2.0, 0.5, dt)
    expected = 1.0 - math.exp(-0.1 / 0.1)
    assert ref.rate_x == pytest.approx(expected, rel=1e-12)
    assert ref.rate_y == pytest.approx(-2.0 * expected, rel=1e-12)
    assert ref.rate_z == pytest.approx(0.5 * expected, rel=1e-12)


def test_reference_acceleration_is_the_mean_over_the_step():
    ref = FirstOrderReference(0.05)
    before = ref.rate_x
    ref.step(1.0, 0.0, 0.0, 0.002)
    assert ref.accel_x == pytest.approx((ref.rate_x - before) / 0.002, rel=1e-12)


def test_lyapunov_function_is_non_increasing_in_case1():
    # GIVEN thesis case I (rotational dynamics only, ideal actuators), K = Gamma = 1
    # WHEN the test-stand manoeuvre is flown
    # THEN V = 1/2 (e^T J e + J~^T Gamma^-1 J~) (eq. 5.30) never increases (eq. 5.36: V' = -e^T K e),
    #      up to the O(dt^2) error of the discrete law.
    ctrl = RateMRAC(k_gain=1.0, gamma=1.0, ref_tau=0.1, actuator_tau=0.0)
    plant = RotationalPlant(J_HUMMINGBIRD)
    rates = stand_rates(TEST_STAND)
    dt = 1e-3
    v_prev = ctrl.lyapunov(J_HUMMINGBIRD)
    v0 = v_prev
    worst_rise = 0.0
    for k in range(int(20.0 / dt)):
        des = rates(k * dt)
        p, q, r = plant.gyro()
        plant.step(ctrl.update(des[0], des[1], des[2], p, q, r, dt, True), dt)
        v = ctrl.lyapunov(J_HUMMINGBIRD)
        worst_rise = max(worst_rise, v - v_prev)
        v_prev = v
    assert v_prev < 0.01 * v0          # it fell by two orders of magnitude
    assert worst_rise < 1e-6 * v0      # and never rose by more than the discretisation error


def test_case1_estimate_converges_to_the_true_inertia():
    ctrl = RateMRAC(k_gain=1.0, gamma=1.0, ref_tau=0.1, actuator_tau=0.0)
    plant = RotationalPlant(J_HUMMINGBIRD)
    fly(ctrl, plant, stand_rates(TEST_STAND), TEST_STAND.duration)
    for est, true in zip(ctrl.estimate, J_HUMMINGBIRD):
        assert est == pytest.approx(true, rel=0.01)


def test_an_axis_never_excited_keeps_its_initial_estimate():
    # Only yaw is excited (the thesis's bursting setup): Jxx and Jyy get no information.
    only_yaw = CalibrationManoeuvre(axes=(2,))
    ctrl = RateMRAC(k_gain=1.0, gamma=1.0, ref_tau=0.1, actuator_tau=0.0, inertia0=(1e-3, 2e-3, 0.0))
    plant = RotationalPlant(J_HUMMINGBIRD)
    fly(ctrl, plant, stand_rates(only_yaw), only_yaw.duration)
    assert ctrl.estimate[0] == pytest.approx(1e-3, abs=1e-9)
    assert ctrl.estimate[1] == pytest.approx(2e-3, abs=1e-9)
    assert ctrl.estimate[2] == pytest.approx(J_HUMMINGBIRD[2], rel=0.01)


def test_actuator_aware_reference_removes_the_lag_bias():
    # GIVEN the thesis's motor lag (T = 0.05 s, sec. 3.4) between the torque command and the body
    lagged = []
    for model_tau in (0.05, 0.0):
        ctrl = RateMRAC(k_gain=1.0, gamma=1.0, ref_tau=0.1, actuator_tau=model_tau)
        plant = RotationalPlant(J_HUMMINGBIRD, lag=0.05)
        fly(ctrl, plant, stand_rates(TEST_STAND), TEST_STAND.duration)
        lagged.append([(e - t) / t for e, t in zip(ctrl.estimate, J_HUMMINGBIRD)])
    with_model, without_model = lagged
    # THEN the law that knows the lag is unbiased, the plain eq. 5.20 is >5 % off (ARCHITECTURE.md sec. 6)
    assert max(abs(x) for x in with_model) < 0.02
    assert min(abs(x) for x in without_model) > 0.05


def test_six_parameter_law_learns_the_products_of_inertia():
    # A tensor with products of 10-20 % of the diagonal, all axes excited at once with distinct
    # frequencies (rich excitation, the PE condition of sec. 5.2).
    jxx, jyy, jzz, jyz, jxz, jxy = 6e-3, 7e-3, 1.0e-2, 8e-4, -9e-4, 1.2e-3
    tensor = [[jxx, jxy, jxz], [jxy, jyy, jyz], [jxz, jyz, jzz]]
    ctrl = RateMRAC(k_gain=1.0, gamma=2.0, ref_tau=0.1, actuator_tau=0.0, n_params=6)
    plant = RotationalPlant(tensor)

    def rich(t):
        return [math.sin(2.1 * t) + 0.5 * math.sin(5.3 * t), math.sin(3.7 * t + 1.0), 0.8 * math.sin(1.3 * t + 2.0)]

    fly(ctrl, plant, rich, 40.0)
    truth = (jxx, jyy, jzz, jyz, jxz, jxy)
    for est, true in zip(ctrl.estimate, truth):
        assert abs(est - true) < 0.03 * jzz


def test_frozen_adaptation_leaves_the_estimate_alone():
    ctrl = RateMRAC(inertia0=(1e-3, 1e-3, 1e-3), actuator_tau=0.0)
    for _ in range(1000):
        ctrl.update(1.0, -1.0, 0.5, 0.0, 0.0, 0.0, 1e-3, adapt=False)
    assert ctrl.estimate == [1e-3, 1e-3, 1e-3]


@pytest.mark.parametrize("manoeuvre", [TEST_STAND, IN_FLIGHT])
def test_calibration_periods_return_to_level_with_no_net_tilt(manoeuvre):
    dt = 1e-3
    angle = 0.0
    for axis, start, end in manoeuvre.windows():
        angle_integral = 0.0
        t = start
        while t < end:
            a, rate, expected_angle = manoeuvre.setpoint(t)
            assert a == axis
            assert angle == pytest.approx(expected_angle, abs=1e-2)
            angle += rate * dt
            angle_integral += angle * dt
            t += dt
        assert angle == pytest.approx(0.0, abs=1e-2)          # back level
        assert angle_integral == pytest.approx(0.0, abs=5e-3)  # mean tilt cancels: no net velocity
        angle = 0.0
    assert manoeuvre.setpoint(manoeuvre.duration + 1.0) == (-1, 0.0, 0.0)
