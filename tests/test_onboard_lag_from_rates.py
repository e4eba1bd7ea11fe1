"""Actuator time constant, inertia and damping from the body rates (no ESC telemetry)."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from tests.lag_plants import calibration_axis, doublet
from onboard.estimation.actuator_lag_from_rates import ActuatorLagFromRates, filter_coefficients
from onboard.estimation.rate_model import MAX_REL_STD

DT = 0.001
J = 0.01


def fly(T, D, noise, seconds=30.0, bias=0.001, seed=0, **kw):
    est = ActuatorLagFromRates(dt=DT, **kw)
    for w, tau in calibration_axis(seconds, DT, J, D, T, noise, bias=bias, seed=seed):
        est.update(w, tau)
    return est, est.estimate()


@pytest.mark.parametrize("T, D, noise", [(0.005, 0.002, 0.02), (0.03, 0.004, 0.01), (0.05, 0.002, 0.005)])
def test_calibration_doublets_identify_T_within_30_J_within_3_and_D_within_20_percent(T, D, noise):
    # GIVEN one rigid axis J w' + D w + b = tau / (1 + T s) flown through +-0.8 rad/s doublets
    _, res = fly(T, D, noise)
    x = res.axes[0]
    # THEN (measured: T within 4 %, J within 1 %, D within 10 %)
    assert x.lag.identified, x.lag.reason
    assert abs(x.lag.time_constant / T - 1.0) < 0.3
    assert abs(x.inertia / J - 1.0) < 0.03
    assert abs(x.damping / D - 1.0) < 0.2
    assert abs(x.bias / 0.001 - 1.0) < 0.1
    # AND the unexcited axes say so instead of reporting numbers
    assert not res.axes[1].lag.identified and not res.axes[2].lag.identified


@pytest.mark.parametrize("T", [0.005, 0.03])
def test_without_damping_the_damping_estimate_is_near_zero(T):
    _, res = fly(T, 0.0, 0.005)
    # THEN |D| below a tenth of the smallest damping tested above
    assert abs(res.axes[0].damping) < 2e-4
    assert abs(res.axes[0].inertia / J - 1.0) < 0.03


def test_a_coarse_offset_grid_still_brackets_the_time_constant():
    # GIVEN 5 candidates (ratio 2.7) none of which is the true 20 ms
    _, res = fly(0.02, 0.002, 0.01, candidates=(0.004, 0.011, 0.03, 0.08, 0.2))
    # THEN the interpolation between the bracketing candidates is within 30 %
    assert res.axes[0].lag.identified
    assert abs(res.axes[0].lag.time_constant / 0.02 - 1.0) < 0.3


def test_a_grid_below_the_true_time_constant_reports_the_edge_and_keeps_the_prior():
    # GIVEN candidates up to 10 ms and motors at 50 ms
    _, res = fly(0.05, 0.002, 0.01, candidates=(0.002, 0.004, 0.006, 0.01), prior=0.04)
    lag = res.axes[0].lag
    # THEN not identified, the reason names the upper edge, the prior is kept
    assert not lag.identified and "largest candidate" in lag.reason
    assert lag.time_constant == 0.04


def test_without_learning_nothing_is_identified():
    # GIVEN the manoeuvre flown with learning switched off (no calibration, no excitation verdict)
    est = ActuatorLagFromRates(dt=DT)
    for w, tau in calibration_axis(10.0, DT, J, 0.002, 0.03, 0.01):
        est.update(w, tau, learn=False)
    res = est.estimate()
    # THEN no axis is identified and the prior is reported
    assert all(not a.lag.identified and a.lag.time_constant == 0.05 for a in res.axes)
    assert not res.vehicle.identified


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_the_filter_discretisation_is_exact(hold):
    # GIVEN F = lam^2/(s+lam)^2 and a step h; the augmented-matrix exponential is the reference
    lam, h = 2 * math.pi * 10.0, 0.001
    A = np.array([[0.0, 1.0], [-lam * lam, -2.0 * lam]])
    B = np.array([0.0, lam * lam])
    M = np.zeros((4, 4))
    M[:2, :2] = A
    M[:2, 2] = B
    M[2, 3] = 1.0 / h          # u(s) = u0 + (u1 - u0) s / h
    E = expm(M * h)
    phi, g0, g1 = filter_coefficients(lam, h)
    assert np.allclose(np.array(phi), E[:2, :2], rtol=1e-10, atol=1e-12)
    assert np.allclose(np.array(g0), E[:2, 2], rtol=1e-10, atol=1e-14)
    if hold == "foh":
        assert np.allclose(np.array(g1), E[:2, 3], rtol=1e-9, atol=1e-14)


def test_rejected_samples_leave_the_state_untouched():
    est, before = fly(0.03, 0.002, 0.01, seconds=6.0)
    state = (list(est._x1), list(est._x2), list(est._u1), [list(r) for r in est._R], est._sub)
    assert est.update([math.nan, 0.0, 0.0], [0.0, 0.0, 0.0]) is False
    assert est.update([0.0, 0.0, 0.0], [0.0, math.inf, 0.0]) is False
    assert (list(est._x1), list(est._x2), list(est._u1), [list(r) for r in est._R], est._sub) == state
    assert est.estimate() == before


def test_the_fit_at_the_true_time_constant_gives_j_d_b_and_a_small_spread():
    # GIVEN one axis flown through the doublets, T = 30 ms, some gyro noise
    est, _ = fly(0.03, 0.003, 0.005)
    fit, rel, seconds = est.fit_at(0.03)[0]
    # THEN with T fixed at the truth J, D and b come out of the same least squares
    assert abs(fit.inertia / J - 1.0) < 0.01
    assert abs(fit.damping / 0.003 - 1.0) < 0.15 and abs(fit.bias / 0.001 - 1.0) < 0.1
    assert 0.0 < rel < 0.01 and seconds > 20.0
    # AND a lag fixed 3x too slow fits worse: a different J, and a larger spread than at the truth
    slow, rel_slow, _ = est.fit_at(0.09)[0]
    assert abs(slow.inertia / J - 1.0) > 0.05 and rel_slow > rel
    # AND the unexcited axes are None (no data) or spread too wide to mean anything
    assert all(item is None or not item[1] < 0.03 for item in est.fit_at(0.03)[1:])


def test_the_spread_of_j_shrinks_with_more_excitation():
    short, _ = fly(0.03, 0.003, 0.01, seconds=6.0)
    long, _ = fly(0.03, 0.003, 0.01, seconds=30.0)
    assert long.fit_at(0.03)[0][1] < 0.7 * short.fit_at(0.03)[0][1]


def square_law_axis(seconds, T, noise, gain, seed=0, dt=DT):
    """One axis driven by a push-pull rotor pair (arm 0.17 m, kn 8.4e-6, speeds 0..1000 rad/s,
    hover 295 rad/s) whose speeds lag their commands by T and whose thrust goes as speed squared;
    a rate loop of ``gain`` N m/(rad/s) on +-0.8 rad/s doublets and a noisy gyro.  Yields
    (rate, torque command, square-law correction) per step, the correction as the onboard forms
    it: the torque of the modelled speeds minus the command through the same PT1."""
    rng = np.random.default_rng(seed)
    arm, kn, f0, top = 0.17, 8.4e-6, 8.4e-6 * 295.0 ** 2, 1000.0
    a = 1.0 - math.exp(-dt / T)
    w, speeds, model, lagged = 0.0, [295.0, 295.0], [295.0, 295.0], 0.0
    for k in range(int(round(seconds / dt))):
        measured = w + noise * float(rng.normal())
        tau = gain * (0.8 * doublet(k * dt) - measured)
        half = tau / (2.0 * arm)
        cmds = [math.sqrt(min(max(f0 + half, 0.0), kn * top * top) / kn),
                math.sqrt(min(max(f0 - half, 0.0), kn * top * top) / kn)]
        applied = arm * kn * (cmds[0] ** 2 - cmds[1] ** 2)
        model = [m + a * (c - m) for m, c in zip(model, cmds)]
        lagged += a * (applied - lagged)
        yield measured, applied, arm * kn * (model[0] ** 2 - model[1] ** 2) - lagged
        for _ in range(10):           # the body over the step, the rotors in ten sub-steps
            speeds = [n + (1.0 - math.exp(-dt / 10 / T)) * (c - n) for n, c in zip(speeds, cmds)]
            w += dt / 10 * arm * kn * (speeds[0] ** 2 - speeds[1] ** 2) / J


def test_the_square_law_correction_keeps_J_where_wide_command_swings_bias_the_linear_fit():
    # GIVEN a stiff rate loop (0.8 N m/(rad/s)) answering gyro noise (0.02 rad/s): the commands
    # swing the rotors wide and down to their limit, where the torque is no lag of the command
    plain = ActuatorLagFromRates(dt=DT)
    corrected = ActuatorLagFromRates(dt=DT, corrected=True)
    for w, tau, delta in square_law_axis(12.0, 0.05, 0.02, 0.8):
        plain.update((w, 0.0, 0.0), (tau, 0.0, 0.0), True)
        corrected.update((w, 0.0, 0.0), (tau, 0.0, 0.0), True, (delta, 0.0, 0.0))
    # THEN at the true T the plain fit is more than 3 % off in J (measured +6.6 %) and the
    # corrected one has less than half that error (measured +2.0 %: what is left is this stiff
    # loop's answer to the gyro noise, which the regressor shares)
    linear = plain.fit_at(0.05)[0][0].inertia / J - 1.0
    fit, rel, seconds = corrected.fit_at(0.05)[0]
    assert abs(linear) > 0.03, linear
    assert abs(fit.inertia / J - 1.0) < 0.5 * abs(linear), (fit.inertia, linear)
    assert seconds > 10.0 and rel <= MAX_REL_STD   # the rate model would take it


def test_the_corrected_estimator_refuses_a_sample_without_a_finite_correction():
    est = ActuatorLagFromRates(dt=DT, corrected=True)
    assert est.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, (0.0, math.nan, 0.0)) is False
    with pytest.raises(ValueError, match="correction"):
        est.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True)


def test_the_instrumented_fit_is_not_attenuated_by_the_gyro_noise_in_closed_loop():
    # GIVEN a stiff loop (20 J per s) answering 0.03 rad/s of gyro noise on small doublets (0.2 rad/s):
    # the noise is in the regressor s F w and, through the loop, in the command
    T, D = 0.03, 0.002
    ls = ActuatorLagFromRates(dt=DT)
    iv = ActuatorLagFromRates(dt=DT, instrumented=True)
    for w, tau, ref in calibration_axis(30.0, DT, J, D, T, 0.03, seed=1, kp=20 * J, reference=True,
                                        amplitude=0.2):
        ls.update(w, tau)
        iv.update(w, tau, instrument=ref)
    (fit_ls, rel_ls, _), (fit_iv, rel_iv, _) = ls.fit_at(T)[0], iv.fit_at(T)[0]
    # THEN least squares reads J low (errors in variables), the reference-model instrument does not
    assert fit_ls.inertia < 0.975 * J
    assert fit_iv.inertia == pytest.approx(J, rel=0.003)
    assert fit_iv.damping == pytest.approx(D, rel=0.1)
    # and its spread is the instrumental one: no smaller than the least-squares spread
    assert rel_ls < rel_iv < 3 * rel_ls


def test_without_an_instrument_signal_the_instrumented_fit_is_the_least_squares_one():
    # GIVEN an instrumented estimator whose instrument stays at zero (the law computing it is off)
    ls = ActuatorLagFromRates(dt=DT)
    iv = ActuatorLagFromRates(dt=DT, instrumented=True)
    for w, tau in calibration_axis(20.0, DT, J, 0.002, 0.03, 0.01, seed=2):
        ls.update(w, tau)
        iv.update(w, tau, instrument=(0.0, 0.0, 0.0))
    # THEN it falls back to least squares, to the last bit
    assert iv.fit_at(0.03)[0][0].inertia == ls.fit_at(0.03)[0][0].inertia
    assert iv.estimate().axes[0].lag.time_constant == ls.estimate().axes[0].lag.time_constant


def test_the_instrumented_estimator_needs_a_finite_instrument():
    est = ActuatorLagFromRates(dt=DT, instrumented=True)
    with pytest.raises(ValueError, match="instrument"):
        est.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert est.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), instrument=(math.nan, 0.0, 0.0)) is False
