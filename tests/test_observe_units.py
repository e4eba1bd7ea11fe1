"""The observer's and the replay's pure parts: the torque command rebuilt from motor outputs, the
stream plan's fallbacks and caps, the ring buffers, and a log's samples through the replay's
MAVLink frames and back through the shared mapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.logwrite import record_flight, write_log
from identify.authority import normalised_command
from identify.logs import read_log
from identify.logs.mavlink_messages import samples_from_messages
from observe.replay import Replay
from observe.samples import Ring, StreamBuffers
from observe.streams import MSG_ID, plan
from observe.suggest import rotor_model
from onboard.airframe import load_airframe
from protocol.dialect import mavlink
from protocol.params import ParamErrorCode

QUAD_X = ((0.1, 0.1, 0.0, 1.0), (-0.1, -0.1, 0.0, 1.0), (0.1, -0.1, 0.0, -1.0), (-0.1, 0.1, 0.0, -1.0))


def test_normalised_command_is_one_at_full_authority_and_zero_when_balanced():
    balanced = normalised_command(np.full((1, 4), 0.5), QUAD_X, 0.02)
    assert np.allclose(balanced, 0.0)
    left_side = np.array([[0.0, 1.0, 1.0, 0.0]])          # rotors at y < 0 full, y > 0 off
    u = normalised_command(left_side, QUAD_X, 0.02)[0]
    assert u[0] == pytest.approx(1.0) and u[1] == pytest.approx(0.0)
    ccw = normalised_command(np.array([[1.0, 1.0, 0.0, 0.0]]), QUAD_X, 0.02)[0]
    assert ccw[2] == pytest.approx(1.0)                   # arm length and km cancel: 1 at full authority


def test_a_refused_stream_falls_back_and_is_told():
    p = plan("px4", 250.0)
    i, first = p.next_request()
    assert first == "ATTITUDE_QUATERNION"
    p.answer(i, first, "unsupported")
    assert p.next_request() == (i, "ATTITUDE")
    p.answer(i, "ATTITUDE", "accepted")
    while (nxt := p.next_request()) is not None:
        p.answer(nxt[0], nxt[1], "denied" if nxt[1] == "LOCAL_POSITION_NED" else "accepted")
    lines = p.summary()
    assert any("ATTITUDE (ATTITUDE_QUATERNION unsupported)" in line for line in lines)
    assert any("position: none (LOCAL_POSITION_NED denied)" in line for line in lines)


def test_rates_are_capped_where_the_autopilot_caps_them():
    ap = plan("ardupilot", 1000.0)
    fast = ap.needs[0]
    assert ap.interval_us(fast, {"SCHED_LOOP_RATE": 400}) == round(1e6 / 320.0)    # 0.8 of the loop rate
    px4 = plan("px4", 1000.0)
    imu = next(n for n in px4.needs if n.choices[0] == "HIGHRES_IMU")
    assert px4.interval_us(imu, {"IMU_INTEG_RATE": 200}) == 5000
    assert px4.interval_us(px4.needs[0], {}) == round(1e6 / 667.0)
    with pytest.raises(ValueError):
        plan("betaflight", 250.0)


def test_ring_keeps_the_newest_rows_in_order():
    r = Ring(4, 1)
    for k in range(7):
        r.add((k, k, 10 * k))
    assert r.rows()[:, 0].tolist() == [3, 4, 5, 6]


@pytest.fixture(scope="module")
def hexa_flight():
    return record_flight("hover", vehicle="hexa", duration=3.0, log_rate_hz=250.0)


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory, hexa_flight):
    path = tmp_path_factory.mktemp("units") / "hexa.ulg"
    write_log(hexa_flight, path)
    return path


def test_a_dataflash_logs_events_give_the_ulogs_land_and_arming_state(hexa_flight, tmp_path):
    """ArduCopter's EV records (ARMED, NOT_LANDED, LAND_COMPLETE, DISARMED) as the writer puts them
    and identify's reader and the replay read them: the same flight, the same states as its ULog."""
    from dataclasses import replace

    from observe.arming import logged_arming

    d = hexa_flight.data
    n = len(d["t_us"])
    armed, landed = d["armed"].copy(), d["landed"].copy()
    landed[n - 150:] = True                            # touch-down, then disarmed
    armed[n - 50:] = False
    flight = replace(hexa_flight, data={**d, "armed": armed, "landed": landed})
    logs = {s: tmp_path / f"flight{s}" for s in (".ulg", ".bin")}
    for path in logs.values():
        write_log(flight, path)
    ulog, dataflash = read_log(logs[".ulg"]), read_log(logs[".bin"])
    assert dataflash.airborne_source == ulog.airborne_source == "land_detector"
    assert np.array_equal(dataflash.airborne, ulog.airborne)
    assert np.array_equal(dataflash.airborne, armed & ~landed)
    took_off = int(np.argmax(dataflash.airborne))
    assert 0 < took_off < n - 150 and not dataflash.airborne[n - 150:].any()
    assert np.array_equal(logged_arming(logs[".bin"], dataflash), armed)   # disarmed before the ARMED event
    replay = Replay(dataflash, "ardupilot", armed=logged_arming(logs[".bin"], dataflash))
    assert np.array_equal(replay.landed, landed)
    assert "armed at 0.5 s" in replay.state_changes() and "disarmed at" in replay.state_changes()


def _through_the_replay(samples, persona):
    replay = Replay(samples, persona)
    p = plan(persona, samples.rate_hz)
    for need in p.needs:
        for choice in need.choices:
            if replay.set_interval(MSG_ID[choice], p.interval_us(need, {})) == mavlink.MAV_RESULT_ACCEPTED:
                break
    packer, parser = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None)
    buffers = StreamBuffers(60.0, samples.rate_hz)
    for i in range(replay.n):
        for m in replay.messages(i):
            buffers.add(parser.decode(bytearray(m.pack(packer))), i / samples.rate_hz)
    return replay, buffers.snapshot()


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_a_log_through_the_replays_frames_gives_back_its_samples(flight_log, persona):
    logged = read_log(flight_log)
    airframe = load_airframe("sim/vehicles/hexa.toml")
    gain = 0.9 if "gain = 0.9" in open("sim/vehicles/hexa.toml").read() else 1.0
    _, (stream, heartbeats) = _through_the_replay(logged, persona)
    model = rotor_model(airframe, gain, logged.parameters)
    live = samples_from_messages(stream, heartbeats, params=logged.parameters, rotor_model=model,
                                 n_motors=6, autopilot=persona)
    assert len(live.t_s) == len(logged.t_s)
    assert np.allclose(live.t_s - live.t_s[0], logged.t_s - logged.t_s[0], atol=1e-6)
    assert np.allclose(live.gyro, logged.gyro, atol=1e-6)
    assert np.array_equal(live.airborne, logged.airborne)          # EXTENDED_SYS_STATE placed on its sample
    assert np.allclose(live.thrust, logged.thrust, atol=1e-6)
    assert np.nanmax(np.abs(live.motors - logged.motors)) <= 0.0005 + 1e-9      # 1 us of PWM in 1000
    flying = logged.airborne
    assert np.nanmax(np.abs(live.command[flying] - logged.command[flying])) < 0.01
    accel_tol = 1e-5 if persona == "px4" else 0.006        # ArduPilot's SCALED_IMU: whole milli-g
    assert np.nanmax(np.abs(live.accel - logged.accel)) < accel_tol


@pytest.mark.parametrize("persona, kind", [("px4", "ESC_STATUS"), ("ardupilot", "ESC_TELEMETRY_1_TO_4")])
def test_rotor_speeds_reach_the_mapping_for_every_rotor(flight_log, persona, kind):
    logged = read_log(flight_log)
    _, (stream, heartbeats) = _through_the_replay(logged, persona)
    assert kind in stream and ("ESC_TELEMETRY_5_TO_8" in stream) == (persona == "ardupilot")
    live = samples_from_messages(stream, heartbeats, params=logged.parameters, n_motors=6, autopilot=persona)
    assert live.esc_rad_s.shape == (len(logged.t_s), 6)            # rotors 5 and 6 too
    sent = np.isfinite(live.esc_rad_s).all(axis=1)
    # at most one per interval asked (50 Hz), each the log's sample of that instant, to the rpm
    assert 0.8 * 50.0 * logged.t_s[-1] <= sent.sum() <= 50.0 * logged.t_s[-1] + 1
    assert np.isfinite(logged.esc_rad_s[sent]).all()
    assert np.max(np.abs(live.esc_rad_s[sent] - logged.esc_rad_s[sent])) <= 2 * math.pi / 60.0


def test_a_tlog_of_ardupilots_stream_gives_its_rotor_speeds(flight_log, tmp_path):
    from identify.logs.tlog import read_tlog
    from protocol.tlog import TlogWriter

    logged = read_log(flight_log)
    replay, _ = _through_the_replay(logged, "ardupilot")    # the streams asked for, as the observer asks
    packer = mavlink.MAVLink(None, 1, 1)
    path = tmp_path / "ardupilot.tlog"
    with TlogWriter(path) as tlog:
        for i in range(replay.n):
            t_us = 1_700_000_000_000_000 + int(replay.boot_us[i])
            if i % 250 == 0:
                tlog.write(replay.heartbeat(i).pack(packer), t_us)
            for m in replay.messages(i):
                tlog.write(m.pack(packer), t_us)
    read = read_tlog(path)
    assert read.esc_rad_s is not None and read.esc_rad_s.shape == (len(logged.t_s), 6)
    sent = np.isfinite(read.esc_rad_s).all(axis=1)
    assert sent.sum() >= 0.8 * 50.0 * logged.t_s[-1]
    assert np.max(np.abs(read.esc_rad_s[sent] - logged.esc_rad_s[sent])) <= 2 * math.pi / 60.0


def test_the_replayed_land_and_arming_state_follow_the_log(flight_log):
    from dataclasses import replace

    logged = read_log(flight_log)
    n = len(logged.t_s)
    landing = logged.airborne.copy()
    landing[n - 100:] = False                                      # the land detector: down again
    r = Replay(replace(logged, airborne=landing), "px4")

    def state(i):
        r.set_interval(MSG_ID["EXTENDED_SYS_STATE"], 4000)
        ext = [m for m in r.messages(i) if m.get_type() == "EXTENDED_SYS_STATE"][0]
        hb = r.heartbeat(i)
        return ext.landed_state, bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), hb.system_status

    took_off = int(np.argmax(landing))
    assert state(0) == (mavlink.MAV_LANDED_STATE_ON_GROUND, False, mavlink.MAV_STATE_STANDBY)
    assert state(took_off) == (mavlink.MAV_LANDED_STATE_IN_AIR, True, mavlink.MAV_STATE_ACTIVE)
    assert state(n - 1)[0] == mavlink.MAV_LANDED_STATE_ON_GROUND and state(n - 1)[2] == mavlink.MAV_STATE_STANDBY
    assert state(n - 1)[1]                        # landed, motors still running: armed (no arming state logged)
    # after the end, the last sample's state, also without the log playing
    assert r.state_messages(n + 500)[0].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert "in the air at" in r.state_changes() and "on the ground at" in r.state_changes()
    # the log's own arming state wins over the one derived
    armed = np.zeros(n, bool)
    armed[10:n - 50] = True
    logged_arming = Replay(replace(logged, airborne=landing), "px4", armed=armed)
    assert [bool(logged_arming.heartbeat(i).base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            for i in (5, 10, n - 51, n - 50)] == [False, True, True, False]
    # a log without a land detector: on the ground where the thrust command is idle
    derived = replace(logged, airborne=np.ones(n, bool), airborne_source="derived")
    d = Replay(derived, "ardupilot")
    idle = np.nan_to_num(logged.thrust) <= 0.05
    assert idle[0] and not idle.all()
    assert np.array_equal(d.landed, idle)


def test_the_replay_answers_as_the_autopilot_would(flight_log):
    samples = read_log(flight_log)
    px4 = Replay(samples, "px4")
    assert px4.set_interval(MSG_ID["SERVO_OUTPUT_RAW"], 4000) == mavlink.MAV_RESULT_ACCEPTED
    assert px4.steps["SERVO_OUTPUT_RAW"] == 1
    assert px4.set_interval(MSG_ID["SERVO_OUTPUT_RAW"], 1000) == mavlink.MAV_RESULT_ACCEPTED   # capped at the log
    assert px4.steps["SERVO_OUTPUT_RAW"] == 1
    assert px4.set_interval(MSG_ID["HIGHRES_IMU"], 20000) == mavlink.MAV_RESULT_ACCEPTED
    assert px4.steps["HIGHRES_IMU"] == 5
    assert px4.set_interval(MSG_ID["ACTUATOR_CONTROL_TARGET"], 4000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert px4.set_interval(MSG_ID["LOCAL_POSITION_NED"], 4000) == mavlink.MAV_RESULT_DENIED
    assert px4.set_interval(MSG_ID["ESC_TELEMETRY_1_TO_4"], 20000) == mavlink.MAV_RESULT_UNSUPPORTED
    ap = Replay(samples, "ardupilot")
    assert ap.set_interval(MSG_ID["HIGHRES_IMU"], 4000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.set_interval(MSG_ID["ESC_STATUS"], 20000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.set_interval(MSG_ID["ESC_TELEMETRY_1_TO_4"], 20000) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.heartbeat(0).autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert ap.heartbeat(0).type == mavlink.MAV_TYPE_HEXAROTOR

    # parameters: set, echoed, read back; an unknown name refused
    def msg(m):
        m._header = mavlink.MAVLink_header(m.id, srcSystem=255, srcComponent=190)
        return m
    echo = px4.params.handle(msg(mavlink.MAVLink_param_set_message(1, 1, b"MC_ROLLRATE_P", 0.21, 9)))
    assert echo[0].param_id == "MC_ROLLRATE_P" and echo[0].param_value == pytest.approx(0.21)
    back = px4.params.handle(msg(mavlink.MAVLink_param_request_read_message(1, 1, b"MC_ROLLRATE_P", -1)))
    assert back[0].param_value == pytest.approx(0.21)
    refused = px4.params.handle(msg(mavlink.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1)))
    assert refused[0].get_type() == "PARAM_ERROR" and refused[0].error == ParamErrorCode.DOES_NOT_EXIST
    assert "CA_ROTOR0_PX" in px4.params.values and math.isfinite(px4.params.values["CA_ROTOR0_PX"])


def test_the_fast_path_reads_what_pymavlink_reads(flight_log):
    from identify.logs.mavlink_messages import FIELDS
    from observe.wire import view
    from protocol.hil_codec import FrameReader

    replay, _ = _through_the_replay(read_log(flight_log), "ardupilot")
    packer, parser, reader = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None), FrameReader()
    for i in range(0, 200):
        data = b"".join(m.pack(packer) for m in replay.messages(i))
        slow = [(m.get_type(), FIELDS[m.get_type()](m)) for m in parser.parse_buffer(data)]
        reader.feed(data)
        fast = [(v.get_type(), FIELDS[v.get_type()](v)) for v in (view(f.msgid, f.payload) for f in reader.frames())]
        assert fast == slow and len(fast) >= 4
    assert view(mavlink.MAVLINK_MSG_ID_HEARTBEAT, bytes(9)) is None


def test_a_boot_clock_going_back_is_a_reboot_and_a_late_datagram_is_not():
    from observe.reboot import BootClock

    clock = BootClock()
    assert clock.see("ATTITUDE_QUATERNION", 100.0, 0.0) is None
    assert clock.see("ATTITUDE_QUATERNION", 99.996, 0.01) is None          # one sample back: reordered
    assert clock.see("ATTITUDE_QUATERNION", 100.02, 0.02) is None
    reboot = clock.see("ATTITUDE_QUATERNION", 3.5, 0.03)
    assert reboot is not None and "100.0 s to 3.5 s" in reboot.words
    assert clock.see("HIGHRES_IMU", 3.6, 0.04) is None                      # afresh: the new boot's clocks
    assert clock.see("ATTITUDE_QUATERNION", 3.52, 0.05) is None
    # SERVO_OUTPUT_RAW's 32-bit microseconds wrap after 71.6 minutes: not a reboot
    assert clock.see("SERVO_OUTPUT_RAW", 4294.96, 1.0) is None
    assert clock.see("SERVO_OUTPUT_RAW", 0.03, 1.01) is None


def test_a_reboot_while_the_link_was_lost_is_told_by_how_little_the_clock_advanced():
    from observe.reboot import BootClock

    clock = BootClock()
    clock.see("ATTITUDE", 60.0, 100.0)
    assert clock.see("ATTITUDE", 60.004, 104.0) is None      # a busy receiver reads old messages late
    clock.link_lost()
    assert clock.see("ATTITUDE", 64.0, 108.0) is None        # 4 s gone, 4 s on the clock: the same boot
    clock.link_lost()
    assert clock.see("ATTITUDE", 66.0, 400.0) is not None    # 292 s gone, 2 s on the clock: rebooted meanwhile


def test_the_buffers_keep_nothing_of_the_message_that_tells_a_reboot():
    buffers = StreamBuffers(60.0, 50.0)
    old = mavlink.MAVLink_attitude_message(30_000, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3)
    new = mavlink.MAVLink_attitude_message(2_000, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3)
    assert buffers.add(old, 1.0) and buffers.reboot is None
    assert not buffers.add(new, 1.1) and buffers.reboot is not None
    assert buffers.rings["ATTITUDE"].count == 1
    clock_only = StreamBuffers(60.0, 50.0)
    clock_only.add(mavlink.MAVLink_system_time_message(0, 30_000), 1.0)
    assert clock_only.reboot is None
    clock_only.add(mavlink.MAVLink_system_time_message(0, 1_500), 1.5)
    assert clock_only.reboot is not None and clock_only.reboot[0] == "SYSTEM_TIME"
