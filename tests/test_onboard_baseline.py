"""Baseline proportional rate controller (thesis sec. 7.1.2, AscTec SDK default)."""

import math

import pytest

from onboard.control.baseline import ProportionalRateController


def test_torque_is_minus_gain_times_rate_error_per_axis():
    ctrl = ProportionalRateController((0.1, 0.2, 0.05))
    L, M, N = ctrl.update(1.0, -0.5, 0.2, 0.5, 0.5, -0.2)
    assert (L, M, N) == pytest.approx((-0.1 * 0.5, -0.2 * -1.0, -0.05 * 0.4))


def test_scalar_gain_applies_to_every_axis_and_can_be_changed():
    ctrl = ProportionalRateController(0.3)
    assert ctrl.update(1.0, 1.0, 1.0, 0.0, 0.0, 0.0) == pytest.approx((-0.3, -0.3, -0.3))
    ctrl.set_gains((1.0, 2.0, 3.0))
    assert ctrl.update(1.0, 1.0, 1.0, 0.0, 0.0, 0.0) == pytest.approx((-1.0, -2.0, -3.0))


def test_torque_limit_clamps_each_axis():
    ctrl = ProportionalRateController(1.0, torque_limit=(0.1, 0.2, 0.3))
    assert ctrl.update(5.0, -5.0, 0.25, 0.0, 0.0, 0.0) == pytest.approx((-0.1, 0.2, -0.25))


def test_closed_loop_on_a_rigid_axis_decays_with_rate_kp_over_j():
    # GIVEN J w_dot = tau on one axis (thesis eq. 3.15), integrated finely
    j, kp, dt = 0.003, 0.03, 1e-5
    ctrl = ProportionalRateController(kp)
    w, w_des = 0.0, 1.0
    for _ in range(int(0.2 / dt)):
        L, _, _ = ctrl.update(w, 0.0, 0.0, w_des, 0.0, 0.0)
        w += dt * L / j
    # THEN the error is e0 exp(-kp t / J)
    assert w_des - w == pytest.approx(math.exp(-kp * 0.2 / j), rel=1e-3)


def test_negative_or_malformed_gains_are_refused():
    with pytest.raises(ValueError):
        ProportionalRateController(-1.0)
    with pytest.raises(ValueError):
        ProportionalRateController((1.0, 2.0))
