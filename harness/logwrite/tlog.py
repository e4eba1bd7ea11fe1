"""A recorded flight as a ground station's telemetry log (.tlog) of an autopilot streaming at a rate.

Each record is the 8-byte big-endian time in us since the epoch and one MAVLink 2 frame
(protocol.tlog). What a PX4 autopilot streams, from system 1 component 1:
  HEARTBEAT              1 Hz: MAV_TYPE_QUADROTOR / HEXAROTOR / OCTOROTOR, MAV_AUTOPILOT_PX4, armed flag
  PARAM_VALUE            once at the start (a ground station's parameter download): the PX4
                         parameters of harness.logwrite.ulog.parameters
  HIGHRES_IMU            the gyro (rad/s) and accelerometer (m/s^2) the autopilot received
  ATTITUDE_QUATERNION    q and the body rates
  ACTUATOR_CONTROL_TARGET group 0: controls[0..2] the normalised torque commands
                         (identify.authority), controls[3] the normalised thrust
  ATTITUDE_TARGET        the rate setpoint (body rates, rad/s; type_mask ignores the attitude) and
                         the normalised thrust
  SERVO_OUTPUT_RAW       servo1..8 PWM us = 1000 + 1000 n_cmd / n_max
  ESC_STATUS             rpm per rotor, four per message (index 0, 4), at the ESC telemetry's rate
                         (none without it)
  LOCAL_POSITION_NED     at most 50 Hz
  EXTENDED_SYS_STATE     5 Hz: landed_state ON_GROUND (1) or IN_AIR (2)
The fast messages go at the log rate.  The clock is the simulation's, from 2026-01-01 00:00 UTC.
"""

from __future__ import annotations

import numpy as np

from harness.logwrite.flight import FlightLog, rpm
from harness.logwrite.ulog import parameters as px4_parameters
from protocol.dialect import mavlink
from protocol.tlog import TlogWriter

EPOCH_US = 1_767_225_600_000_000   # 2026-01-01T00:00:00Z
MAV_TYPE = {4: mavlink.MAV_TYPE_QUADROTOR, 6: mavlink.MAV_TYPE_HEXAROTOR, 8: mavlink.MAV_TYPE_OCTOROTOR}


def write_tlog(flight: FlightLog, path) -> int:
    """Write ``flight`` as a tlog; returns the number of frames."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    d = flight.data
    t = d["t_us"].astype(np.int64)
    torque = flight.torque_normalised
    thrust = flight.thrust_normalised
    pwm = np.clip(np.rint(1000.0 + 1000.0 * d["motors"]), 1000, 2000).astype(int)
    speeds = np.rint(rpm(d["rotor_speed"])).astype(int)
    n = flight.n_rotors
    vehicle_type = MAV_TYPE.get(n, mavlink.MAV_TYPE_QUADROTOR)
    params = px4_parameters(flight)
    esc_rows = flight.esc_rows()
    count = 0
    last_hb = last_pos = last_ext = None
    with TlogWriter(path) as log:
        def send(msg, t_us):
            nonlocal count
            log.write(msg.pack(mav), EPOCH_US + t_us)
            mav.seq = (mav.seq + 1) % 256
            count += 1

        t0 = int(t[0]) if len(t) else 0
        for index, (name, (kind, value)) in enumerate(sorted(params.items())):
            ptype = mavlink.MAV_PARAM_TYPE_INT32 if kind == "int32_t" else mavlink.MAV_PARAM_TYPE_REAL32
            # PX4 sends integers bit-cast in the float field; written here as the float value, as ArduPilot does
            send(mavlink.MAVLink_param_value_message(name.encode(), float(value), ptype, len(params), index), t0)
        for k in range(len(t)):
            ts = int(t[k])
            boot_ms = ts // 1000
            armed = bool(d["armed"][k])
            if last_hb is None or ts - last_hb >= 1_000_000:
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
                send(mavlink.MAVLink_heartbeat_message(vehicle_type, mavlink.MAV_AUTOPILOT_PX4, base, 0,
                                                       mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY,
                                                       3), ts)
                last_hb = ts
            g, a = d["gyro"][k], d["accel"][k]
            send(mavlink.MAVLink_highres_imu_message(ts, a[0], a[1], a[2], g[0], g[1], g[2], 0.0, 0.0, 0.0,
                                                     0.0, 0.0, 0.0, 0.0, 0x3F, 0), ts)
            q = d["q"][k]
            send(mavlink.MAVLink_attitude_quaternion_message(boot_ms, q[0], q[1], q[2], q[3], g[0], g[1], g[2],
                                                             [0.0, 0.0, 0.0, 0.0]), ts)
            controls = [float(torque[k, 0]), float(torque[k, 1]), float(torque[k, 2]), float(thrust[k]),
                        0.0, 0.0, 0.0, 0.0]
            send(mavlink.MAVLink_actuator_control_target_message(ts, 0, controls), ts)
            sp = d["rate_sp"][k]
            send(mavlink.MAVLink_attitude_target_message(boot_ms, 0x80, [1.0, 0.0, 0.0, 0.0], float(sp[0]),
                                                         float(sp[1]), float(sp[2]), float(thrust[k])), ts)
            servos = [int(pwm[k, i]) if i < n else 0 for i in range(16)]
            send(mavlink.MAVLink_servo_output_raw_message(ts & 0xFFFFFFFF, 0, *servos), ts)
            for first in (range(0, n, 4) if esc_rows[k] else ()):
                rpms = [int(speeds[k, i]) if i < n else 0 for i in range(first, first + 4)]
                send(mavlink.MAVLink_esc_status_message(first, ts, rpms, [float(d["battery_v"][k])] * 4,
                                                        [0.0] * 4), ts)
            if last_pos is None or ts - last_pos >= 20_000 - 1:
                p, v = d["position"][k], d["velocity"][k]
                send(mavlink.MAVLink_local_position_ned_message(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2]), ts)
                last_pos = ts
            if last_ext is None or ts - last_ext >= 200_000 - 1:
                landed = mavlink.MAV_LANDED_STATE_ON_GROUND if d["landed"][k] else mavlink.MAV_LANDED_STATE_IN_AIR
                send(mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_MC, landed), ts)
                last_ext = ts
    return count
