"""Per-motor gain estimation (thesis sec. 3.4: PT1, T = 0.05 s, K = 0.9)."""

import math

import numpy as np
import pytest

from onboard.control.motor_gain import MotorGainEstimator

MAX_SPEED = 900.0
TAU = 0.05
DT = 0.001


class Pt1Motors:
    """The truth: n_i = K_i / (1 + T s) n_cmd,i, exact ZOH discretisation."""

    def __init__(self, gains, time_constant=TAU):
        self.gains = list(gains)
        self.a = 1.0 - math.exp(-DT / time_constant)
        self.speeds = [0.0] * len(gains)

    def step(self, commands):
        for i, (k, c) in enumerate(zip(self.gains, commands)):
            self.speeds[i] += self.a * (k * c - self.speeds[i])


def command_profile(seconds, n_motors, seed):
    """Piecewise-constant commands between 30 % and 90 % of max speed, new level every 0.3 s."""
    rng = np.random.default_rng(seed)
    hold = int(0.3 / DT)
    level = rng.uniform(0.3, 0.9, size=n_motors) * MAX_SPEED
    for k in range(int(seconds / DT)):
        if k % hold == 0:
            level = rng.uniform(0.3, 0.9, size=n_motors) * MAX_SPEED
        yield [float(v) for v in level]


def fly(est, motors, seconds, seed=0, noise=5.0, compensate=False):
    rng = np.random.default_rng(seed + 1)
    for wanted in command_profile(seconds, len(motors.gains), seed):
        measured = [n + noise * rng.normal() for n in motors.speeds]
        est.update(measured)
        commands = est.compensate(wanted) if compensate else wanted
        est.predict(commands, DT, TAU)
        motors.step(commands)


def test_pt1_with_gain_0_9_is_identified_within_one_percent():
    # GIVEN the thesis's motors (K = 0.9, T = 0.05 s) and noisy ESC speeds
    est = MotorGainEstimator(4, MAX_SPEED)
    motors = Pt1Motors([0.9] * 4)
    fly(est, motors, 10.0)
    # THEN every gain is 0.9 within 1 %
    for g in est.gains:
        assert g == pytest.approx(0.9, rel=0.01)


def test_each_motor_gets_its_own_gain():
    truth = [0.85, 0.9, 0.97, 1.08, 0.7, 1.2]
    est = MotorGainEstimator(6, MAX_SPEED)
    fly(est, Pt1Motors(truth), 10.0, seed=3)
    np.testing.assert_allclose(est.gains, truth, rtol=0.01)


def test_compensated_commands_make_the_motors_reach_the_wanted_speed():
    est = MotorGainEstimator(4, MAX_SPEED, max_command=2 * MAX_SPEED)
    motors = Pt1Motors([0.9, 0.8, 0.95, 0.9])
    fly(est, motors, 10.0, compensate=True)
    # hold one command long enough to settle
    wanted = [500.0, 520.0, 480.0, 510.0]
    for _ in range(int(1.0 / DT)):
        est.update(list(motors.speeds))
        commands = est.compensate(wanted)
        est.predict(commands, DT, TAU)
        motors.step(commands)
    np.testing.assert_allclose(motors.speeds, wanted, rtol=0.01)


def test_without_measurements_the_gains_stay_one():
    est = MotorGainEstimator(4, MAX_SPEED)
    for wanted in command_profile(2.0, 4, 0):
        est.predict(wanted, DT, TAU)
    assert est.gains == [1.0] * 4
    assert est.compensate([400.0] * 4) == [400.0] * 4


def test_no_learning_near_standstill_or_from_nan():
    est = MotorGainEstimator(4, MAX_SPEED)
    for _ in range(2000):
        est.update([0.0, 0.0, 0.0, 0.0])  # model is at 0: below 10 % of max
        est.predict([0.05 * MAX_SPEED] * 4, DT, TAU)
    assert est.gains == [1.0] * 4
    for _ in range(2000):
        est.update([float("nan")] * 4)
        est.predict([0.5 * MAX_SPEED] * 4, DT, TAU)
    assert est.gains == [1.0] * 4


def test_predict_is_the_exact_pt1_step_response():
    est = MotorGainEstimator(1, MAX_SPEED)
    for dt in (0.001, 0.004):
        est.reset()
        t = 0.0
        while t < 0.2 - 1e-12:
            m = est.predict([600.0], dt, TAU)
            t += dt
        assert m[0] == pytest.approx(600.0 * (1.0 - math.exp(-t / TAU)), rel=1e-12)


def test_gains_are_clamped_and_compensation_limited():
    est = MotorGainEstimator(2, MAX_SPEED)
    for _ in range(3000):
        est.update([0.1 * est.model[0], 3.0 * est.model[1]])
        est.predict([600.0, 600.0], DT, TAU)
    assert est.gains == [0.5, 1.5]
    assert est.compensate([800.0, 300.0]) == [MAX_SPEED, 200.0]


def test_old_data_is_forgotten():
    # GIVEN a motor that loses 20 % of its gain in flight
    est = MotorGainEstimator(1, MAX_SPEED, forgetting_time=2.0)
    motors = Pt1Motors([1.0])
    fly(est, motors, 6.0, noise=0.0)
    assert est.gains[0] == pytest.approx(1.0, rel=1e-3)
    motors.gains[0] = 0.8
    fly(est, motors, 10.0, seed=5, noise=0.0)
    assert est.gains[0] == pytest.approx(0.8, rel=0.01)


def test_restored_gains_are_used_at_once_and_clamped():
    from onboard.control.motor_gain import MotorGainEstimator
    est = MotorGainEstimator(4, 1000.0)
    est.restore([0.9, 0.91, 3.0, float("nan")])
    assert est.gains == [0.9, 0.91, 1.5, 1.0]
    assert est.compensate([450.0] * 4)[0] == 500.0
