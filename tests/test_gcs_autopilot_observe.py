"""arc-gcs autopilot apply against the real observer and arc-replay: a simulated hover recorded as a
PX4 ULog (arc-scenario --record-log), replayed as a PX4 autopilot to arc-onboard --observe. The
replayed autopilot's land state (EXTENDED_SYS_STATE, passed on by the observer) decides: refused
while it is in the air, accepted on the ground; the suggestion goes through the observer's routing
and the replayed autopilot reads it back."""
import json
import re
import subprocess
import sys
import time

import pytest

from observe_rig import ENV, ROOT, free_port, start_observer, start_replay, stop, wait_for_line

pytestmark = pytest.mark.slow

AIRFRAME = ROOT / "sim" / "vehicles" / "hummingbird.toml"


def gcs(port, *args, timeout=120):
    return subprocess.run([sys.executable, "-m", "groundstation.cli", f"udpin:127.0.0.1:{port}", "--no-tlog", *args],
                          capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=timeout)


def test_apply_is_refused_in_the_air_and_reaches_the_autopilot_on_the_ground(tmp_path):
    log = tmp_path / "hover.ulg"
    subprocess.run([sys.executable, "-m", "harness.scenarios.cli", "hover", "--record-log", str(log), "--log-rate",
                    "250", "--duration", "20"], check=True, capture_output=True, env=ENV, cwd=ROOT, timeout=120)
    vehicle_port, gcs_port = free_port(), free_port()
    observer = start_observer("px4", vehicle_port, gcs_port, "--airframe", str(AIRFRAME))
    replay = start_replay(log, "px4", vehicle_port, "--speed", "4")
    second = None
    try:
        # the log ends in the air: the replayed PX4 stays armed, EXTENDED_SYS_STATE IN_AIR, passed on by
        # the observer; an apply without --in-flight is refused and sends nothing
        wait_for_line(replay, "the log has played", 90.0)
        refused = gcs(gcs_port, "--timeout", "60", "autopilot", "apply", "--yes")
        assert refused.returncode == 1, refused.stdout + refused.stderr
        assert "not known to be landed (in air)" in refused.stderr and "--in-flight sends anyway" in refused.stderr
        stop(replay)
        # the next flight of the same vehicle, on the ground before its take-off (1 s into the log, here
        # 10 s): disarmed, ON_GROUND; the same apply is accepted and read back
        second = start_replay(log, "px4", vehicle_port, "--speed", "0.1")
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
    finally:
        stop(replay)
        if second is not None:
            stop(second)
        stop(observer)
