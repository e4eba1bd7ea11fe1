"""arc-gcs headless commands over real UDP on 127.0.0.1 against a stand-in vehicle.

The vehicle is a thread behind a udpout link: heartbeat and estimate telemetry at 10 Hz, and
the real ParamServer / CommandServer (groundstation.replay.FakeVehicle) answering requests.
"""
import re
import json
import socket
import subprocess
import sys
import threading
import time

import pytest

from groundstation import cli
from groundstation.replay import FakeVehicle, read_tlog
from protocol.dialect import mavlink
from protocol.links import open_link


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class UdpVehicle:
    def __init__(self, port, command_results=None):
        self.fake = FakeVehicle(command_results=command_results)
        self.link = open_link(f"udpout:127.0.0.1:{port}", 1, 1)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        mav, next_t, t_ms = self.link.mav, 0.0, 0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_t:
                next_t = now + 0.1
                t_ms += 100
                try:
                    mav.send(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                                  mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1, 3))
                    mav.send(mav.sys_status_encode(7, 7, 7, 55, 12100, 150, 80, 0, 0, 0, 0, 0, 0))
                    mav.send(mav.arc_inertia_encode(t_ms, [5.6e-3, 5.6e-3, 8.9e-3], [0, 0, 0], [0, 0, 0], 7, 0, 1, 0, 3))
                    mav.send(mav.arc_mass_encode(t_ms, 0.298, 1e-6, 8.39e-6, 2.9, 0, 1))
                except OSError:
                    pass
            msg = self.link.recv_match(blocking=True, timeout=0.02)
            if msg is not None and msg.get_type() != "BAD_DATA":
                for out in self.fake(msg):
                    mav.send(out)

    def stop(self):
        self._stop.set()
        self.thread.join(2)
        self.link.close()


@pytest.fixture
def vehicle(request):
    port = free_udp_port()
    results = getattr(request, "param", None)
    v = UdpVehicle(port, results)
    v.port = port
    yield v
    v.stop()


def gcs(vehicle, *args, capsys, timeout="5"):
    code = cli.main([f"udpin:127.0.0.1:{vehicle.port}", "--no-tlog", "--timeout", timeout, *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_connection_is_optional_before_the_subcommand():
    assert cli.split_connection(["param", "list"]) == ["param", "list"]
    assert cli.split_connection(["--sysid", "2", "tcp:h:1", "cmd", "arm"]) == ["--sysid", "2", "--connection",
                                                                             "tcp:h:1", "cmd", "arm"]
    assert cli.split_connection(["/dev/ttyUSB0:57600"]) == ["--connection", "/dev/ttyUSB0:57600"]
    assert cli.split_connection(["udpin:0.0.0.0:1", "udpin:0.0.0.0:2"]) == [
        "--connection", "udpin:0.0.0.0:1", "--connection", "udpin:0.0.0.0:2"]


def test_headless_commands_take_one_connection(capsys):
    assert cli.main(["udpin:127.0.0.1:1", "udpin:127.0.0.1:2", "--no-tlog", "cmd", "arm"]) == 2
    assert "one connection" in capsys.readouterr().err


def test_param_set_get_and_list(vehicle, capsys):
    code, out, _ = gcs(vehicle, "param", "set", "ARC_GAMMA", "3.5", capsys=capsys)
    assert (code, out.strip()) == (0, "ARC_GAMMA 3.5")
    assert vehicle.fake.params.values["ARC_GAMMA"] == 3.5
    code, out, _ = gcs(vehicle, "param", "get", "ARC_GAMMA", capsys=capsys)
    assert (code, out.strip()) == (0, "ARC_GAMMA 3.5")
    code, out, _ = gcs(vehicle, "param", "list", "--filter", "MASS_", capsys=capsys)
    assert code == 0
    names = [line.split()[0] for line in out.splitlines()]
    assert names and all("MASS_" in n for n in names)


def test_param_set_refusals_and_unknowns_exit_1(vehicle, capsys):
    code, _, err = gcs(vehicle, "param", "set", "ARC_GAMMA", "-1", capsys=capsys)
    assert code == 1 and "outside" in err and err.count("\n") == 1
    code, _, err = gcs(vehicle, "param", "set", "ARC_GAMMA", "-1", "--force", capsys=capsys)
    assert code == 1 and "VALUE_OUT_OF_RANGE" in err  # refused by the vehicle this time
    assert vehicle.fake.params.values["ARC_GAMMA"] == 1.0
    code, _, err = gcs(vehicle, "param", "get", "NO_SUCH_PARAM", capsys=capsys)
    assert code == 1 and "no such parameter" in err
    code, _, err = gcs(vehicle, "param", "set", "ARC_GAMMA", "abc", capsys=capsys)
    assert code == 2 and "not a number" in err


def test_param_save_and_load(vehicle, capsys, tmp_path):
    path = tmp_path / "vehicle.parm"
    code, out, _ = gcs(vehicle, "param", "save", str(path), capsys=capsys)
    assert code == 0 and path.exists()
    text = path.read_text()
    assert re.search(r"^ARC_K +-1 ", text, re.M)  # the default, automatic
    path.write_text(re.sub(r"^(ARC_K +)-1 ", r"\g<1>2.5 ", text, flags=re.M))
    code, out, err = gcs(vehicle, "param", "load", str(path), capsys=capsys)  # asked, no terminal: not sent
    assert code == 1 and "not confirmed" in err and "ARC_K" in out and "-> 2.5" in out
    assert vehicle.fake.params.values["ARC_K"] == -1.0
    code, out, _ = gcs(vehicle, "param", "load", str(path), "--yes", capsys=capsys)
    assert code == 0 and "ARC_K 2.5" in out and "1 changed" in out
    assert vehicle.fake.params.values["ARC_K"] == 2.5
    code, out, _ = gcs(vehicle, "param", "defaults", capsys=capsys)
    assert code == 0 and vehicle.fake.params.values["ARC_K"] == -1.0


def test_commands_and_their_acks(vehicle, capsys):
    code, out, _ = gcs(vehicle, "cmd", "arm", capsys=capsys)
    assert (code, out.strip()) == (0, "arm: accepted")
    code, out, _ = gcs(vehicle, "cmd", "takeoff", "2", capsys=capsys)
    assert code == 0
    takeoff = [m for m in vehicle.fake.received if m.get_type() == "COMMAND_LONG" and m.command == 22][-1]
    assert takeoff.param7 == 2.0
    code, out, _ = gcs(vehicle, "cmd", "calibrate", capsys=capsys)  # IN_PROGRESS counts as started
    assert code == 0 and out.startswith("calibrate: in progress")


@pytest.mark.parametrize("vehicle", [{mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (mavlink.MAV_RESULT_DENIED, None,
                                                                           "not on the ground")}], indirect=True)
def test_a_denied_command_exits_1_with_the_reason(vehicle, capsys):
    code, _, err = gcs(vehicle, "cmd", "arm", capsys=capsys)
    assert code == 1 and "denied" in err and "not on the ground" in err


def test_unsupported_command_exits_1(vehicle, capsys):
    code, _, err = gcs(vehicle, "cmd", "reset", capsys=capsys)
    assert code == 1 and "unsupported" in err


def test_no_vehicle_is_a_timeout_and_bad_arguments_exit_2(capsys):
    code = cli.main([f"udpin:127.0.0.1:{free_udp_port()}", "--no-tlog", "--timeout", "0.5", "cmd", "land"])
    assert code == 3 and "no heartbeat" in capsys.readouterr().err
    assert cli.main(["nonsense:1", "cmd", "arm"]) == 2
    with pytest.raises(SystemExit) as exit_:
        cli.main(["cmd", "fly-to-the-moon"])
    assert exit_.value.code == 2
    assert cli.main(["--no-tlog", "cmd", "takeoff", "-5"]) == 2


def test_watch_json_prints_one_object_a_second_with_the_keys(vehicle, tmp_path):
    # the real entry point, as a user runs it; with a tlog
    env_dir = tmp_path / "logs"
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", f"udpin:127.0.0.1:{vehicle.port}", "watch", "--json",
         "--duration", "3"], capture_output=True, text=True, timeout=30,
        env={**__import__("os").environ, "ARC_GCS_LOG_DIR": str(env_dir)})
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(lines) == 3
    last = lines[-1]
    assert last["inertia_estimate"] == pytest.approx([5.6e-3, 5.6e-3, 8.9e-3], rel=1e-6)
    assert last["mass_estimate"] == pytest.approx(0.298, rel=1e-6)
    assert last["cpu_load_pct"] == pytest.approx(5.5) and last["battery_voltage_v"] == pytest.approx(12.1)
    assert last["armed"] is False
    assert last["link"]["packet_loss_pct"] == 0.0 and last["link"]["msgs_per_s"] > 20
    # the run's tlog is MAVProxy's format: pymavlink reads it back
    (tlog,) = env_dir.glob("arc-gcs-*.tlog")
    records = read_tlog(tlog)
    assert len(records) > 50
    from pymavlink import mavutil

    from protocol.dialect import use_in_mavutil

    use_in_mavutil()
    log = mavutil.mavlink_connection(str(tlog), dialect="arc_mavlink")
    kinds = set()
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
    assert {"HEARTBEAT", "ARC_INERTIA", "ARC_MASS", "SYS_STATUS"} <= kinds
