"""A stand-in for a stock PX4 autopilot and the observer's reports about it, as one process.

Run as ``python tests/px4_standin.py PORT [options]``: it sends UDP to 127.0.0.1:PORT (where the
ground station listens) and answers on the same socket. The autopilot (system 1, component 1)
sends HEARTBEAT (PX4, quadrotor) and EXTENDED_SYS_STATE at 2 Hz and answers the parameter
protocol for a few PX4 rate parameters (ARC's ParamServer with a PX4 table, so a value out of a
parameter's range is refused with PARAM_ERROR and its old value echoed). The observer's reports
(system 1, component 191: HEARTBEAT of an onboard controller, ARC_AUTOPILOT_GAIN per parameter
and ARC_AUTOPILOT_AXIS per axis at 4 Hz) carry the autopilot's current values and a fixed
suggestion for roll and pitch; yaw has none. This is the third-party side of the tests only.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from protocol.dialect import mavlink  # noqa: E402
from protocol.links import open_link  # noqa: E402
from protocol.param_server import ParamServer, param_id_bytes  # noqa: E402
from protocol.params import ParamDef  # noqa: E402


def px4_table(p_max: float = 0.6) -> tuple[ParamDef, ...]:
    rows = []
    for axis in ("ROLL", "PITCH"):
        rows += [ParamDef(f"MC_{axis}RATE_P", "REAL32", 0.15, 0.01, p_max, "", "rate P"),
                 ParamDef(f"MC_{axis}RATE_I", "REAL32", 0.2, 0.0, 1.5, "", "rate I"),
                 ParamDef(f"MC_{axis}RATE_D", "REAL32", 0.003, 0.0, 0.03, "", "rate D")]
    rows += [ParamDef("MC_YAWRATE_P", "REAL32", 0.2, 0.0, 0.6, "", "yaw rate P"),
             ParamDef("MC_YAWRATE_I", "REAL32", 0.1, 0.0, 0.6, "", "yaw rate I")]
    return tuple(rows)


# ARC's suggestion per parameter (NaN: none, the yaw axis is not identified)
SUGGESTED = {"MC_ROLLRATE_P": 0.21, "MC_ROLLRATE_I": 0.3, "MC_ROLLRATE_D": 0.004,
             "MC_PITCHRATE_P": 0.24, "MC_PITCHRATE_I": 0.32, "MC_PITCHRATE_D": 0.0045,
             "MC_YAWRATE_P": math.nan, "MC_YAWRATE_I": math.nan}
AXIS_OF = {"ROLL": 0, "PITCH": 1, "YAW": 2}
# per axis: (effectiveness, time constant, damping, R2, current rise/overshoot/PM, suggested rise/overshoot/PM)
FIGURES = {0: (1250.0, 0.031, 0.4, 0.93, (0.082, 3.1, 62.0), (0.055, 6.2, 55.0)),
           1: (1180.0, 0.033, 0.5, 0.91, (0.090, 2.4, 64.0), (0.058, 5.8, 56.0))}


def autopilot_messages(mav, in_air: bool = False) -> list:
    """The autopilot's HEARTBEAT and EXTENDED_SYS_STATE."""
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if in_air else 0
    landed = mavlink.MAV_LANDED_STATE_IN_AIR if in_air else mavlink.MAV_LANDED_STATE_ON_GROUND
    return [mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                 mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed, 0, mavlink.MAV_STATE_ACTIVE),
            mav.extended_sys_state_encode(0, landed)]


def observer_messages(mav, values, t_ms: int, heartbeat: bool = True) -> list:
    """The observer's reports: ARC_AUTOPILOT_GAIN of every parameter (``values``: the autopilot's), then
    ARC_AUTOPILOT_AXIS of every axis."""
    out = []
    if heartbeat:
        out.append(mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                        mavlink.MAV_STATE_ACTIVE))
    names = list(values)
    for i, name in enumerate(names):
        axis = AXIS_OF[name[3:].split("RATE")[0]]
        out.append(mav.arc_autopilot_gain_encode(t_ms, 1, 1, param_id_bytes(name), float(values[name]),
                                                 SUGGESTED[name], axis, i, len(names), mavlink.MAV_AUTOPILOT_PX4))
    for axis in range(3):
        if axis in FIGURES:
            eff, tau, damp, r2, cur, sug = FIGURES[axis]
            flags, reason = 31, b""
        else:
            eff = tau = damp = r2 = math.nan
            cur = sug = (math.nan,) * 3
            flags, reason = 0, b"yaw not excited enough"
        out.append(mav.arc_autopilot_axis_encode(t_ms, axis, flags, eff, tau, damp, r2, *cur, *sug, reason))
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("port", type=int)
    ap.add_argument("--in-air", action="store_true", help="EXTENDED_SYS_STATE says in air, HEARTBEAT armed")
    ap.add_argument("--p-max", type=float, default=0.6, help="upper bound of MC_*RATE_P (refuse a suggestion above)")
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    link = open_link(f"udpout:127.0.0.1:{args.port}", 1, 1)
    autopilot = link.mav
    observer = mavlink.MAVLink(link, srcSystem=1, srcComponent=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
    server = ParamServer(px4_table(args.p_max), system_id=1, component_id=1)
    t0 = time.monotonic()
    next_hb = next_report = 0.0
    while time.monotonic() - t0 < args.duration:
        now = time.monotonic()
        try:
            if now >= next_hb:
                next_hb = now + 0.5
                for msg in autopilot_messages(autopilot, args.in_air):
                    autopilot.send(msg)
                observer.send(observer_messages(observer, {}, 0)[0])  # its HEARTBEAT
            if now >= next_report:
                next_report = now + 0.25
                for msg in observer_messages(observer, server.values, int((now - t0) * 1000), heartbeat=False):
                    observer.send(msg)
        except OSError:
            pass  # the ground station is not listening yet
        msg = link.recv_match(blocking=True, timeout=0.02)
        if msg is not None and msg.get_type() != "BAD_DATA":
            for out in server.handle(msg) + server.poll(20):
                autopilot.send(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def records(duration: float = 2.0, *, in_air: bool = False, values=None) -> list[tuple[float, bytes]]:
    """Encoded frames ``(t_s, frame)`` of the autopilot and the observer for ``duration`` s (2 Hz), for
    in-process ground stations (groundstation.replay.replayed_station)."""
    from groundstation.replay import pack

    values = values or {p.name: p.default for p in px4_table()}
    ap_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    obs_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
    out = []
    for k in range(int(duration * 2) + 1):
        t = 0.5 * k
        out += [(t, pack(m, ap_mav)) for m in autopilot_messages(ap_mav, in_air)]
        out += [(t, pack(m, obs_mav)) for m in observer_messages(obs_mav, values, int(t * 1000))]
    return out
