"""Motor time constants from ESC speeds (thesis sec. 3.4: PT1 motors, T = 0.05 s, K = 0.9)."""

import math

import pytest

from tests.lag_plants import Pt1MotorsWithEsc, motor_commands
from onboard.estimation.motor_lag import MotorLagEstimator

DT = 0.001
GAINS = [0.9, 0.8, 1.1, 1.0]
SPREAD = [1.0, 0.9, 1.1, 1.05]          # the motors' time constants differ by up to 20 %


def fly(T, esc_hz, seconds=20.0, delay_steps=0, seed=0, commands=None, noise=2.0, **kw):
    """Closed-form PT1 motors flown through calibration-like commands; returns (true Ts, result)."""
    ts = [T * s for s in SPREAD]
    plant = Pt1MotorsWithEsc(GAINS, ts, DT, int(round(1.0 / esc_hz / DT)), delay_steps, noise, seed=seed + 1)
    est = MotorLagEstimator(4, 900.0, **kw)
    first = True
    for cmd in commands if commands is not None else motor_commands(seconds, DT, seed=seed):
        if first:   # start in steady state: plant and every candidate model at the first command
            plant.start([g * c for g, c in zip(GAINS, cmd)])
            for _ in range(5000):
                est.predict(cmd, DT)
            first = False
        n = plant.esc()
        if n is not None:
            est.update(n)
        est.predict(cmd, DT)
        plant.step(cmd)
    return ts, est, est.estimate()


@pytest.mark.parametrize("T", [0.005, 0.03, 0.1])
def test_at_250_hz_every_motor_time_constant_is_identified_within_15_percent(T):
    # GIVEN motors with T spread by 20 %, gains 0.8-1.1, ESC at 250 Hz, RPM-quantised, 2 rad/s noise
    ts, _, res = fly(T, 250.0)
    # THEN every motor is identified, within 15 % (measured: within 3 %), and its gain within 1 %
    for m, t, k, g in zip(res.motors, ts, res.gains, GAINS):
        assert m.identified, m.reason
        assert abs(m.time_constant / t - 1.0) < 0.15
        assert abs(k / g - 1.0) < 0.01
    assert res.vehicle.identified
    assert min(ts) * 0.9 < res.vehicle.time_constant < max(ts) * 1.1


@pytest.mark.parametrize("T", [0.005, 0.03, 0.1])
def test_at_20_hz_a_motor_is_within_30_percent_or_reported_not_identified(T):
    # GIVEN the same motors with the ESC at 20 Hz
    ts, _, res = fly(T, 20.0)
    # THEN never confidently wrong: identified ones are within 30 %, the others report the prior
    for m, t in zip(res.motors, ts):
        if m.identified:
            assert abs(m.time_constant / t - 1.0) < 0.3
        else:
            assert m.time_constant == 0.05 and m.reason
    if T >= 0.03:   # a 30 ms lag is seen even at 20 Hz (the commands' steps land at random phases)
        assert all(m.identified for m in res.motors)
    if T == 0.005:  # a 5 ms lag is mostly invisible at 20 Hz: it must not claim to know it
        assert not res.vehicle.identified


def test_the_vehicle_t_is_the_plain_mean_of_the_motors_not_weighted_by_their_noise():
    # GIVEN motors whose T differ by 20 % and whose ESC noise differs tenfold (the quietest is the
    # fastest, T 0.9 of the nominal)
    ts, _, res = fly(0.05, 100.0, noise=[8.0, 0.8, 8.0, 8.0])
    assert all(m.identified for m in res.motors)
    mean_true = sum(ts) / len(ts)
    mean_est = sum(m.time_constant for m in res.motors) / len(res.motors)
    # THEN the vehicle's T is the mean of the motors' (measured: 1.6 % below the true mean); the
    # pooled curve's minimum, which weighs each motor by its noise, sits by the quiet motor (10 % low)
    assert res.vehicle.identified and res.vehicle.time_constant == pytest.approx(mean_est, rel=1e-12)
    assert res.vehicle.time_constant == pytest.approx(mean_true, rel=0.03)
    assert abs(res.vehicle.best_fit - ts[1]) < abs(res.vehicle.best_fit - mean_true)


def test_without_excitation_nothing_is_identified_and_the_prior_is_kept():
    # GIVEN constant commands (a still hover): every candidate predicts the same speed
    steady = ([500.0, 500.0, 500.0, 500.0] for _ in range(10000))
    _, _, res = fly(0.03, 250.0, commands=steady, prior=0.04)
    # THEN no motor is identified, the reason says why, and T stays at the prior
    for m in res.motors:
        assert not m.identified and "does not determine" in m.reason
        assert m.time_constant == 0.04
    assert not res.vehicle.identified and res.vehicle.time_constant == 0.04


@pytest.mark.parametrize("T", [0.005, 0.03])
def test_a_3_ms_dead_time_is_absorbed_without_a_delay_grid_and_removed_with_one(T):
    # GIVEN ESC samples 3 ms late at 250 Hz
    ts, _, plain = fly(T, 250.0, delay_steps=3)
    ts, _, grid = fly(T, 250.0, delay_steps=3, delays=[0.001 * i for i in range(7)])
    for a, b, t in zip(plain.motors, grid.motors, ts):
        # THEN without the grid T absorbs the delay: T_hat ~ T + d (documented, 2-4 ms here)
        assert 0.002 < a.time_constant - t < 0.004
        # AND with the 1 ms delay grid T is within 15 % and the delay is found within 1 ms
        assert b.identified and abs(b.time_constant / t - 1.0) < 0.15
    assert abs(grid.delay - 0.003) < 0.001
    assert plain.delay == 0.0


def test_a_time_constant_beyond_the_candidates_is_reported_at_the_edge_not_identified():
    # GIVEN motors slower (0.3 s) than the largest candidate (0.2 s)
    ts, _, res = fly(0.3, 250.0)
    # THEN none is identified and the reason names the upper edge
    for m in res.motors:
        assert not m.identified and "largest candidate" in m.reason
        assert m.time_constant == 0.05


def test_rejected_samples_leave_the_state_untouched():
    # GIVEN an estimator that has learnt for a while
    _, est, before = fly(0.03, 250.0, seconds=3.0)
    sums = (list(est._s_nn), est._w, [list(b) for b in est.bank])
    # WHEN a sample without a finite speed arrives, or a step with a non-finite dt
    assert est.update([math.nan, math.inf, math.nan, -math.inf]) is False
    est.predict([500.0] * 4, math.nan)
    # THEN nothing changed
    assert (list(est._s_nn), est._w, [list(b) for b in est.bank]) == sums
    assert est.estimate() == before


def test_rescaling_the_weights_does_not_change_the_estimate():
    # GIVEN an estimator that has learnt (its weights grow as exp(t / forgetting_time))
    _, est, before = fly(0.03, 250.0, seconds=6.0)
    # WHEN the sums are rescaled as they are before the weights would overflow
    est._rescale(est._w)
    est._w = 1.0
    after = est.estimate()
    # THEN the estimates are the same to rounding
    for a, b in zip(before.motors, after.motors):
        assert b.best_fit == pytest.approx(a.best_fit, rel=1e-9)
        assert b.rel_std == pytest.approx(a.rel_std, rel=1e-6)
