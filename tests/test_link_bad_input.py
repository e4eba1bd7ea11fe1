"""Bad input on the GCS port of a running onboard process: it answers properly, never applies a bad
value, keeps its learned state, and its control loop answers every sample throughout (a vehicle
driven in lockstep from a thread the whole time), including a 10,000 frame/s flood."""
import json
import math
import random
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from onboard.airframe import load_airframe
from harness.rigs import HUMMINGBIRD, VehicleDriver, flood_frames, start_onboard, stop
from onboard.node.persistence import STATE_FILE, StateStore, airframe_fingerprint
from protocol import hil_codec
from protocol.commands import send_command
from protocol.dialect import mavlink
from protocol.links import open_link
from protocol.param_client import ParamClient, ParamError
from protocol.params import ParamErrorCode, defaults, float32

ROOT = Path(__file__).resolve().parents[1]  # the checkout: the flood process runs its code

VEHICLE = (1, 1)
LEARNT = {"inertia": [0.0061, 0.0057, 0.0091], "mass": 0.305, "mass_variance": 1e-6,
          "motor_gains": [0.92, 0.9, 0.91, 0.89]}


class SteadyVehicle(threading.Thread):
    """Drives the vehicle link at about 500 Hz in lockstep until stopped; records every round trip."""

    def __init__(self, driver):
        super().__init__(daemon=True)
        self.driver = driver
        self.rtts = []
        self.error = None
        self._halt = threading.Event()

    def run(self):
        try:
            while not self._halt.is_set():
                self.rtts.append(self.driver.step(timeout=5.0))
                time.sleep(0.002)
        except Exception as exc:  # a timeout: the loop did not answer a sample
            self.error = exc

    def stop(self):
        self._halt.set()
        self.join(10)


@pytest.fixture(scope="module")
def onboard(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("bad-input")
    airframe = load_airframe(HUMMINGBIRD)
    StateStore(workdir / "state", airframe.name, fingerprint=airframe_fingerprint(airframe)).save(
        {"params": {**defaults(), "ARC_GAMMA": 2.0}, **LEARNT})
    driver = VehicleDriver()
    port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port.bind(("127.0.0.1", 0))
    gcs_port = port.getsockname()[1]
    port.close()
    proc = start_onboard(f"tcp:127.0.0.1:{driver.port}", f"udpin:127.0.0.1:{gcs_port}", "--state-dir",
                         str(workdir / "state"), workdir=workdir)
    driver.accept()
    vehicle = SteadyVehicle(driver)
    vehicle.start()
    gcs = open_link(f"udpout:127.0.0.1:{gcs_port}", 255, 190)
    gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    yield {"proc": proc, "gcs": gcs, "port": gcs_port, "vehicle": vehicle, "workdir": workdir}
    vehicle.stop()
    driver.close()
    gcs.close()
    stop(proc)


def send_raw(port, datagrams):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for d in datagrams:
            s.sendto(d, ("127.0.0.1", port))


def inertia(gcs):
    msg = gcs.recv_match(type="ARC_INERTIA", blocking=True, timeout=10)
    assert msg is not None
    return list(msg.inertia)


def assert_healthy(env):
    """Alive, every sample answered, parameters and learned state as they were."""
    assert env["proc"].poll() is None
    assert env["vehicle"].error is None and env["vehicle"].is_alive()
    client = ParamClient(env["gcs"].mav.send, *VEHICLE)
    assert client.get(env["gcs"], "ARC_GAMMA") == 2.0 and client.get(env["gcs"], "ARC_K") == -1.0
    assert inertia(env["gcs"]) == pytest.approx(LEARNT["inertia"], rel=1e-6)


def test_malformed_bytes_are_ignored(onboard):
    rng = random.Random(1)
    mav = mavlink.MAVLink(None, 255, 190)
    frame = bytes(mav.param_set_encode(1, 1, b"ARC_GAMMA", 50.0, 9).pack(mav))
    junk = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) for _ in range(200)]  # random bytes
    junk += [frame[:k] for k in range(1, len(frame))]                                             # truncated
    for bit in range(8, 8 * len(frame)):                                                          # bit flips
        flipped = bytearray(frame)
        flipped[bit // 8] ^= 1 << (bit % 8)
        junk.append(bytes(flipped))
    bad_crc = bytearray(frame)
    bad_crc[-2] ^= 0x55
    junk.append(bytes(bad_crc))                                                                   # wrong CRC
    junk.append(hil_codec.pack_frame(0x7FF0F, 0, bytes(30), 0, 255, 190))                        # unknown id
    junk.append(bytes(rng.randrange(256) for _ in range(60000)))                                  # oversized
    send_raw(onboard["port"], junk)
    # none of the damaged PARAM_SETs was applied (a flipped bit in the value or name breaks the CRC)
    assert_healthy(onboard)


@pytest.mark.parametrize("name, value, code", [
    ("ARC_GAMMA", math.nan, ParamErrorCode.VALUE_OUT_OF_RANGE),
    ("ARC_GAMMA", math.inf, ParamErrorCode.VALUE_OUT_OF_RANGE),
    ("ARC_GAMMA", -math.inf, ParamErrorCode.VALUE_OUT_OF_RANGE),
    ("ARC_GAMMA", 1e6, ParamErrorCode.VALUE_OUT_OF_RANGE),
    ("ARC_K", -2.0, ParamErrorCode.VALUE_OUT_OF_RANGE),          # below -1 (automatic)
    ("ARC_CTRL", 1.5, ParamErrorCode.VALUE_OUT_OF_RANGE),        # not an integer
    ("ARC_CTRL", 7.0, ParamErrorCode.VALUE_OUT_OF_RANGE),        # not a choice
    ("ARC_NO_SUCH", 1.0, ParamErrorCode.DOES_NOT_EXIST),
])
def test_bad_param_set_is_refused_with_the_unchanged_value_and_the_reason(onboard, name, value, code):
    gcs = onboard["gcs"]
    client = ParamClient(gcs.mav.send, *VEHICLE)
    with pytest.raises(ParamError) as refused:
        client.set(gcs, name, value)
    assert refused.value.code == code
    if code != ParamErrorCode.DOES_NOT_EXIST:
        assert client.values[name] == {"ARC_GAMMA": 2.0, "ARC_K": -1.0, "ARC_CTRL": 1}[name]  # the echo
    assert_healthy(onboard)


@pytest.mark.parametrize("command, params, result, reason", [
    (mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, 1.5], mavlink.MAV_RESULT_DENIED, "disarmed"),
    (mavlink.MAV_CMD_NAV_LAND, [], mavlink.MAV_RESULT_DENIED, "not flying"),
    (mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, [1], mavlink.MAV_RESULT_DENIED, "needs hover"),
    (mavlink.MAV_CMD_ARC_SET_CONTROLLER, [5], mavlink.MAV_RESULT_DENIED, "controller must be"),
    (mavlink.MAV_CMD_ARC_KN_CALIBRATE, [math.nan], mavlink.MAV_RESULT_DENIED, "mass must be"),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [math.nan, 1000], mavlink.MAV_RESULT_DENIED, "finite"),
    (mavlink.MAV_CMD_DO_SET_SERVO, [1, 1500], mavlink.MAV_RESULT_UNSUPPORTED, None),
])
def test_commands_in_the_wrong_state_are_refused_with_a_reason(onboard, command, params, result, reason):
    gcs = onboard["gcs"]
    ack = send_command(gcs, VEHICLE, command, params)
    assert ack.result == result
    if reason is not None:
        text = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=5)
        assert text is not None and reason in text.text
    assert_healthy(onboard)


def test_a_10000_frame_per_second_flood_is_survived_and_the_loop_keeps_answering(onboard):
    vehicle = onboard["vehicle"]
    before = len(vehicle.rtts)
    # a separate process floods the GCS port for 2 s (bounded), with valid, bad and oversized frames
    out = subprocess.run([sys.executable, "-m", "harness.bench.link", "_flood", str(onboard["port"]), "10000", "2",
                          "0"], capture_output=True, text=True, timeout=30, cwd=str(ROOT))
    assert out.returncode == 0, out.stderr
    during = len(vehicle.rtts) - before
    assert during > 100  # samples kept being answered during the flood, none timed out
    assert_healthy(onboard)
    assert len(flood_frames()) > 20


def test_after_all_that_the_state_file_still_holds_what_was_learnt(onboard):
    # (the vehicle sits on the ground disarmed: nothing adapts, so what it saves is what it resumed)
    saved_at = (onboard["workdir"] / "state" / STATE_FILE).stat().st_mtime_ns
    stop(onboard["proc"])  # a clean shutdown saves
    assert onboard["proc"].returncode == 0
    assert (onboard["workdir"] / "state" / STATE_FILE).stat().st_mtime_ns > saved_at
    saved = json.loads((onboard["workdir"] / "state" / STATE_FILE).read_text())
    assert saved["params"]["ARC_GAMMA"] == float32(2.0)
    assert saved["inertia"] == pytest.approx(LEARNT["inertia"], rel=1e-6)
    assert saved["mass"] == pytest.approx(LEARNT["mass"])
