"""The log-side pieces of the identification (identify.fit, identify.pipeline, identify.gains): how a
logged command is held, the couplings, saturated samples, and the gain designs' corner cases.
Each against a closed form or a case built so that the broken version gives another number."""

from __future__ import annotations

import math

import numpy as np
import pytest

from identify.fit import _couplings, _pt1, hold_fraction, resample
from identify.gains import Plant, design_arc, design_ardupilot, design_px4
from identify.model import AxisModel, LogSamples
from identify.pipeline import _achieved_where_saturated

ALL = {"effectiveness": True, "lag": True, "damping": True, "bias": True, "inertia": True}


def test_a_50_hz_log_holds_each_command_from_its_own_sample():
    # GIVEN a 50 Hz log whose times come from integer microseconds (as every log's do)
    t = (np.arange(2000) * 20_000).astype(np.int64) * 1e-6
    command = np.column_stack([np.arange(2000.0)] * 3)
    u = resample(t, np.zeros((2000, 3)), command, np.ones(2000, dtype=bool), 1.0 / np.median(np.diff(t)))
    # THEN grid point k holds sample k (a rounding error below t_k once took sample k - 1: a
    # whole period of delay on 1999 of 2000 points) and the last sample is on the grid
    assert len(u.t_s) == 2000
    np.testing.assert_array_equal(u.command[:, 0], np.arange(2000.0))


def test_a_snapshot_is_held_with_the_share_of_the_next_sample_the_loop_rate_gives():
    # r = loop rate / log rate: the mean over the period of the loop's commands interpolated
    # linearly between snapshots is u_k + (r - 1) / (2 r) (u_k+1 - u_k)
    assert hold_fraction(1000.0, 1000.0) == 0.0          # every loop step logged: held exactly
    assert hold_fraction(250.0, 1000.0) == pytest.approx(0.375)
    assert hold_fraction(50.0, 1000.0) == pytest.approx(0.475)
    assert hold_fraction(250.0, None) == 0.5             # loop rate unknown: a much faster loop
    t = np.arange(5) * 0.004
    u = resample(t, np.zeros((5, 3)), np.column_stack([np.arange(5.0)] * 3), np.ones(5, dtype=bool), 250.0,
                 hold=0.375)
    np.testing.assert_allclose(u.command[:4, 0], np.arange(4.0) + 0.375)


def _lagged(x, dt, lags):
    return [np.column_stack([_pt1(col, t, dt) for col in x.T]) for t in lags]


def test_couplings_recover_a_yaw_share_of_the_roll_command_and_leave_none_where_there_is_none():
    rng = np.random.default_rng(3)
    dt, n = 0.012, 6000
    t = np.arange(n) * dt
    lags = (0.02, 0.05, 0.08)
    # a roll axis driven by its own command, and a yaw command in another band
    roll_cmd = np.sin(2 * math.pi * 0.7 * t) + 0.5 * np.sin(2 * math.pi * 1.9 * t)
    yaw_cmd = np.where((t > 30) & (t < 50), np.sin(2 * math.pi * 0.4 * t), 0.0)
    thrust = 0.02 * np.sin(2 * math.pi * 0.05 * t)
    true_lag = 0.05
    # the body answers roll_cmd - 0.3 yaw_cmd (the yaw command's unequal motors make a roll torque
    # the rate loop cancels), through the lag: J s + D w + b = G (u_roll - 0.3 u_yaw)
    J, D = 0.004, 0.01
    drive = _pt1(roll_cmd - 0.3 * yaw_cmd, true_lag, dt)
    w = np.zeros(n)
    for k in range(1, n):
        w[k] = w[k - 1] + dt * (drive[k - 1] - D * w[k - 1]) / J
    s = np.gradient(w, dt) + rng.normal(0.0, 0.5, n)
    x = np.column_stack([thrust, roll_cmd, np.zeros(n), yaw_cmd])
    mask = t > 2.0
    c = _couplings(_lagged(x, dt, lags), [w] * 3, [s] * 3, mask, n_eff=mask.sum() * dt * 10.0)
    # THEN roll's command holds 0.3 of the yaw command (within 10 %), nothing of the pitch one
    assert c[0, 3] == pytest.approx(0.3, rel=0.1)
    assert c[0, 2] == 0.0 and c[0, 1] == 0.0
    # WHEN the yaw command is another multi-sine of the roll's own frequencies and nothing couples
    yaw_same = 0.8 * np.sin(2 * math.pi * 0.7 * t + 1.0) + 0.4 * np.sin(2 * math.pi * 1.9 * t + 2.0)
    drive = _pt1(roll_cmd, true_lag, dt)
    for k in range(1, n):
        w[k] = w[k - 1] + dt * (drive[k - 1] - D * w[k - 1]) / J
    s = np.gradient(w, dt) + rng.normal(0.0, 0.5, n)
    x = np.column_stack([thrust, roll_cmd, np.zeros(n), yaw_same])
    c = _couplings(_lagged(x, dt, lags), [w] * 3, [s] * 3, mask, n_eff=mask.sum() * dt * 10.0)
    # THEN no coupling is kept (fitted jointly with the own model, 0.6-sized ones appeared)
    assert abs(c[0, 3]) < 0.02


def _samples(command, motors, airborne=None):
    n = len(command)
    return LogSamples(t_s=np.arange(n) * 0.004, gyro=np.zeros((n, 3)), command=command, thrust=np.full(n, 0.5),
                      motors=motors, esc_rad_s=None, accel=np.full((n, 3), np.nan),
                      airborne=np.ones(n, dtype=bool) if airborne is None else airborne, parameters={},
                      rate_hz=250.0, source="ulog", vehicle_type="multirotor")


def test_where_a_motor_is_at_its_limit_the_command_is_what_the_outputs_give():
    from identify.authority import normalised_command

    class Frame:                        # an ARC airframe: outputs are speed / max_speed
        rotors = ((0.2, 0.2, 0.0, 1), (-0.2, -0.2, 0.0, 1), (0.2, -0.2, 0.0, -1), (-0.2, 0.2, 0.0, -1))
        km = 0.016
    rng = np.random.default_rng(1)
    n = 400
    motors = np.clip(0.6 + 0.05 * rng.normal(size=(n, 4)), 0.0, 1.0)
    motors[300:] = [1.0, 0.0, 0.95, 0.2]         # the last 100 samples clipped: yaw asked for far more
    achieved = normalised_command(motors ** 2, Frame.rotors, Frame.km)
    setpoint = achieved.copy()
    setpoint[300:] = [0.1, 0.2, 5.0]             # what the rate loop asked for
    out = _achieved_where_saturated(_samples(setpoint, motors), Frame, Frame.rotors, Frame.km, notes := [])
    np.testing.assert_allclose(out.command[:300], setpoint[:300])
    np.testing.assert_allclose(out.command[300:], achieved[300:], atol=1e-9)
    assert "motor at its limit" in notes[0]


def _models(damping=0.0, lag=0.03, b=(300.0, 300.0, 25.0), j=(0.005, 0.005, 0.009)):
    ok = dict(ALL, lag=lag is not None)
    return [AxisModel(a, bb, lag, None, damping, 0.0, jj, dict(ok), {"lag": "" if lag else "not identified"}, 0.99)
            for a, bb, jj in zip(("roll", "pitch", "yaw"), b, j)]


def test_a_negative_damping_gives_no_negative_feed_forward():
    # PX4's MC_*RATE_FF and ArduPilot's ATC_RAT_*_FF have a minimum of 0; a damping below zero is
    # a misfit (rotor drag only damps): the plant takes none, the FF is 0, not -a / b
    assert Plant.from_axis(_models(damping=-1.5)[0]).a == 0.0
    px4, _ = design_px4(_models(damping=-1.5))
    ap, _ = design_ardupilot(_models(damping=-1.5))
    assert all(px4[f"MC_{a}RATE_FF"] == 0.0 for a in ("ROLL", "PITCH", "YAW"))
    assert all(ap[f"ATC_RAT_{a}_FF"] == 0.0 for a in ("RLL", "PIT", "YAW"))
    # a positive damping keeps FF = a / b: the input that holds a rate against it
    px4, _ = design_px4(_models(damping=2.0))
    assert px4["MC_ROLLRATE_FF"] == pytest.approx(2.0 / 300.0)


def test_the_arc_design_holds_the_damping_and_finds_k_without_an_identified_lag():
    # GIVEN identified axes with rotor damping (2 1/s) and, the second time, no identified lag
    for models in (_models(damping=2.0), _models(damping=2.0, lag=None)):
        params, checks = design_arc(models)
        # THEN every check passes: the law's D w_ref feed-forward (ARC_DAMP = 1) holds the damping
        # (simulated without it, the P term alone stops 7 % short and the rise is never reached),
        # and a loop gain above 1 up to the Nyquist rate reads as no margin, not as 180 deg (it
        # stopped the search for K at its 1e-4 floor)
        assert params["ARC_DAMP"] == 1 and params["ARC_K"] > 1e-3
        for axis, check in checks.items():
            assert check["passed"], (axis, check)
            assert check["phase_margin_deg"] >= 45.0 and check["overshoot_pct"] <= 15.0


def test_a_lag_the_log_does_not_identify_is_assumed_not_taken_as_none():
    from dataclasses import replace

    # GIVEN a 25 Hz log's axes: the lag not identified, the shortest it could tell 80 ms
    unknown = [replace(m, lag_assumed_s=0.08) for m in _models(damping=2.0, lag=None)]
    none, _ = design_arc(_models(damping=2.0, lag=None))
    assumed, checks = design_arc(unknown)
    # THEN the design keeps its margin against 80 ms (taken as none, over ten times the gain)
    # and leaves ARC_MOT_TAU to be learnt in flight (-1) rather than 0 (no actuator model)
    assert assumed["ARC_K"] < 0.1 * none["ARC_K"]
    assert assumed["ARC_MOT_TAU"] == -1.0
    # (an 80 ms lag cannot rise in 0.14 s: the check says so rather than passing a lag-free model)
    assert all(c["stable"] and c["phase_margin_deg"] >= 45.0 for c in checks.values())
    assert not checks["roll"]["passed"] and checks["roll"]["rise_time_s"] > 0.14 * 1.2
    _, px4 = design_px4(unknown)
    assert any("assumes 80 ms" in text for text in px4["roll"]["assumptions"])


def test_white_response_power_is_the_sum_of_squares_of_the_held_models_impulse_response():
    from identify.esc_lag import white_response_power
    dt, hold = 0.004, 0.375
    for tau in (0.005, 0.03, 0.15):
        a = 1.0 - math.exp(-dt / tau)
        w = np.zeros(2000)
        w[1] = 1.0
        x = (1.0 - hold) * w + hold * np.concatenate([w[1:], [0.0]])
        m, total = 0.0, 0.0
        for xk in x:                     # MotorLagEstimator's eq. 1, step by step
            total += m * m
            m += a * (xk - m)
        assert white_response_power([tau], dt, hold)[0] == pytest.approx(total, rel=1e-9)


def _snapshot_flight(tau, seconds=24.0, loop_hz=1000, log_hz=250, esc_hz=31.0, noise=0.05, seed=5):
    """Two motors of time constant ``tau`` driven at ``loop_hz`` by a manoeuvre plus white noise (a
    rate loop answering the gyro's noise), logged as snapshots at ``log_hz``, ESC speeds at ``esc_hz``."""
    rng = np.random.default_rng(seed)
    n = int(seconds * loop_hz)
    t = np.arange(n) / loop_hz
    base = 0.5 + 0.08 * np.column_stack([np.sin(2 * math.pi * 0.9 * t), np.sin(2 * math.pi * 1.7 * t + 1.0)])
    step = 0.06 * np.sign(np.sin(2 * math.pi * 0.35 * t))[:, None]
    cmd = base + step + noise * rng.standard_normal((n, 2))
    a = 1.0 - math.exp(-1.0 / (loop_hz * tau))
    speed = np.empty_like(cmd)
    s = cmd[0].copy()
    for k in range(n):                   # the speed before the step's command acts
        speed[k] = s
        s = s + a * (cmd[k] - s)
    r = loop_hz // log_hz
    log_cmd, log_speed, log_t = cmd[::r], speed[::r], t[::r]
    esc = np.full(log_speed.shape, np.nan)
    last = -1.0
    for k, tk in enumerate(log_t):
        if tk - last >= 1.0 / esc_hz - 1e-9:
            esc[k] = log_speed[k]
            last = tk
    return log_cmd, esc, np.ones(len(log_t), dtype=bool), 1.0 / log_hz


def test_the_motor_lag_from_snapshots_takes_out_the_noise_the_motors_never_saw():
    from identify.esc_lag import fit_motor_lag
    # GIVEN 10 ms motors whose 1 kHz commands carry white noise, logged at 250 Hz with ESC at 31 Hz
    tau = 0.010
    motors, esc, air, dt = _snapshot_flight(tau)
    hold = hold_fraction(250.0, 1000.0)
    fixed, taken = fit_motor_lag(motors, esc, 1.0, air, dt, hold, 1000.0)
    # the same fit without the correction (a loop at the log's rate: nothing aliased)
    plain, none = fit_motor_lag(motors, esc, 1.0, air, dt, hold, 250.0)
    # THEN the uncorrected fit prefers the smoothed answer, the corrected one the motors' T
    assert none == 0.0 and taken > 0.0
    assert plain.vehicle.best_fit > 1.6 * tau
    assert fixed.vehicle.identified
    assert fixed.vehicle.time_constant == pytest.approx(tau, rel=0.2)


def test_without_the_loop_rate_a_motor_lag_the_snapshot_noise_moves_is_not_identified():
    from identify.esc_lag import fit_motor_lag
    motors, esc, air, dt = _snapshot_flight(0.010)
    got, _ = fit_motor_lag(motors, esc, 1.0, air, dt, 0.5, None)
    assert not got.vehicle.identified
    assert "loop rate is not in the log" in got.vehicle.reason, got.vehicle.reason


def _per_motor_vehicle(tmp_path, gains_line):
    from sim.vehicle_file import shipped_vehicle
    text = open(shipped_vehicle("hummingbird")).read()
    assert "[motors]" in text
    path = tmp_path / "v.toml"
    path.write_text(text.replace("[motors]", "[motors]\n" + gains_line, 1))
    return path


def test_per_motor_gains_of_the_airframe_file_weigh_each_motor_in_the_mass(tmp_path):
    from identify.cli import _load_airframe
    from identify.pipeline import identify_samples
    gains = (0.92, 1.0, 1.05, 0.97)
    airframe, got = _load_airframe(str(_per_motor_vehicle(tmp_path, f"gains = {list(gains)}")))
    assert got == gains
    with pytest.raises(ValueError, match="one per rotor"):
        _load_airframe(str(_per_motor_vehicle(tmp_path, "gains = [1.0, 1.0]")))
    # GIVEN a hover in which each motor's command carries 1 / K_i (the rate loop evens the thrusts)
    mass, n = 0.5, 2000
    t = np.arange(n) / 50.0
    share = mass * 9.80665 / (airframe.n_rotors * airframe.kn)          # (K_i u_i n_max)^2 per rotor
    motors = np.tile([math.sqrt(share) / (k * airframe.max_speed) for k in gains], (n, 1))
    motors *= 1.0 + 0.01 * np.sin(2 * math.pi * 0.3 * t)[:, None]
    accel = np.column_stack([np.zeros(n), np.zeros(n), -9.80665 * (1.0 + 0.01 * np.sin(2 * math.pi * 0.3 * t)) ** 2])
    s = LogSamples(t_s=t, gyro=np.zeros((n, 3)), command=np.zeros((n, 3)), thrust=np.mean(motors ** 2, axis=1),
                   motors=motors, esc_rad_s=None, accel=accel, airborne=np.ones(n, dtype=bool), parameters={},
                   rate_hz=50.0, source="ulog", vehicle_type="multirotor")
    per_motor = identify_samples(s, airframe=airframe, motor_gain=gains).result["mass"]
    one = identify_samples(s, airframe=airframe, motor_gain=float(np.sqrt(np.mean(np.square(gains))))).result["mass"]
    # THEN the mass with each motor's own gain is the true one; with their rms gain it is not
    assert per_motor["value"] == pytest.approx(mass, rel=1e-3)
    assert abs(one["value"] / mass - 1.0) > 0.002


def test_a_motor_without_esc_samples_leaves_the_others_lag_fitted():
    from identify.esc_lag import fit_motor_lag
    motors, esc, air, dt = _snapshot_flight(0.010)
    esc[:, 1] = np.nan                     # the second ESC never reports
    for loop in (1000.0, None):
        got, _ = fit_motor_lag(motors, esc, 1.0, air, dt, 0.375 if loop else 0.5, loop)
        assert got.motors[1].reason.startswith("too few ESC samples")
    fixed, _ = fit_motor_lag(motors, esc, 1.0, air, dt, 0.375, 1000.0)
    assert fixed.motors[0].identified and fixed.motors[0].time_constant == pytest.approx(0.010, rel=0.25)
