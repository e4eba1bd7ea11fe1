"""The motors' time constant from a log's motor outputs and ESC speeds: the onboard's
``MotorLagEstimator`` over the logged samples, with the logged outputs' snapshot noise taken out.

Pure functions over arrays; no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from onboard.estimation.motor_lag import MotorLagEstimator

__all__ = ["LAG_RANGE_AGREE", "fit_motor_lag", "snapshot_noise_var", "white_response_power"]

LAG_RANGE_AGREE = 0.3    # without the loop rate: the lag over every possible loop rate within this of its mean


def snapshot_noise_var(commands: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per column, the variance of the white part of a logged command: e_k = u_k - (u_k-1 + u_k+1) / 2
    has variance 1.5 s^2 for white noise of variance s^2, and the smooth part of the command (a
    manoeuvre, h^2 u'' / 2 per sample) adds little. Samples k with k - 1, k, k + 1 in ``mask``."""
    u = np.asarray(commands, dtype=float)
    if len(u) < 3:
        return np.zeros(u.shape[1])
    ok = mask[:-2] & mask[1:-1] & mask[2:] & np.isfinite(u[:-2]).all(axis=1) & np.isfinite(u[2:]).all(axis=1) \
        & np.isfinite(u[1:-1]).all(axis=1)
    if ok.sum() < 10:
        return np.zeros(u.shape[1])
    e = u[1:-1][ok] - 0.5 * (u[:-2][ok] + u[2:][ok])
    return np.mean(e * e, axis=0) / 1.5


def white_response_power(candidates, dt: float, hold: float) -> np.ndarray:
    """Per candidate T, the sum of squares of the motor model's response (MotorLagEstimator's eq. 1,
    alpha = 1 - exp(-dt / T)) to one unit sample of a white input held as ``resample`` holds it,
    (1 - hold) w_k + hold w_k+1: its response g_0 = alpha hold, g_j = alpha (1 - hold alpha)
    (1 - alpha)^(j - 1), so sum g^2 = alpha^2 hold^2 + alpha^2 (1 - hold alpha)^2 / (1 - (1 - alpha)^2)."""
    a = -np.expm1(-dt / np.asarray(candidates, dtype=float))
    return a * a * hold * hold + a * a * (1.0 - hold * a) ** 2 / (1.0 - (1.0 - a) ** 2)


def fit_motor_lag(motors: np.ndarray, esc_rad_s: np.ndarray, max_speed: float, airborne: np.ndarray,
                  dt: float, hold: float = 0.0, loop_rate_hz: float | None = None):
    """Per-motor and vehicle time constant from commanded (motors x max_speed) and ESC speeds.

    ``motors`` are the logged snapshots, held over each period with ``hold`` of the next
    (``hold_fraction``). A log keeps one loop step in r = loop rate / log rate, and the loop's
    answer to the gyro's noise is white at the loop's rate (ARC's 1 kHz loop: lag-1
    autocorrelation 0.04): the snapshot holds one step's noise over r steps, while the motor
    averaged r independent ones. The model driven by the snapshots so carries noise of which a
    share 1 - 1/r the rotors never saw, an error in the regressor that a longer T filters away:
    the fit preferred the smoother answer (a drawn octocopter's 9.7 ms motors, 1 kHz loop: 9.9 ms
    from its commands at 1 kHz, 34 ms from their 250 Hz snapshots, 70 ms from their 50 Hz ones, at
    every ESC rate). The expected contribution of that share to each candidate's sum of squares,
    (1 - 1/r) s^2 sum g_j^2 per ESC sample (``snapshot_noise_var``, ``white_response_power``), is
    taken out of the estimator's sums before its estimate (bias-compensated least squares; the
    same motors: 11.7 ms from the 250 Hz log).

    Without the loop rate (``loop_rate_hz`` None) r is unknown: the fit is made for r = 1 (no
    correction) and r = 2 (half the noise aliased; a faster loop aliases up to all of it), and the
    time constant is identified only where the two lie within LAG_RANGE_AGREE / 2 of their mean,
    so that the whole range of r stays within LAG_RANGE_AGREE; the r = 2 fit is reported.

    Returns (MotorLagResult, the snapshot noise taken out, rad/s rms over the motors, 0 for none)."""
    m = motors.shape[1]
    cmd = np.nan_to_num(np.asarray(motors, dtype=float)) * max_speed
    held = (1.0 - hold) * cmd + hold * np.vstack([cmd[1:], cmd[-1:]])
    have = np.isfinite(esc_rad_s).any(axis=1) & airborne     # the estimator skips a NaN motor
    sig2 = snapshot_noise_var(cmd, airborne)
    est = MotorLagEstimator(m, max_speed, forgetting_time=1e9)
    for c, n, f in zip(held.tolist(), esc_rad_s.tolist(), have.tolist()):
        if f:
            est.update(n)
        est.predict(c, dt)
    sums = [[list(row) for row in est._s_mm[i]] for i in range(m)]
    power = white_response_power(est.candidates, dt, hold)

    def estimate(share: float):
        """The estimate with ``share`` of the snapshot noise taken out; None where that leaves a
        candidate explaining more than the ESC speeds hold (a share larger than the log's)."""
        for i in range(m):
            if share <= 0.0 or not est._s_w[i] > 0.0:   # nothing to take out, or a motor never learnt
                est._s_mm[i] = [list(row) for row in sums[i]]
                continue
            # no forgetting: the weights are ~1, S_w the count of ESC samples the motor learnt from
            cut = [est._s_w[i] * share * sig2[i] * p for p in power]
            for l, row in enumerate(sums[i]):
                new = [v - c for v, c in zip(row, cut)]
                if any(not (b > 0.0 and a * a / b <= est._s_nn[i]) for a, b in zip(est._s_nm[i][l], new)):
                    return None
                est._s_mm[i][l] = new
        return est.estimate()

    if loop_rate_hz is not None and loop_rate_hz > 0.0:
        share = 1.0 - 1.0 / max(1.0, loop_rate_hz * dt)
        got = estimate(share) if share > 0.0 else est.estimate()
        if got is None:
            got = estimate(0.0)
            got = replace(got, vehicle=replace(got.vehicle, identified=False, time_constant=got.vehicle.best_fit,
                                               reason="the logged outputs' snapshot noise exceeds what the ESC "
                                                      "speeds show: the lag is not separable from it"))
        return got, (math.sqrt(float(np.mean(sig2)) * share) if share > 0.0 else 0.0)
    plain = estimate(0.0)
    half = estimate(0.5)
    if half is None:
        half = replace(plain, vehicle=replace(plain.vehicle, identified=False, time_constant=plain.vehicle.best_fit,
                                              reason="the loop rate is not in the log and the outputs' snapshot "
                                                     "noise exceeds what the ESC speeds show"))
        return half, 0.0
    t_a, t_b = plain.vehicle.best_fit, half.vehicle.best_fit
    if half.vehicle.identified and not (abs(t_a - t_b) <= 0.5 * LAG_RANGE_AGREE * 0.5 * (t_a + t_b)):
        half = replace(half, vehicle=replace(
            half.vehicle, identified=False, time_constant=t_b,
            reason=(f"the loop rate is not in the log: the share of the outputs' snapshot noise the motors never "
                    f"saw is unknown, and the lag moves with it ({1000 * t_a:.0f} ms for none, {1000 * t_b:.0f} ms "
                    "for half)")))
    return half, math.sqrt(float(np.mean(sig2)) * 0.5)
