"""arc-gcs autopilot apply against the real observer and arc-replay: a simulated hover recorded as a
PX4 ULog (arc-scenario --record-log), replayed as a PX4 autopilot to arc-onboard --observe, whose
suggestion arc-gcs applies through the observer's routing; the replayed autopilot reads it back."""
import json
import re
import subprocess
import sys
import time

import pytest

from observe_rig import ENV, ROOT, free_port, start_observer, start_replay, stop

pytestmark = pytest.mark.slow

AIRFRAME = ROOT / "sim" / "vehicles" / "hummingbird.toml"


def gcs(port, *args, timeout=120):
    return subprocess.run([sys.executable, "-m", "groundstation.cli", f"udpin:127.0.0.1:{port}", "--no-tlog", *args],
                          capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=timeout)


def test_apply_reaches_the_replayed_autopilot_which_reads_the_suggestion_back(tmp_path):
    log = tmp_path / "hover.ulg"
    subprocess.run([sys.executable, "-m", "harness.scenarios.cli", "hover", "--record-log", str(log), "--log-rate",
                    "250", "--duration", "20"], check=True, capture_output=True, env=ENV, cwd=ROOT, timeout=120)
    vehicle_port, gcs_port = free_port(), free_port()
    observer = start_observer("px4", vehicle_port, gcs_port, "--airframe", str(AIRFRAME))
    replay = start_replay(log, "px4", vehicle_port, "--speed", "3")
    try:
        # the replayed PX4 is armed and the observer passes on no landed state: only --in-flight applies
        done = gcs(gcs_port, "--timeout", "90", "autopilot", "apply", "--yes", "--in-flight")
        assert done.returncode == 0, done.stdout + done.stderr
        planned = dict(re.findall(r"^(MC_\w+) +\S+ -> (\S+)$", done.stdout, re.M))
        back = dict(re.findall(r"^(MC_\w+) +read back +(\S+)  applied$", done.stdout, re.M))
        assert "MC_ROLLRATE_P" in back and back == planned, done.stdout
        assert f"{len(back)} applied to PX4 1/1" in done.stdout
        assert float(back["MC_ROLLRATE_P"]) != 0.15  # PX4's default, what the log's autopilot had
        # an independent read of the autopilot through the same routing
        got = gcs(gcs_port, "--sysid", "1", "param", "get", "MC_ROLLRATE_P")
        assert got.returncode == 0, got.stderr
        assert float(got.stdout.split()[1]) == pytest.approx(float(back["MC_ROLLRATE_P"]), rel=1e-3)
        # and the observer, reading the autopilot's parameters again, reports the new values as current
        deadline, current = time.monotonic() + 40.0, {}
        while time.monotonic() < deadline:
            shown = gcs(gcs_port, "--timeout", "15", "autopilot", "show", "--json")
            assert shown.returncode == 0, shown.stderr
            current = {g["name"]: g["current"] for g in json.loads(shown.stdout)["gains"]}
            if all(current.get(n) == pytest.approx(float(v), rel=1e-3) for n, v in back.items()):
                break
        assert all(current.get(n) == pytest.approx(float(v), rel=1e-3) for n, v in back.items()), (current, back)
    finally:
        stop(replay)
        stop(observer)
