"""The ground station's vehicle-state model, fed with real encoded MAVLink frames (no screen, no sockets)."""
import json
import math
import struct
import subprocess
import sys

import pytest

from groundstation.model import Fleet, LinkStats, StatusText, VehicleAdded
from groundstation.replay import TRUTH, pack, synthetic_flight
from groundstation.views import overview, summary
from protocol.dialect import mavlink


def encoder(sysid=1, compid=1):
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def decoded(msg, mav):
    """``msg`` packed by ``mav`` and parsed back, as the link thread sees it."""
    frame = pack(msg, mav)
    parser = mavlink.MAVLink(None)
    (out,) = parser.parse_buffer(frame)
    return out


def feed(fleet, msgs, mav, t0=0.0, dt=0.01):
    events = []
    for i, msg in enumerate(msgs):
        events += fleet.handle(decoded(msg, mav), t0 + i * dt)
    return events


def heartbeat(mav, *, armed=False, mode=3, mav_type=mavlink.MAV_TYPE_QUADROTOR):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mav.heartbeat_encode(mav_type, mavlink.MAV_AUTOPILOT_GENERIC, base, mode, mavlink.MAV_STATE_ACTIVE)


def test_heartbeat_sets_armed_mode_and_type():
    # GIVEN a vehicle's heartbeat: armed, custom_mode 3 (HOVER), quadrotor
    mav, fleet = encoder(), Fleet()
    events = feed(fleet, [heartbeat(mav, armed=True, mode=3)], mav)
    # THEN one vehicle exists, announced once, with the decoded state
    assert events == [VehicleAdded(1)]
    v = fleet.vehicles[1]
    assert (v.armed, v.mode_name, v.type_name) == (True, "HOVER", "quad")
    feed(fleet, [heartbeat(mav, armed=False, mode=0)], mav, t0=1.0)
    assert (v.armed, v.mode_name) == (False, "DISARMED")


def test_ground_stations_are_not_vehicles_and_each_sysid_has_its_own_model():
    gcs, a, b = encoder(200, 190), encoder(1), encoder(7)
    fleet = Fleet()
    feed(fleet, [gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)], gcs)
    feed(fleet, [heartbeat(a, armed=True)], a)
    feed(fleet, [heartbeat(b, armed=False, mav_type=mavlink.MAV_TYPE_HEXAROTOR)], b)
    feed(fleet, [a.arc_mass_encode(0, 0.5, 1e-4, 8e-6, 3.0, 0, 1)], a)
    assert fleet.sysids == [1, 7]
    assert fleet.vehicles[1].armed and not fleet.vehicles[7].armed
    assert fleet.vehicles[7].type_name == "hexa"
    assert fleet.vehicles[1].mass == pytest.approx(0.5) and fleet.vehicles[7].mass is None


def test_sys_status_units_and_unknowns():
    mav, fleet = encoder(), Fleet()
    feed(fleet, [mav.sys_status_encode(7, 7, 7, 123, 11950, 325, 87, 0, 0, 0, 0, 0, 0)], mav)
    v = fleet.vehicles[1]
    assert v.cpu_load_pct == pytest.approx(12.3)       # 0.1 % units
    assert v.battery_voltage_v == pytest.approx(11.95)  # mV
    assert v.battery_current_a == pytest.approx(3.25)   # cA
    assert v.battery_remaining_pct == 87
    feed(fleet, [mav.sys_status_encode(7, 7, 7, 0, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0)], mav, t0=1.0)
    assert (v.battery_voltage_v, v.battery_current_a, v.battery_remaining_pct) == (None, None, None)
    assert len(v.battery_history) == 2


def test_inertia_mass_and_the_named_value_mirror():
    mav, fleet = encoder(), Fleet()
    # Only the generic mirror first (a vehicle without the ARC dialect's messages)
    feed(fleet, [mav.named_value_float_encode(10, name.encode(), value) for name, value in
                 (("ARC_JXX", 1e-3), ("ARC_JYY", 2e-3), ("ARC_JZZ", 3e-3), ("ARC_MASS", 0.7))], mav)
    v = fleet.vehicles[1]
    assert v.inertia_estimate() == pytest.approx((1e-3, 2e-3, 3e-3))
    assert v.mass_estimate() == pytest.approx(0.7)
    # The ARC messages take precedence once they arrive
    feed(fleet, [mav.arc_inertia_encode(20, [5.6e-3, 5.7e-3, 8.9e-3], [1e-5, 2e-5, 3e-5], [0.5, 0.6, 0.7],
                                        0b101, 0b010, 2, 4, 6),
                 mav.arc_mass_encode(20, 0.298, 4e-6, 8.39e-6, 2.9, 1, 0b0110)], mav, t0=1.0)
    assert v.inertia_estimate() == pytest.approx((5.6e-3, 5.7e-3, 8.9e-3), rel=1e-6)
    assert v.products == pytest.approx((1e-5, 2e-5, 3e-5), rel=1e-6)
    assert [v.axis_state(k) for k in range(3)] == ["converged", "learning", "converged"]
    assert (v.controller_name, v.modification_name, v.param_count_inertia) == ("composite", "projection", 6)
    assert v.mass_estimate() == pytest.approx(0.298, rel=1e-6)
    assert v.warnings() == ["mass implausible", "mass fallback"]
    assert v.t_vehicle == pytest.approx(0.020)


FROZEN, IMPLAUSIBLE = mavlink.ARC_INERTIA_FLAG_FROZEN_BY_MONITOR, mavlink.ARC_INERTIA_FLAG_IMPLAUSIBLE
ZERO, STOPPED = mavlink.ARC_INERTIA_FLAG_ZERO, mavlink.ARC_INERTIA_FLAG_STOPPED_BY_USER


def inertia(mav, flags, physical, *, converged=0b101, adapting=0b010, t_ms=10):
    j = [0.0, 0.0, 0.0] if flags & ZERO else [5.6e-3, 5.6e-3, 8.9e-3]
    return mav.arc_inertia_encode(t_ms, j, [0, 0, 0], [0, 0, 0], converged, adapting, 1, 0, 3, flags, physical)


# flags, physical -> inertia_state, inertia_flags, converged (the message says converged 0b101, adapting 0b010)
INERTIA_CASES = [
    (0, 0b111, ["converged", "learning", "converged"], [], [True, False, True]),
    (FROZEN, 0b111, ["frozen", "frozen", "frozen"], ["frozen_by_monitor"], [False, False, False]),
    (IMPLAUSIBLE, 0b011, ["converged", "learning", "implausible"], ["implausible"], [True, False, False]),
    (FROZEN | IMPLAUSIBLE, 0b011, ["frozen", "frozen", "implausible"], ["frozen_by_monitor", "implausible"],
     [False, False, False]),
    (ZERO, 0, ["zero", "zero", "zero"], ["zero"], [False, False, False]),
    (ZERO | IMPLAUSIBLE, 0, ["zero", "zero", "zero"], ["implausible", "zero"], [False, False, False]),
    (STOPPED, 0b111, ["stopped", "stopped", "stopped"], ["stopped_by_user"], [False, False, False]),
    (FROZEN | IMPLAUSIBLE | ZERO | STOPPED, 0, ["stopped"] * 3,
     ["frozen_by_monitor", "implausible", "zero", "stopped_by_user"], [False, False, False]),
    (0x10, 0b111, ["converged", "learning", "converged"], ["bit_4"], [True, False, True]),  # a newer onboard's bit
]


@pytest.mark.parametrize("flags, physical, states, names, converged", INERTIA_CASES)
def test_inertia_flags_decide_the_state_per_axis(flags, physical, states, names, converged):
    mav, fleet = encoder(), Fleet()
    feed(fleet, [inertia(mav, flags, physical)], mav)
    v = fleet.vehicles[1]
    assert (v.inertia_flags, v.physical_mask) == (flags, physical)
    assert [v.inertia_state(k) for k in range(3)] == states
    data = summary(v, fleet.link, 0.0)
    assert (data["inertia_state"], data["inertia_flags"], data["converged"]) == (states, names, converged)
    json.dumps(data, allow_nan=False)


def test_every_flag_combination_has_a_known_state_and_frozen_is_never_converged():
    mav, fleet = encoder(), Fleet()
    for flags in range(16):
        feed(fleet, [inertia(mav, flags, 0b111, converged=0b111, adapting=0b111, t_ms=10 + flags)], mav, t0=flags)
        v = fleet.vehicles[1]
        data = summary(v, fleet.link, float(flags))
        assert set(data["inertia_state"]) <= {"converged", "learning", "frozen", "zero", "implausible", "stopped"}
        assert len(data["inertia_flags"]) == bin(flags).count("1")
        assert any(data["converged"]) == (flags & ~IMPLAUSIBLE == 0)  # all three moments physical here
        view = overview(v, fleet.link, float(flags))
        assert (view.inertia_status is None) == (flags == 0)
        if flags & FROZEN and not flags & (ZERO | STOPPED):
            assert "frozen" in view.inertia_status.value


def test_not_adapting_and_nothing_flagged_is_null_and_no_message_is_null():
    mav, fleet = encoder(), Fleet()
    feed(fleet, [heartbeat(mav)], mav)
    v = fleet.vehicles[1]
    assert (summary(v, fleet.link, 0.0)["inertia_state"], summary(v, fleet.link, 0.0)["inertia_flags"]) == (None, None)
    feed(fleet, [inertia(mav, 0, 0b111, converged=0, adapting=0)], mav, t0=1.0)
    assert summary(v, fleet.link, 1.0)["inertia_state"] == [None, None, None]
    assert summary(None, LinkStats(), 0.0)["inertia_state"] is None


def old_onboard_frame(mav, msg) -> bytes:
    """``msg`` framed as an onboard built before the extension fields sends it: the payload without
    ``flags`` and ``physical`` (the CRC is the same: extensions are not in CRC_EXTRA)."""
    frame = pack(msg, mav)
    base = struct.calcsize("<I3f3f3fBBBBB")
    header, payload = bytearray(frame[:10]), frame[10:10 + frame[1]][:base]
    header[1] = len(payload)
    crc = mavlink.x25crc(bytes(header[1:]) + payload)
    crc.accumulate(struct.pack("B", msg.crc_extra))
    return bytes(header) + payload + struct.pack("<H", crc.crc)


def test_an_old_onboard_message_without_the_extension_fields_still_parses():
    mav, fleet = encoder(), Fleet()
    msg = mav.arc_inertia_encode(10, [5.6e-3, 5.7e-3, 8.9e-3], [0, 0, 0], [0, 0, 0], 0b001, 0b110, 1, 0, 3, 0xFF, 0xFF)
    frame = old_onboard_frame(mav, msg)
    assert len(frame) == len(pack(msg, encoder())) - 2
    (out,) = mavlink.MAVLink(None).parse_buffer(frame)
    fleet.handle(out, 0.0)
    v = fleet.vehicles[1]
    assert v.inertia_estimate() == pytest.approx((5.6e-3, 5.7e-3, 8.9e-3), rel=1e-6)
    assert (v.inertia_flags, v.physical_mask) == (0, 0)
    data = summary(v, fleet.link, 0.0)
    assert data["inertia_state"] == ["converged", "learning", "learning"]
    assert (data["inertia_flags"], data["converged"]) == ([], [True, False, False])


@pytest.mark.parametrize("scenario, state, flags", [
    ("converged", "converged", []), ("frozen", "frozen", ["frozen_by_monitor"]), ("zero", "zero", ["zero"]),
])
def test_synthetic_scenarios_end_in_their_state(scenario, state, flags):
    records = synthetic_flight(30.0, scenario=scenario)
    fleet, parser = Fleet(), mavlink.MAVLink(None)
    for t, frame in records:
        for msg in parser.parse_buffer(frame):
            fleet.handle(msg, t)
    v = fleet.vehicles[1]
    data = summary(v, fleet.link, records[-1][0])
    assert (data["inertia_state"], data["inertia_flags"]) == ([state] * 3, flags)
    assert data["converged"] == [scenario == "converged"] * 3
    if scenario == "frozen":
        texts = [m.text for m in v.messages]
        assert texts.count("ARC: adaptation frozen; resumes on excitation") == 2  # at the trip and 10 s later


def test_nan_estimates_do_not_replace_good_ones():
    mav, fleet = encoder(), Fleet()
    feed(fleet, [mav.arc_inertia_encode(10, [1e-3, 1e-3, 1e-3], [0, 0, 0], [0, 0, 0], 0, 0, 1, 0, 3),
                 mav.arc_inertia_encode(20, [math.nan, 1e-3, 1e-3], [0, 0, 0], [0, 0, 0], 0, 0, 1, 0, 3),
                 mav.arc_mass_encode(30, math.nan, 0.1, 1e-5, 1.0, 0, 0)], mav)
    v = fleet.vehicles[1]
    assert v.inertia == pytest.approx((1e-3,) * 3)
    assert len(v.inertia_history) == 1
    assert v.mass is None


def test_monitor_flags_become_warnings():
    mav, fleet = encoder(), Fleet()
    flags = mavlink.ARC_MONITOR_FLAG_DRIFT | mavlink.ARC_MONITOR_FLAG_TORQUE_BOUND | mavlink.ARC_MONITOR_FLAG_SATURATED
    feed(fleet, [mav.arc_monitor_encode(5, flags, 0.3, 0.2, 250.0, 4)], mav)
    v = fleet.vehicles[1]
    assert v.warnings() == ["drift", "torque bound", "saturated"]
    assert v.signing_rejected == 4


def test_packet_loss_from_sequence_numbers():
    # GIVEN 300 frames from one component, sequence numbers wrapping past 255, every 10th frame lost
    mav, fleet = encoder(), Fleet()
    msgs = [mav.attitude_encode(i, 0, 0, 0, 0, 0, 0) for i in range(300)]
    frames = [decoded(m, mav) for m in msgs]
    kept = [f for i, f in enumerate(frames) if i % 10 != 5]
    for i, f in enumerate(kept):
        fleet.handle(f, 0.01 * i)
    # THEN 30 of 300 are counted lost: 10 %
    assert fleet.link.lost == 30
    assert fleet.link.loss_pct() == pytest.approx(10.0)


def test_two_components_have_separate_sequences_and_wraparound_is_not_loss():
    a, b, fleet = encoder(1, 1), encoder(1, 2), Fleet()
    for i in range(600):  # interleaved, each wraps twice
        m = (a if i % 2 else b)
        fleet.handle(decoded(m.attitude_encode(i, 0, 0, 0, 0, 0, 0), m), 0.001 * i)
    assert fleet.link.lost == 0 and fleet.link.received == 600


def test_rates_over_the_window_with_a_fake_clock():
    mav, fleet = encoder(), Fleet(capacity_bps=57600 / 10)
    msgs = [mav.attitude_encode(i, 0, 0, 0, 0, 0, 1.0) for i in range(400)]  # no zero tail: fixed length
    for i, m in enumerate(msgs):  # 100 msgs/s for 4 s
        fleet.handle(decoded(m, mav), 0.01 * i)
    now = 3.99
    nbytes = len(decoded(msgs[0], mav).get_msgbuf())
    assert fleet.link.msgs_per_s(now) == pytest.approx(100.0, rel=0.02)
    assert fleet.link.bytes_per_s(now) == pytest.approx(100.0 * nbytes, rel=0.02)
    assert fleet.link.load_pct(now) == pytest.approx(100.0 * 100 * nbytes / 5760, rel=0.02)
    assert LinkStats(None).load_pct(0.0) is None


def test_statustext_events_keep_severity_and_strip_padding():
    mav, fleet = encoder(), Fleet()
    events = feed(fleet, [mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING, b"ARC: drift on x")], mav, t0=2.0)
    entry = [e for e in events if isinstance(e, StatusText)][0]
    assert (entry.sysid, entry.severity_name, entry.text, entry.t) == (1, "WARNING", "ARC: drift on x", 2.0)
    assert list(fleet.vehicles[1].messages) == [entry]


def test_steady_and_tracking_error_from_series():
    mav, fleet = encoder(), Fleet()
    msgs = []
    for i in range(60):  # 6 s at 10 Hz: Jxx constant, Jyy still rising 10 %/s
        t_ms = 100 * i
        msgs.append(mav.arc_inertia_encode(t_ms, [5e-3, 1e-3 * (1 + 0.01 * i), 8e-3], [0, 0, 0], [0, 0, 0], 0, 0, 1, 0, 3))
    for i in range(50):  # ref - meas = +-0.1 on x: rms 0.1
        e = 0.1 if i % 2 else -0.1
        msgs.append(mav.arc_rate_loop_encode(6000 + 40 * i, [0, 0, 0], [1.0, 0, 0], [1.0 - e, 0, 0], [0, 0, 0], 2.9))
    feed(fleet, msgs, mav)
    v = fleet.vehicles[1]
    assert v.axis_steady(0) and not v.axis_steady(1) and v.axis_steady(2)
    assert v.tracking_error_rms(0) == pytest.approx(0.1, rel=1e-5)
    assert v.tracking_error_rms(1) == 0.0


def test_synthetic_flight_reaches_truth_and_views_show_it():
    records = synthetic_flight(30.0)
    fleet, parser = Fleet(), mavlink.MAVLink(None)
    for t, frame in records:
        for msg in parser.parse_buffer(frame):
            fleet.handle(msg, t)
    v = fleet.vehicles[1]
    assert v.inertia_estimate() == pytest.approx(TRUTH["inertia"], rel=0.01)
    view = overview(v, fleet.link, records[-1][0])
    labels = [line.label for line in view.estimates + view.vehicle]
    for label in ("Jxx", "Jyy", "Jzz", "mass", "kn", "CPU", "battery"):
        assert label in labels
    data = summary(v, fleet.link, records[-1][0])
    assert data["armed"] is True and data["inertia_estimate"] == pytest.approx(TRUTH["inertia"], rel=0.01)
    assert data["mass_estimate"] == pytest.approx(TRUTH["mass"], rel=0.01)
    assert data["link"]["packet_loss_pct"] == 0.0
    assert data["link"]["msgs_per_s"] == pytest.approx(len(records) / 30.0, rel=0.1)


def test_summary_before_any_vehicle_has_every_key():
    data = summary(None, LinkStats(), 0.0)
    for key in ("inertia_estimate", "mass_estimate", "cpu_load_pct", "battery_voltage_v", "armed", "link"):
        assert key in data
    assert set(data["link"]) >= {"packet_loss_pct", "msgs_per_s"}


def test_model_session_and_cli_do_not_import_textual():
    # The state model and the headless client are reachable without the TUI (harlequin's contract).
    code = ("import sys, groundstation.model, groundstation.vehicle, groundstation.link_stats, "
            "groundstation.series, groundstation.params, groundstation.commands, groundstation.session, "
            "groundstation.views, groundstation.cli, groundstation.replay, groundstation.demo; "
            "assert 'textual' not in sys.modules, 'textual imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_vehicle_restart_starts_the_series_again():
    mav, fleet = encoder(), Fleet()
    feed(fleet, [mav.arc_mass_encode(t_ms, 0.3, 1e-4, 8e-6, 3.0, 0, 1) for t_ms in range(0, 20000, 100)], mav)
    v = fleet.vehicles[1]
    assert len(v.mass_history) == 200
    feed(fleet, [mav.arc_mass_encode(50, 0.9, 1e-2, 8e-6, 3.0, 0, 1)], mav, t0=30.0)  # boot time from 0 again
    assert [s[:2] for s in v.mass_history.data] == [(0.05, pytest.approx(0.9))]
