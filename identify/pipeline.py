"""From a log's samples to the identification result: segments, fits, verdicts (no I/O).

``identify_samples`` returns an :class:`Identification`: the JSON-ready ``result`` (the keys of
docs/identify.md) and the fits behind it (for plots).

Absolute inertia, two ways:

* the command is a torque in N m (ARC's telemetry): J is an inertia already, in the units of the
  onboard's thrust model; with ``mass`` it is scaled by m g / (the logged hover thrust), which
  removes any error of the onboard's kn or motor gain (thrust and torque share kn n^2);
* the log has the motor outputs and a rotor geometry is known (``airframe``, or PX4's CA_ROTOR*
  parameters): the torque is rebuilt from the motors, B kn_eff s_i, with s_i = (u_i n_max)^2 for
  an ARC airframe (outputs are speeds / max_speed) or PX4's thrust model (1 - f) u + f u^2
  (THR_MDL_FAC = f), and kn_eff calibrated by ``calibrate_kn`` with ``mass``; the rates
  estimator then fits that torque and its J is the inertia in kg m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from identify.logs.common import MissingData, px4_geometry
from identify.fit import G_DEFAULT, HoverFit, RatesFit, fit_hover_thrust, fit_hover_form, fit_mass, \
    fit_rates, hold_fraction, kn_from_hover, resample
from identify.esc_lag import fit_motor_lag
from identify.model import AxisModel, LogSamples
from identify.segments import airborne_segments, refine_airborne
from identify.verdict import LAG_MIN_PERIODS, axis_models, hover_verdict, suggestions

__all__ = ["Identification", "esc_gains", "identify_samples", "px4_geometry"]


@dataclass(frozen=True)
class Identification:
    result: dict
    models: list[AxisModel]
    rates: RatesFit | None
    hover: HoverFit | None
    inertia_fit: RatesFit | None


def _torque_matrix(rotors, km: float) -> np.ndarray:
    """Rows L, M, N per unit rotor thrust (onboard.control.allocation's convention)."""
    return np.array([[-y for x, y, z, s in rotors], [x for x, y, z, s in rotors],
                     [s * km for x, y, z, s in rotors]])


def _segments_json(t_s, airborne):
    return [{"start_s": round(s.t_start_s, 3), "stop_s": round(s.t_stop_s, 3)}
            for s in airborne_segments(t_s, airborne)]


def _num(x, digits=6):
    if x is None or not isinstance(x, (int, float)) or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def _axis_json(m: AxisModel) -> dict:
    eff_ci = m.ci.get("effectiveness")
    return {
        "effectiveness": _num(m.effectiveness),
        "effectiveness_ci": [_num(v) for v in eff_ci] if eff_ci else None,
        "lag_s": _num(m.time_constant_s),
        "damping": _num(m.damping_per_s),
        "bias": _num(m.bias),
        "r2_holdout": _num(m.r2_heldout, 4),
        "r2_holdout_all": _num(m.r2_heldout_all, 4),
        "excited_s": _num(m.excited_s, 4),
        "identified": m.identified["effectiveness"],
        "reason": m.reasons["effectiveness"],
        "lag_identified": m.identified["lag"],
        "lag_reason": m.reasons["lag"],
        "damping_identified": m.identified["damping"],
    }


def identify_samples(s: LogSamples, *, airframe=None, mass: float | None = None, motor_gain=1.0,
                     g: float = G_DEFAULT) -> Identification:
    """Everything a log tells; ``airframe`` an onboard.airframe.Airframe, ``mass`` kg, ``motor_gain``
    the motors' K (speed reached per speed commanded), one for all or one per rotor (the vehicle
    file's [motors] gain or gains)."""
    dt = 1.0 / s.rate_hz if s.rate_hz > 0 else math.nan
    notes = list(s.notes)
    rotors = km = None
    if airframe is not None:
        rotors, km = airframe.rotors, airframe.km
    elif s.parameters and px4_geometry(s.parameters):
        rotors = px4_geometry(s.parameters)
        km = abs(s.parameters.get("CA_ROTOR0_KM", 0.05))
    if not np.isfinite(s.command).any():
        s = _command_from_motors(s, airframe, rotors, km)
    else:
        s = _achieved_where_saturated(s, airframe, rotors, km, notes)
    airborne = refine_airborne(s.t_s, s.thrust, s.accel, s.airborne) if np.isfinite(s.accel).any() else (
        s.airborne & (np.nan_to_num(s.thrust) > 0.0))
    loop_rate = _loop_rate_hz(s.parameters)
    hold = hold_fraction(s.rate_hz, loop_rate)
    if loop_rate is None and len(s.t_s) > 10:
        notes.append("the loop rate is not in the log (IMU_GYRO_RATEMAX, SCHED_LOOP_RATE): its commands are "
                     "taken as snapshots of a much faster loop")
    u = (resample(s.t_s, s.gyro, s.command, airborne, s.rate_hz, s.thrust, hold, s.rate_sp)
         if len(s.t_s) > 10 and s.rate_hz > 0 else None)
    airborne_s = float(u.learn.sum() * u.dt_s) if u is not None else 0.0
    rates = fit_rates(u) if u is not None and airborne_s > 0.0 else None
    absolute_cmd = s.autopilot == "arc"
    models = axis_models(rates, airborne_s, s.rate_hz, absolute=False)
    # hover thrust: specific-force form where there is an accelerometer, hover form otherwise
    hover = None
    if airborne_s > 0.0:
        if np.isfinite(s.accel).any():
            thrust = _lagged_collective(s, airframe, models, airborne, hold, notes)
            hover = fit_hover_thrust(s.t_s, thrust, s.accel, airborne, dt, g)
        elif s.tilt_cos is not None:
            hover = fit_hover_form(s.t_s, s.thrust, s.tilt_cos, airborne, dt, g)
    hv = hover_verdict(hover, airborne_s)

    mass_est = motor_tau = None
    if (airframe is not None and airborne_s > 0.0 and s.esc_rad_s is not None and s.motors is not None
            and s.esc_rad_s.shape[1] == s.motors.shape[1]):
        ml, taken = fit_motor_lag(s.motors, s.esc_rad_s, airframe.max_speed, airborne, dt, hold, loop_rate)
        v = ml.vehicle
        t_fit = v.time_constant if v.identified else v.best_fit
        ok, reason = v.identified, v.reason
        if ok and t_fit < LAG_MIN_PERIODS * dt:
            # the logged command is a snapshot held over the period: a lag shorter than that hold
            # is not told apart from it, however many ESC samples there are
            ok, reason = False, (f"the log's rate ({1.0 / dt:.0f} Hz) is too low for the lag: a time constant "
                                 f"below {LAG_MIN_PERIODS:.0f} sample periods ({1000 * LAG_MIN_PERIODS * dt:.0f} "
                                 f"ms) cannot be told from the command's hold (fit: {1000 * t_fit:.0f} ms)")
        motor_tau = {"value": _num(t_fit), "identified": ok, "rel_std": _num(v.rel_std), "reason": reason,
                     "source": "ESC speeds"}
        if taken > 0.0:
            notes.append(f"motor lag from the ESC speeds: the share of the logged outputs' snapshot noise "
                         f"({taken:.1f} rad/s rms) the motors never saw taken out")
    inertia = kn = None
    inertia_fit = inertia_models = None
    if mass is not None and rates is not None:
        if absolute_cmd and hover is not None and hv["identified"]:
            scale = mass * g / hover.value            # true weight / the onboard's hover thrust (N)
            inertia_models = axis_models(rates, airborne_s, s.rate_hz, absolute=True)
            inertia = _inertia_json(inertia_models, scale)
            kn_note = f"torque scaled by m g / hover thrust = {scale:.4f}"
            notes.append(kn_note)
        elif s.motors is not None and rotors is not None and np.isfinite(s.accel).any() \
                and s.motors.shape[1] == len(rotors):
            mot = np.nan_to_num(s.motors)
            torque_hold = hold
            if airframe is not None:
                speeds = mot * airframe.max_speed
                gains = esc_gains(s, airframe, airborne)
                if gains is None and np.ndim(motor_gain) == 1 and len(motor_gain) == airframe.n_rotors:
                    # no ESC telemetry, the airframe's own per-motor gains: each rotor's torque weighed
                    # by its K_i^2 (kn is calibrated after, so only their ratios count). A drawn long
                    # quad without ESC, gains 0.98-1.05: pitch inertia -7.5 % with one gain, -4.3 % with its own
                    speeds = speeds * np.asarray(motor_gain, dtype=float)
                    notes.append("motor gains from the airframe file: " + ", ".join(f"{k:.3f}" for k in motor_gain))
                elif gains is not None:
                    # a motor reaches K_i of its command (or the autopilot divides K_i out of its
                    # outputs): each motor's thrust is kn (K_i u_i n_max)^2, K_i from its ESC speeds
                    speeds = speeds * gains
                    notes.append("motor gains from the ESC speeds: " + ", ".join(f"{k:.3f}" for k in gains))
                lag, lag_src = _rates_lag(models), "the rates' lag"
                if lag is None and motor_tau is not None and motor_tau["identified"]:
                    # the rates' lag is the one to align the torque with the gyro (it holds the
                    # sensor's delays too: drawn ESC vehicles' inertia 1-2 % lower with the ESC's
                    # lag); where no axis tells it, the ESC speeds' lag of the same outputs
                    lag, lag_src = motor_tau["value"], "the ESC speeds' lag"
                if lag is not None:
                    speeds = _rotor_speeds(s.t_s, speeds, lag, hold)
                    torque_hold = 0.0       # the speeds are a smooth response now, not held commands
                    notes.append(f"rotor speeds for the inertia: each output through a {1000 * lag:.1f} ms lag "
                                 f"({lag_src}), then squared")
                speeds2 = speeds ** 2
            else:
                f = s.parameters.get("THR_MDL_FAC", 0.0)
                speeds2 = (1.0 - f) * mot + f * mot * mot
            try:
                kn = kn_from_hover(speeds2.sum(axis=1), s.accel, airborne, mass, g)
            except ValueError as exc:
                notes.append(f"kn not calibrated: {exc}")
            if kn is not None:
                torque = (_torque_matrix(rotors, km) @ (kn * speeds2).T).T
                ui = resample(s.t_s, s.gyro, torque, airborne, s.rate_hz, s.thrust, torque_hold, s.rate_sp)
                inertia_fit = fit_rates(ui)
                inertia_models = axis_models(inertia_fit, airborne_s, s.rate_hz, absolute=True)
                inertia = _inertia_json(inertia_models, 1.0)
        if inertia is None and inertia_models is not None:
            notes.append("inertia not identified: " + "; ".join(
                f"{m.axis}: {m.reasons['inertia']}" for m in inertia_models if not m.identified["inertia"]))
        elif inertia is None:
            notes.append("inertia: needs the motor outputs and a rotor geometry (--airframe or CA_ROTOR*), "
                         "or ARC's torque telemetry, and the accelerometer")
    if airframe is not None and airborne_s > 0.0 and np.isfinite(s.accel).any():
        if s.esc_rad_s is not None and s.esc_rad_s.shape[1] == airframe.n_rotors:
            thrust_n = airframe.kn * np.sum(s.esc_rad_s ** 2, axis=1)
            src = "ESC speeds"
        elif s.motors is not None and s.motors.shape[1] == airframe.n_rotors:
            gains = np.broadcast_to(np.asarray(motor_gain, dtype=float), (airframe.n_rotors,))
            thrust_n = airframe.kn * np.sum((gains * s.motors * airframe.max_speed) ** 2, axis=1)
            src = ("commanded speeds x motor gain " + (f"{motor_gain:g}" if np.ndim(motor_gain) == 0 else
                   "per motor " + ", ".join(f"{k:g}" for k in gains)))
        else:
            thrust_n = None
        if thrust_n is not None:
            mf = fit_mass(s.t_s, thrust_n, s.accel, airborne, dt, g)
            if mf is not None:
                half = (mf.ci[1] - mf.ci[0]) / 2.0
                mass_est = {"value": _num(mf.value), "ci": [_num(v) for v in mf.ci], "source": src,
                            "identified": bool(math.isfinite(mf.value) and half <= 0.05 * mf.value),
                            "reason": "" if math.isfinite(mf.value) and half <= 0.05 * mf.value
                            else "the halves disagree by more than 10 %"}
                if src != "ESC speeds":
                    # the interval is the log's; the motors' own gains are not in it: without ESC
                    # telemetry the thrust is kn (K u n_max)^2 with K the file's, and each 1 % of the
                    # motors' mean K^2 away from it is 1 % of mass (drawn motors 4-9 % apart: 3-15 %)
                    mass_est["note"] = ("from the commanded speeds: the motors' true gains are not logged, a mean "
                                        "gain off by 1 % puts the mass 2 % off")
    if motor_tau is None:
        lags = [m for m in models if m.identified["lag"]]
        motor_tau = ({"value": _num(float(np.median([m.time_constant_s for m in lags]))), "identified": True,
                      "source": "rates (motor lag plus loop delays)", "reason": ""} if lags else
                     {"value": None, "identified": False, "source": "rates",
                      "reason": "; ".join(sorted({m.reasons["lag"] for m in models})) or "not determined"})
    if inertia is not None and inertia_models is not None:
        # the models the gain design sees carry the absolute inertia where it was identified
        scale = inertia.get("scale", 1.0)
        models = [replace(m, inertia_kg_m2=im.inertia_kg_m2 * scale,
                          identified={**m.identified, "inertia": True}, reasons={**m.reasons, "inertia": ""},
                          ci={**m.ci, "inertia": tuple(v * scale for v in im.ci["inertia"])})
                  for m, im in zip(models, inertia_models)]
    autopilot_estimate = None
    if s.hover_estimate is not None and airborne.any():
        vals = s.hover_estimate[airborne]
        vals = vals[np.isfinite(vals)]
        if len(vals):
            autopilot_estimate = {"hover_thrust": _num(float(np.median(vals))), "source": "hover_thrust_estimate"}
    if autopilot_estimate is None and s.parameters.get("MOT_THST_HOVER") is not None and s.source == "dataflash":
        autopilot_estimate = {"hover_thrust": _num(s.parameters["MOT_THST_HOVER"]), "source": "MOT_THST_HOVER"}
    result = {
        "log": {"format": s.source, "autopilot": s.autopilot, "vehicle": s.vehicle_type,
                "rate_hz": _num(s.rate_hz, 4), "duration_s": _num(float(s.t_s[-1] - s.t_s[0]), 5),
                "airborne_from": s.airborne_source, "notes": notes},
        "airborne_s": _num(airborne_s, 4),
        "segments": _segments_json(s.t_s, airborne),
        "axes": {m.axis: _axis_json(m) for m in models},
        "hover_thrust": {"value": _num(hv["value"], 4), "ci": [_num(v, 4) for v in hv["ci"]] if hv["ci"] else None,
                         "identified": hv["identified"], "reason": hv["reason"],
                         "unit": "N" if absolute_cmd else "normalised"},
        "inertia": inertia,
        "mass": mass_est,
        "kn": _num(kn) if kn is not None else None,
        "motor_time_constant": motor_tau,
        "autopilot_estimate": autopilot_estimate,
        "next_time": suggestions(s.autopilot, models, hv, s.rate_hz),
    }
    return Identification(result, models, rates, hover, inertia_fit)


def _lagged_collective(s: LogSamples, airframe, models, airborne: np.ndarray, hold: float, notes: list) -> np.ndarray:
    """The collective thrust the specific force answers: with an ARC airframe and the motor
    outputs, the mean of each rotor's speed through the rates' lag, squared (``_rotor_speeds``),
    mapped onto the logged collective command where no motor is at a limit; else the logged
    command. The thrust lags the command, and goes as n^2: when a manoeuvre swings the rotors far
    apart (a drawn octocopter's yaw manoeuvre, half its rotors near 0.1 and half near 0.85 of full
    speed) the commanded collective is not the thrust (its hover thrust came out 3 % high)."""
    lag = _rates_lag(models)
    if (airframe is None or lag is None or s.motors is None or s.motors.shape[1] != airframe.n_rotors
            or not np.isfinite(s.thrust).any()):
        return s.thrust
    u = np.clip(np.nan_to_num(s.motors), 0.0, 1.0)
    collective = np.mean(_rotor_speeds(s.t_s, u, lag, hold) ** 2, axis=1)
    free = airborne & np.isfinite(s.thrust) & ~((u <= SATURATION_MARGIN) | (u >= 1.0 - SATURATION_MARGIN)).any(axis=1)
    if free.sum() < 50:
        return s.thrust
    coef, *_ = np.linalg.lstsq(np.column_stack([collective[free], np.ones(int(free.sum()))]), s.thrust[free],
                               rcond=None)
    if not (np.all(np.isfinite(coef)) and coef[0] > 0.0):
        return s.thrust
    notes.append("hover thrust: the collective of the rotor speeds through the rates' lag, squared")
    return coef[0] * collective + coef[1]


def _rates_lag(models) -> float | None:
    """The median lag of the axes whose lag the rates identify, s; None when none does."""
    lags = [m.time_constant_s for m in models if m.identified["lag"] and m.time_constant_s]
    return float(np.median(lags)) if lags else None


def _rotor_speeds(t_s: np.ndarray, commanded: np.ndarray, lag_s: float, hold: float) -> np.ndarray:
    """Each rotor's speed from its commanded speed through a first-order lag (thesis sec. 3.4,
    n' = (n_cmd - n) / T), the command held over each sample with ``hold`` of the next
    (identify.fit.hold_fraction), integrated exactly per step.

    Why the speed and not the torque: thrust and torque go as n^2, and a PT1 on n is not one on
    n^2 once the rotors swing far from their hover speed. A drawn octocopter's yaw manoeuvre (four
    rotors near 0.1, four near 0.85 of full speed) made a roll torque the linear model missed:
    the true roll torque against a PT1 of the commanded torque, slope 0.82 and R^2 0.90; against
    the speeds lagged and squared, 0.99 and 0.997."""
    cmd = np.asarray(commanded, dtype=float)
    nxt = np.vstack([cmd[1:], cmd[-1:]])
    held = (1.0 - hold) * cmd + hold * nxt
    dt = np.diff(t_s, prepend=t_s[0])
    out = np.empty_like(held)
    n = held[0].copy()
    for k in range(len(held)):
        if k:
            a = -math.expm1(-dt[k] / lag_s) if dt[k] > 0 else 0.0
            n = n + (held[k - 1] - n) * a
        out[k] = n
    return out


def _loop_rate_hz(parameters: dict) -> float | None:
    """The rate loop's rate: PX4's IMU_GYRO_RATEMAX (the rate controller runs on every gyro
    sample), ArduPilot's SCHED_LOOP_RATE; None when the log has neither."""
    for name in ("IMU_GYRO_RATEMAX", "SCHED_LOOP_RATE"):
        v = parameters.get(name)
        if isinstance(v, (int, float)) and math.isfinite(v) and v > 0:
            return float(v)
    return None


def esc_gains(s: LogSamples, airframe, airborne) -> np.ndarray | None:
    """Per motor, its mean ESC speed over its mean commanded speed (u max_speed) while airborne:
    the steady-state gain K_i (the lag does not change the means of a hover); None without ESC."""
    if s.esc_rad_s is None or s.motors is None or s.esc_rad_s.shape != s.motors.shape:
        return None
    have = np.isfinite(s.esc_rad_s).all(axis=1) & airborne & np.isfinite(s.motors).all(axis=1)
    if have.sum() < 10:
        return None
    cmd = s.motors[have].mean(axis=0) * airframe.max_speed
    if not np.all(cmd > 0.0):
        return None
    return s.esc_rad_s[have].mean(axis=0) / cmd


SATURATION_MARGIN = 1e-3    # an output within this of 0 or 1 is at its limit


def _thrust_fraction(s: LogSamples, airframe) -> np.ndarray:
    """Each rotor's thrust as a fraction of its full thrust from the motor outputs: (u)^2 for an
    ARC airframe (outputs are speed / max_speed), else the autopilot's thrust curve (1 - f) u + f u^2
    (f = THR_MDL_FAC or MOT_THST_EXPO)."""
    u = np.clip(np.nan_to_num(s.motors), 0.0, 1.0)
    if airframe is not None:
        return u * u
    f = s.parameters.get("THR_MDL_FAC", s.parameters.get("MOT_THST_EXPO", 0.0))
    return (1.0 - f) * u + f * u * u


def _achieved_where_saturated(s: LogSamples, airframe, rotors, km, notes: list) -> LogSamples:
    """The torque command replaced, where a motor output sits at its limit, by the torque of the
    outputs: the rate loop's setpoint is what it asked for, the outputs what the allocation could
    give, and past a limit the two part (a drawn octocopter's yaw manoeuvre asked for 5.7 times its
    yaw authority; fitted to the setpoint the yaw effectiveness came out 83 % low, to the outputs
    within 1 %). The outputs' torque (identify.authority's normalisation) is scaled to the setpoint
    per axis on the samples where no motor is at a limit (a motor gain the autopilot divides out
    makes them differ by a factor)."""
    if s.motors is None or rotors is None or s.motors.shape[1] != len(rotors) or not np.isfinite(s.motors).any():
        return s
    from identify.authority import normalised_command

    u = np.nan_to_num(s.motors, nan=0.5)
    saturated = ((u <= SATURATION_MARGIN) | (u >= 1.0 - SATURATION_MARGIN)).any(axis=1) & s.airborne
    if not saturated.any():
        return s
    free = s.airborne & ~saturated & np.isfinite(s.command).all(axis=1)
    if free.sum() < 50:
        return s
    fraction = _thrust_fraction(s, airframe)
    rebuilt = normalised_command(fraction, rotors, km)
    command = s.command.copy()
    ones = np.ones(int(free.sum()))
    for a in range(3):
        coef, *_ = np.linalg.lstsq(np.column_stack([rebuilt[free, a], ones]), s.command[free, a], rcond=None)
        if np.all(np.isfinite(coef)) and coef[0] > 0.0:
            command[saturated, a] = coef[0] * rebuilt[saturated, a] + coef[1]
    thrust = s.thrust
    ok = free & np.isfinite(s.thrust)
    if ok.sum() >= 50:
        # the collective too (the hover fit's thrust): a clipped motor gives less than was asked
        collective = fraction.mean(axis=1)
        coef, *_ = np.linalg.lstsq(np.column_stack([collective[ok], np.ones(int(ok.sum()))]), s.thrust[ok], rcond=None)
        if np.all(np.isfinite(coef)) and coef[0] > 0.0:
            thrust = np.where(saturated, coef[0] * collective + coef[1], s.thrust)
    notes.append(f"{100.0 * saturated.sum() / max(int(s.airborne.sum()), 1):.0f} % of the airborne samples have a "
                 "motor at its limit: the torque and thrust commands are taken from the motor outputs there")
    return replace(s, command=command, thrust=thrust)


def _command_from_motors(s: LogSamples, airframe, rotors, km) -> LogSamples:
    """A log without a torque command: the normalised torque command of the motor outputs, as
    PX4's torque setpoint and ArduPilot's RATE.*Out normalise it (identify.authority): each rotor's
    thrust as a fraction of its full thrust, (u)^2 for an ARC airframe (outputs are speed /
    max_speed), else the autopilot's thrust curve (1 - f) u + f u^2 (f = THR_MDL_FAC or
    MOT_THST_EXPO), through the geometry's torque rows over the torque authority. So the
    effectiveness is per unit command, as from every other log, and the gain designs get the
    plant they design for (the N m of B kn (u n_max)^2 gave a PX4 P per N m). The collective
    command is the mean thrust fraction."""
    from identify.authority import normalised_command

    if s.motors is None:
        raise MissingData("the log has neither a torque command nor motor outputs")
    if rotors is None or len(rotors) != s.motors.shape[1]:
        raise MissingData(f"the log has no torque command: it is rebuilt from its {s.motors.shape[1]} motor outputs "
                          "with the rotor geometry: give --airframe FILE with as many rotors")
    fraction = _thrust_fraction(s, airframe)
    return replace(s, command=normalised_command(fraction, rotors, km), thrust=fraction.mean(axis=1))


def _inertia_json(models: list[AxisModel], scale: float) -> dict | None:
    if not all(m.identified["inertia"] for m in models):
        return None
    return {"value": [_num(m.inertia_kg_m2 * scale) for m in models], "scale": scale,
            "ci": [[_num(v * scale) for v in m.ci["inertia"]] for m in models],
            "identified": True, "reason": "", "unit": "kg m^2"}

