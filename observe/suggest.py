"""From the stream's samples to what the observer reports: arc-identify's pipeline, the gain design
for the autopilot, and the closed-loop check of its current gains and of the suggestion (no I/O)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from identify.gains import AP_AXIS, PX4_AXIS, PX4_DGYRO_CUTOFF_HZ, PX4_RISE_TIME_S, PX4_YAW_RISE_MIN_S, Pid, Plant, \
    closed_loop_check, design_ardupilot, design_px4
from identify.logs.mavlink_messages import RotorModel, rotor_model_from_params, samples_from_messages
from identify.model import AXES
from identify.pipeline import esc_gains, identify_samples      # the motor gains as arc-identify measures them
from identify.segments import refine_airborne

__all__ = ["current_pid", "identify_and_suggest", "motor_gains_from_esc", "rotor_model"]

FLAG_EFFECTIVENESS, FLAG_LAG, FLAG_DAMPING, FLAG_SUGGESTION, FLAG_CURRENT = 1, 2, 4, 8, 16


def rotor_model(airframe, motor_gain: float, params: dict) -> RotorModel | None:
    """The airframe file's rotors (outputs are speeds / max speed: thrust ~ (K u)^2), else PX4's CA_ROTOR*."""
    if airframe is not None:
        return RotorModel(tuple(tuple(r) for r in airframe.rotors), airframe.km, expo=1.0, gain=motor_gain,
                          source=f"the airframe file, motor gain {motor_gain:g}")
    return rotor_model_from_params(params)


def motor_gains_from_esc(samples, airframe):
    """Each motor's gain K_i (speed reached per speed commanded) from the stream's ESC speeds, as
    arc-identify measures it (identify.pipeline), or None: without an airframe file (outputs that
    are not speeds), without ESC speeds for every rotor, or with too few airborne samples. A motor
    that the autopilot's mixer gives 1 / K_i of its share (ARC's own, with ESC telemetry) makes
    thrust (K_i u)^2 of full thrust, not (K u)^2 with the file's common K."""
    if airframe is None or samples.esc_rad_s is None or samples.motors is None \
            or samples.esc_rad_s.shape[1] != len(airframe.rotors):
        return None
    airborne = refine_airborne(samples.t_s, samples.thrust, samples.accel, samples.airborne) \
        if np.isfinite(samples.accel).any() else samples.airborne
    gains = esc_gains(samples, airframe, airborne)
    return gains if gains is not None and np.all(np.isfinite(gains)) and np.all(gains > 0.0) else None


def current_pid(autopilot: str, axis: str, params: dict) -> Pid | None:
    """The autopilot's current rate PID on one axis from its parameters, or None if one is missing."""
    try:
        if autopilot == "px4":
            pre = PX4_AXIS[axis]
            k = params.get(pre + "K", 1.0)
            return Pid(p=k * params[pre + "P"], i=k * params[pre + "I"], d=k * params[pre + "D"],
                       ff=params.get(pre + "FF", 0.0), d_on_error=False,
                       d_cutoff_hz=params.get("IMU_DGYRO_CUTOFF", PX4_DGYRO_CUTOFF_HZ))
        pre = AP_AXIS[axis]
        return Pid(p=params[pre + "P"], i=params[pre + "I"], d=params[pre + "D"], ff=params.get(pre + "FF", 0.0),
                   d_on_error=True, d_cutoff_hz=params.get(pre + "FLTD", 0.0),
                   target_cutoff_hz=params.get(pre + "FLTT", 0.0))
    except KeyError:
        return None


def _loop_rate(autopilot: str, params: dict) -> float:
    if autopilot == "px4":
        return float(params.get("IMU_GYRO_RATEMAX") or 400.0)
    return float(params.get("SCHED_LOOP_RATE") or 400.0)


def identify_and_suggest(snapshot, params: dict, autopilot: str, airframe=None, motor_gain: float = 1.0) -> dict:
    """The identification of a stream snapshot (StreamBuffers.snapshot), the suggestion and the
    per-axis report rows."""
    rotors = rotor_model(airframe, motor_gain, params)
    stream, heartbeats = snapshot

    def samples_with(model):
        return samples_from_messages(stream, heartbeats, params=params, rotor_model=model,
                                     n_motors=len(model.rotors) if model else None, autopilot=autopilot,
                                     source="live", where="the autopilot's stream")

    samples = samples_with(rotors)
    gains = motor_gains_from_esc(samples, airframe)
    if gains is not None:
        rotors = replace(rotors, gain=tuple(float(k) for k in gains),
                         source="the airframe file, motor gains from the ESC speeds " +
                                ", ".join(f"{k:.3f}" for k in gains))
        samples = samples_with(rotors)
    ident = identify_samples(samples, airframe=airframe, motor_gain=motor_gain)
    loop_hz = _loop_rate(autopilot, params)
    design = design_px4 if autopilot == "px4" else design_ardupilot
    suggested, checks = design(ident.models, loop_rate_hz=loop_hz)
    axes_out = []
    for i, (name, model) in enumerate(zip(AXES, ident.models)):
        flags = (FLAG_EFFECTIVENESS * model.identified["effectiveness"] + FLAG_LAG * model.identified["lag"]
                 + FLAG_DAMPING * model.identified["damping"])
        check = checks.get(name, {})
        row = {"axis": i, "effectiveness": model.effectiveness if model.identified["effectiveness"] else None,
               "time_constant": model.time_constant_s if model.identified["lag"] else None,
               "damping": model.damping_per_s if model.identified["damping"] else None,
               "r2_holdout": model.r2_heldout, "reason": model.reasons["effectiveness"] or check.get("reason") or "",
               "current_rise_time": None, "current_overshoot": None, "current_phase_margin": None,
               "suggested_rise_time": None, "suggested_overshoot": None, "suggested_phase_margin": None}
        if check.get("suggestion", True) is not None and "rise_time_s" in check:
            flags |= FLAG_SUGGESTION
            row.update(suggested_rise_time=check["rise_time_s"], suggested_overshoot=check["overshoot_pct"],
                       suggested_phase_margin=check["phase_margin_deg"])
            pid = current_pid(autopilot, name, params)
            if pid is not None:
                target = max(PX4_YAW_RISE_MIN_S, PX4_RISE_TIME_S) if name == "yaw" else PX4_RISE_TIME_S
                cur = closed_loop_check(Plant.from_axis(model), pid, loop_hz, target)
                flags |= FLAG_CURRENT
                row.update(current_rise_time=cur.rise_time_s, current_overshoot=100.0 * cur.overshoot,
                           current_phase_margin=cur.phase_margin_deg)
        row["flags"] = flags
        axes_out.append(row)
    clean = {k: v for k, v in suggested.items() if isinstance(v, (int, float)) and math.isfinite(v)}
    return {"result": ident.result, "suggestion": {"params": clean, "checks": checks}, "axes_out": axes_out,
            "samples": len(samples.t_s), "rate_hz": samples.rate_hz}
