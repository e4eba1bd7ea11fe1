"""The observer against a real arc-replay process over UDP, on PX4's real SITL log: what it learns,
what it refuses to claim, what it never sends, and what it says when the autopilot goes away."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from observe_rig import Gcs, Relay, free_port, start_observer, start_replay, stop, wait_for_line
from protocol.dialect import mavlink

pytestmark = pytest.mark.slow

LOG = Path(__file__).resolve().parent / "data" / "px4_logs" / "sample_px4_events.ulg"
SPEED = 4.0
NEW_ROLL_P = 0.123
# what an observer must never send an autopilot (it has no business flying it)
FORBIDDEN = {"SET_ACTUATOR_CONTROL_TARGET", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
             "SET_POSITION_TARGET_GLOBAL_INT", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE", "ACTUATOR_CONTROL_TARGET",
             "PARAM_SET", "COMMAND_INT", "HIL_ACTUATOR_CONTROLS"}


@pytest.fixture(scope="module")
def flight():
    if not LOG.exists():
        pytest.fail(f"{LOG.name} is missing from the shared logs")
    observer_port = free_port()
    relay, gcs = Relay(observer_port), Gcs()
    relay.start()
    gcs.start()
    observer = start_observer("px4", observer_port, gcs.port)
    replay = start_replay(LOG, "px4", relay.port, "--speed", str(SPEED))
    try:
        asked = wait_for_line(replay, "interval of message 32", 30.0)       # the last stream asked for
        time.sleep(1.0)
        # the ground station applies a gain through the observer, as arc-gcs autopilot apply does
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"MC_ROLLRATE_P", NEW_ROLL_P, mavlink.MAV_PARAM_TYPE_REAL32))
        replay_lines = wait_for_line(replay, "the log has played", 60.0)
        time.sleep(1.0)
        replay.kill()                       # the autopilot's link goes away
        killed = time.monotonic()
        observer_lines = wait_for_line(observer, "final)", 30.0)
        time.sleep(2.5)                     # telemetry after the final identification
    finally:
        replay_out = stop(replay)
        observer_out = stop(observer)
        relay.running = gcs.running = False
    return {"relay": relay, "gcs": gcs, "killed": killed, "replay": "".join(asked + replay_lines) + replay_out,
            "observer": "".join(observer_lines) + observer_out}


def test_the_observer_never_commands_the_autopilot(flight):
    frames = flight["relay"].to_vehicle
    routed = [m for m in frames if m.get_srcSystem() == 255]           # the ground station's, passed on
    assert [m.get_type() for m in routed] == ["PARAM_SET"]
    sent = [m for m in frames if m.get_srcSystem() != 255]
    assert all(m.get_srcComponent() == 191 for m in sent)
    kinds = {m.get_type() for m in sent}
    assert "COMMAND_LONG" in kinds and "PARAM_REQUEST_LIST" in kinds     # it did talk to the autopilot
    assert not kinds & FORBIDDEN, kinds & FORBIDDEN
    assert kinds <= {"COMMAND_LONG", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "HEARTBEAT"}, kinds
    commands = {m.command for m in sent if m.get_type() == "COMMAND_LONG"}
    assert commands <= {mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE}, commands


def _px4_hover_thrust() -> float:
    """PX4's own hover thrust estimate in the log: the median of hover_thrust_estimate while valid."""
    import numpy as np
    from pyulog import ULog

    d = ULog(str(LOG), ["hover_thrust_estimate"]).get_dataset("hover_thrust_estimate").data
    return float(np.median(d["hover_thrust"][d["valid"].astype(bool)]))


def test_hover_thrust_matches_px4s_own_estimate_and_survives_the_lost_link(flight):
    gcs = flight["gcs"]
    after = gcs.of("ARC_MASS", after=flight["killed"] + 2.0)
    assert after, "no ARC_MASS after the link was lost: the estimate was not kept"
    px4 = _px4_hover_thrust()
    print(f"\n{LOG.name} as px4: the observer's hover thrust {after[-1].thrust:.4f}, "
          f"the log's hover_thrust_estimate {px4:.4f} (median while valid)")
    assert abs(after[-1].thrust - px4) <= 0.01, (after[-1].thrust, px4)
    assert math.isnan(after[-1].mass)          # a mass needs a known thrust in N: not claimed


def test_effectiveness_not_identifiable_and_no_suggestion(flight):
    gcs = flight["gcs"]
    axes = {m.axis: m for m in gcs.of("ARC_AUTOPILOT_AXIS", after=flight["killed"] + 2.0)}
    assert set(axes) == {0, 1, 2}
    for m in axes.values():
        assert not m.flags & mavlink.ARC_AUTOPILOT_AXIS_FLAG_EFFECTIVENESS
        assert not m.flags & mavlink.ARC_AUTOPILOT_AXIS_FLAG_SUGGESTION
        assert math.isnan(m.effectiveness) and math.isnan(m.suggested_rise_time)
        assert any(s in m.reason for s in ("not identif", "fit fails", "not excited")), m.reason
    gains = gcs.of("ARC_AUTOPILOT_GAIN", after=flight["killed"] + 2.0)
    names = {m.param_id for m in gains}
    assert {"MC_ROLLRATE_P", "MC_PITCHRATE_I", "MC_YAWRATE_D"} <= names
    assert all(math.isnan(m.suggested) for m in gains)
    roll_p = [m for m in gains if m.param_id == "MC_ROLLRATE_P"][-1]
    assert math.isfinite(roll_p.current) and roll_p.target_system == 1 and roll_p.autopilot == mavlink.MAV_AUTOPILOT_PX4


def test_refusals_and_the_lost_link_are_told(flight):
    texts = flight["gcs"].texts()
    joined = "\n".join(texts)
    assert "LOCAL_POSITION_NED denied" in joined                      # a stream the log cannot give
    assert "ACTUATOR_CONTROL_TARGET unsupported" in joined            # PX4 >= 1.14 has none
    assert any("autopilot link lost" in t and "estimates kept" in t for t in texts), texts
    refused = [t for t in texts if t.startswith("parameters not read")]
    assert refused and "DOES_NOT_EXIST" in refused[0], texts
    # the replay said the same of its side
    assert "message 32" in flight["replay"] and "denied" in flight["replay"]


def test_the_observer_is_seen_as_a_companion_computer(flight):
    beats = [m for m in flight["gcs"].of("HEARTBEAT") if m.get_srcComponent() == 191]
    assert beats and all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER for m in beats)
    autopilot_beats = [m for m in flight["gcs"].of("HEARTBEAT") if m.get_srcComponent() == 1]
    assert autopilot_beats and autopilot_beats[0].autopilot == mavlink.MAV_AUTOPILOT_PX4     # routed on


def test_a_gain_applied_through_the_observer_is_read_back(flight):
    gcs = flight["gcs"]
    echoed = [m for m in gcs.of("PARAM_VALUE") if m.param_id == "MC_ROLLRATE_P" and m.get_srcComponent() == 1]
    assert any(abs(m.param_value - NEW_ROLL_P) < 1e-6 for m in echoed)
    rows = [m for m in gcs.of("ARC_AUTOPILOT_GAIN", after=flight["killed"]) if m.param_id == "MC_ROLLRATE_P"]
    assert rows and abs(rows[-1].current - NEW_ROLL_P) < 1e-6      # the observer saw the new value too
    assert "PARAM_SET MC_ROLLRATE_P = 0.123" in flight["replay"]
