"""arc-gcs autopilot apply against the real observer and arc-replay: a drawn fleet hexacopter (seed 2,
vehicle 4) flown 28 s in the simulator, recorded as a PX4 ULog at 250 Hz and replayed in real time
as a PX4 autopilot to arc-onboard --observe. The replayed autopilot's land state (EXTENDED_SYS_STATE,
passed on by the observer) decides: refused while it is in the air (the suggestion comes with the
first axis identified, some 15 s into the flight), accepted once it has landed;
the suggestion goes through the observer's routing and the replayed autopilot reads it back.

The simulated hover does not land: its log's land detector is set landed from 24 s and its arming
state off from 25 s, so that one flight has both (a second replay process would be a reboot to the
observer, which starts its estimates afresh)."""
import json
import re
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from harness.fleet.draw import draw_vehicle
from harness.logwrite import record_flight, write_log
from observe_rig import ENV, ROOT, free_port, start_observer, start_replay, stop, wait_for_line

pytestmark = pytest.mark.slow

LANDS_S, DISARMS_S = 24.0, 25.0


def gcs(port, *args, timeout=120):
    return subprocess.run([sys.executable, "-m", "groundstation.cli", f"udpin:127.0.0.1:{port}", "--no-tlog", *args],
                          capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=timeout)


def _landing_flight(vehicle, log):
    flight = record_flight("hover", vehicle=str(vehicle), duration=28.0, log_rate_hz=250.0)
    t = flight.data["t_us"] * 1e-6
    landed = flight.data["landed"] | (t >= LANDS_S)
    armed = flight.data["armed"] & (t < DISARMS_S)
    write_log(replace(flight, data={**flight.data, "landed": landed, "armed": armed}), log)
    assert not landed[(t > 5.0) & (t < LANDS_S)].any()      # in the air from take-off to the landing


def test_apply_is_refused_in_the_air_and_reaches_the_autopilot_once_landed(tmp_path):
    vehicle, log = tmp_path / "hexa.toml", tmp_path / "hexa.ulg"
    vehicle.write_text(draw_vehicle(2, 4).text)
    _landing_flight(vehicle, log)
    vehicle_port, gcs_port = free_port(), free_port()
    observer = start_observer("px4", vehicle_port, gcs_port, "--airframe", str(vehicle))
    replay = start_replay(log, "px4", vehicle_port, "--speed", "1")
    try:
        wait_for_line(replay, "interval of message", 30.0)
        # in the air (the log's first 24 s): the report comes complete, the replayed PX4 is armed and
        # IN_AIR, passed on by the observer; an apply without --in-flight is refused and sends nothing
        started = time.monotonic()
        while "roll -" in wait_for_line(observer, "arc-observe: estimates (", LANDS_S)[-1]:
            pass                                    # until roll is identified: a suggestion to refuse
        refused = gcs(gcs_port, "--timeout", "5", "autopilot", "apply", "--yes")
        assert time.monotonic() - started < LANDS_S, "the report came after the landing: nothing tested"
        assert refused.returncode == 1, refused.stdout + refused.stderr
        assert "not known to be landed (in air)" in refused.stderr and "--in-flight sends anyway" in refused.stderr
        # landed and disarmed (after the log's end its last state holds): the same apply is accepted
        wait_for_line(replay, "the log has played", 60.0)
        done = gcs(gcs_port, "--timeout", "60", "autopilot", "apply", "--yes")
        assert done.returncode == 0, done.stdout + done.stderr
        planned = dict(re.findall(r"^(MC_\w+) +\S+ -> (\S+)$", done.stdout, re.M))
        back = dict(re.findall(r"^(MC_\w+) +read back +(\S+)  applied$", done.stdout, re.M))
        assert "MC_ROLLRATE_P" in back and back == planned, done.stdout
        assert f"{len(back)} applied to PX4 1/1" in done.stdout
        assert float(back["MC_ROLLRATE_P"]) != 0.15  # PX4's default, what the log's autopilot had
        shown = gcs(gcs_port, "--timeout", "15", "autopilot", "show", "--json")
        assert shown.returncode == 0, shown.stderr
        report = json.loads(shown.stdout)
        # an independent read of the autopilot through the same routing
        got = gcs(gcs_port, "--sysid", "1", "param", "get", "MC_ROLLRATE_P")
        assert got.returncode == 0, got.stderr
        assert float(got.stdout.split()[1]) == pytest.approx(float(back["MC_ROLLRATE_P"]), rel=1e-3)
        # and the observer reports the new values as current
        current = {g["name"]: g["current"] for g in report["gains"]}
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not all(
                current.get(n) == pytest.approx(float(v), rel=1e-3) for n, v in back.items()):
            shown = gcs(gcs_port, "--timeout", "15", "autopilot", "show", "--json")
            current = {g["name"]: g["current"] for g in json.loads(shown.stdout)["gains"]}
        assert all(current.get(n) == pytest.approx(float(v), rel=1e-3) for n, v in back.items()), (current, back)
        print(f"\napplied to the replayed PX4 and read back: {back}")
    finally:
        stop(replay)
        stop(observer)
