"""The onboard's telemetry: its streams and their MAVLink encoding from the core's public state.

``STREAMS_FAST`` (UDP/TCP) and ``STREAMS_SERIAL`` (a bounded link, which the scheduler slows
further when even these do not fit, e.g. 9600 baud) are the stream periods; ``messages`` encodes
one stream; ``MAV_SEVERITY`` maps the core's event severities to STATUSTEXT's.
"""

from __future__ import annotations

import math

from onboard.events import Severity
from onboard.modes import flight_modes as flight
from onboard.rotation import euler_from_quaternion
from protocol.dialect import mavlink
from protocol.telemetry import StreamSpec

STREAMS_FAST = {
    "HEARTBEAT": StreamSpec(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0, fixed=True),
    "SYS_STATUS": StreamSpec(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 0.5),
    "ATTITUDE": StreamSpec(mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.1),
    "ARC_INERTIA": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_INERTIA, 0.1),
    "ARC_ACTUATOR": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_ACTUATOR, 0.1),
    "ARC_MASS": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MASS, 0.1),
    "ARC_RATE_LOOP": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, 0.04),
    "ARC_MONITOR": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MONITOR, 0.5),
    "NAMED_VALUE_FLOAT": StreamSpec(mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 0.5, frames=4),
}
STREAMS_SERIAL = {
    "HEARTBEAT": StreamSpec(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0, fixed=True),
    "SYS_STATUS": StreamSpec(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    "ATTITUDE": StreamSpec(mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.2),
    "ARC_INERTIA": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_INERTIA, 0.25),
    "ARC_ACTUATOR": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_ACTUATOR, 0.25),
    "ARC_MASS": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MASS, 0.5),
    "ARC_RATE_LOOP": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, 0.1),
    "ARC_MONITOR": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MONITOR, 1.0),
    "NAMED_VALUE_FLOAT": StreamSpec(mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1.0, frames=4),
}

MAV_SEVERITY = {
    Severity.WARNING: mavlink.MAV_SEVERITY_WARNING,
    Severity.NOTICE: mavlink.MAV_SEVERITY_NOTICE,
    Severity.INFO: mavlink.MAV_SEVERITY_INFO,
}


def messages(core, name: str, mav, t: float | None = None) -> list:
    """The messages of stream ``name``, encoded with ``mav`` (time: ``t``, else the core's)."""
    t = core.t if t is None else t
    t_ms = int(t * 1000.0) & 0xFFFFFFFF
    est = core.mrac.estimate
    sup = core.supervisor
    if name == "HEARTBEAT":
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if sup.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        mav_type = mavlink.MAV_TYPE_HEXAROTOR if core.n_rotors == 6 else (
            mavlink.MAV_TYPE_OCTOROTOR if core.n_rotors == 8 else mavlink.MAV_TYPE_QUADROTOR)
        status = mavlink.MAV_STATE_ACTIVE if sup.flying else mavlink.MAV_STATE_STANDBY
        return [mav.heartbeat_encode(mav_type, mavlink.MAV_AUTOPILOT_GENERIC, base, flight.MODE_NUMBER[sup.mode],
                                     status)]
    if name == "SYS_STATUS":
        sensors = 0x7  # 3D gyro, accel, mag
        return [mav.sys_status_encode(sensors, sensors, sensors, core.load_permille,
                                      int(core.battery_voltage * 1000) & 0xFFFF,
                                      int(core.battery_current * 100) if core.battery_current >= 0 else -1,
                                      core.battery_remaining, 0, 0, 0, 0, 0, 0)]
    if name == "ATTITUDE":
        roll, pitch, yaw = euler_from_quaternion(core.quat)
        p, q, r = core.gyro
        return [mav.attitude_encode(t_ms, roll, pitch, yaw, p, q, r)]
    if name == "ARC_INERTIA":
        products = list(est[3:6]) if len(est) == 6 else [0.0, 0.0, 0.0]
        exc = core.excitation
        return [mav.arc_inertia_encode(t_ms, [_finite(x) for x in est[:3]], [_finite(x) for x in products],
                                       [_finite(x) for x in exc.axis_excitation], exc.converged_mask,
                                       0x7 if core.adapting else 0, int(core.params["ARC_CTRL"]),
                                       int(core.params["ARC_MOD"]), core.mrac.n_params,
                                       core.inertia_flags(), exc.physical_mask(est))]
    if name == "ARC_ACTUATOR":
        return [actuator_message(core, mav, t_ms)]
    if name == "ARC_MASS":
        m = core.mass
        flags = ((1 if core.mass_learning else 0) | (0 if core.mass_plausible or not core.mass_learned else 2)
                 | (4 if core.mass_learned and core.mass_for_control() != m.mass else 0)
                 | (8 if core.kn_calibration else 0))
        kn = core.kn_estimate if core.kn_estimate is not None else m.kn
        return [mav.arc_mass_encode(t_ms, _finite(m.mass), _finite(m.variance), kn, core.thrust_applied,
                                    int(core.params["MASS_MODE"]), flags)]
    if name == "ARC_RATE_LOOP":
        return [mav.arc_rate_loop_encode(t_ms, list(core.rate_des), list(core.mrac.model_rate), list(core.gyro),
                                         list(core.torque), core.thrust)]
    if name == "ARC_MONITOR":
        flags = ((32 if core.saturated else 0) | (0 if core.mass_plausible or not core.mass_learned else 8)
                 | core.drift.flags)
        bound, available = torque_bound_check(core)
        if bound > available and core.supervisor.armed and core.airborne and all(core.excitation.converged[:3]):
            # on the ground the rotors give no torque; before every moment has converged the bound
            # assumes the whole prior box (ARC_J_MIN..ARC_J_MAX) and exceeds any vehicle's rotors
            flags |= 16
        return [mav.arc_monitor_encode(t_ms, flags, _finite(bound), _finite(available), 0.0, 0)]
    if name == "NAMED_VALUE_FLOAT":
        out = [mav.named_value_float_encode(t_ms, label.encode(), float(value))
               for label, value in (("ARC_JXX", est[0]), ("ARC_JYY", est[1]), ("ARC_JZZ", est[2]))]
        if core.mass_learned:
            out.append(mav.named_value_float_encode(t_ms, b"ARC_MASS", float(core.mass.mass)))
        return out
    return []  # BATTERY_STATUS and anything else: not ours to send


def actuator_message(core, mav, t_ms: int):
    """ARC_ACTUATOR: the learnt damping D and bias b (0 while ARC_DAMP is off), the motor time
    constant the law uses, the latest identified one (NaN while none) and where the law's comes from."""
    mrac = core.mrac
    learner = core.motor_tau_learner
    est = learner.estimate
    known = math.isfinite(est)
    return mav.arc_actuator_encode(t_ms, [_finite(x) for x in mrac.damping], [_finite(x) for x in mrac.bias],
                                   float(core.motor_tau), est if known else math.nan,
                                   learner.rel_std if known and math.isfinite(learner.rel_std) else math.nan,
                                   core.motor_tau_source, 1 if learner.identified else 0)


def torque_bound_check(core) -> tuple[float, float]:
    """Eq. 5.51 from the current error, estimate and manoeuvre against the torque the rotors can
    give at the current thrust: (bound, available) in Nm (telemetry rate, not per step)."""
    e = core.rate_ctrl.error
    eta1 = max(abs(x) for x in core.rate_des) if core.rate_des else 0.0
    # the bound holds from now on, so during the manoeuvre the reference bounds are those of the
    # axes still to come (it excites one axis at a time: the roll doublet's acceleration does not
    # belong to the bound of the yaw window, where a weak yaw axis limits the ball)
    man = core.manoeuvre
    ahead = ()
    if core.supervisor.calibrating:
        now = core.supervisor.calibration_time(core.t)
        ahead = [a for a, _start, end in man.windows() if end > now]
    if ahead:
        eta1 = max(eta1, max(man.amplitude[a] for a in ahead))
        eta2 = max(2.0 * math.pi * man.amplitude[a] / man.period[a] for a in ahead)
    else:
        eta2 = eta1 / core.params["ARC_REF_TAU"]
    est = [max(x, 1e-9) if i < 3 else x for i, x in enumerate(core.mrac.estimate)]
    # ||e(0)|| of eq. 5.46 is the tracking error's state, not one gyro sample's noise: the drift
    # monitor's 50 ms RMS of ||e|| once it runs (a 3-sigma noise sample alone raised the flag in
    # steady hovers of small vehicles), the sample before that
    m1 = core.drift.fast_rms if core.drift.time > 0.0 else math.sqrt(sum(x * x for x in e))
    try:
        result = core.torque_bound.check(m1, est, eta1, eta2, core.thrust,
                                         learnt_box(learnt_moments(core), est, core.torque_bound))
    except (ValueError, ZeroDivisionError, OverflowError):
        return 0.0, 0.0
    return result.bound, result.available


LEARNT_BAND = 0.1  # relative half-width of the box around a converged moment (5x the convergence band)


def learnt_moments(core) -> list[bool]:
    """Per parameter, whether the bound may take it as learnt: converged, or a principal moment the
    rate model holds (its J a fit of the rates trusted at a 3 % standard deviation, while the
    excitation monitor's convergence restarts its hold whenever the fit moves it: in the yaw window
    of a restarted manoeuvre the bound took the prior's box, 1.5e5 N m)."""
    held = core.mrac.held
    return [c or (i < 3 and held[i]) for i, c in enumerate(core.excitation.converged)]


def learnt_box(converged, estimate, bound):
    """The box of the principal moments the bound may assume: LEARNT_BAND around each converged
    moment, the prior (ARC_J_MIN..ARC_J_MAX) for the others; None while nothing has converged.
    Without it the bound of a calibrated vehicle in a steady hover is the prior's worst case,
    always above what the rotors can give, and its flag is a warning users learn to ignore."""
    if not any(converged[:3]):
        return None
    lo = [estimate[i] * (1.0 - LEARNT_BAND) if converged[i] else bound.lo[i] for i in range(3)]
    hi = [estimate[i] * (1.0 + LEARNT_BAND) if converged[i] else bound.hi[i] for i in range(3)]
    return lo, hi


def _finite(value: float) -> float:
    """Telemetry never carries inf/NaN: a degenerate estimate is sent as 0 (its flags say why)."""
    return value if math.isfinite(value) else 0.0
