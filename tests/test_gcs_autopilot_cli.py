"""arc-gcs autopilot show|apply over real UDP against a stand-in PX4 autopilot and the observer's
reports about it (tests/px4_standin.py, another process); arc-gcs runs in this process (its
``main``), and once as a process of its own."""
import io
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation import cli

ROOT = Path(__file__).resolve().parent.parent
STANDIN = ROOT / "tests" / "px4_standin.py"


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def autopilot(request):
    """Start the stand-in (options from the test's parameter); yield its port."""
    port = free_udp_port()
    options = getattr(request, "param", [])
    proc = subprocess.Popen([sys.executable, str(STANDIN), str(port), "--duration", "60", *options],
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    yield port
    proc.kill()
    proc.wait(5)


def gcs(port, *args, stdin="", timeout="8"):
    """arc-gcs ... autopilot ARGS in this process: (exit code, stdout, stderr)."""
    out, err, old = io.StringIO(), io.StringIO(), (sys.stdin, sys.stdout, sys.stderr)
    sys.stdin, sys.stdout, sys.stderr = io.StringIO(stdin), out, err
    try:
        code = cli.main([f"udpin:127.0.0.1:{port}", "--no-tlog", "--timeout", timeout, "autopilot", *args])
    finally:
        sys.stdin, sys.stdout, sys.stderr = old
    return code, out.getvalue(), err.getvalue()


def currents(port):
    code, out, err = gcs(port, "show", "--json")
    assert code == 0, err
    return {g["name"]: g["current"] for g in json.loads(out)["gains"]}


def test_the_process_shows_the_table_and_applies_the_suggestion_which_reads_back(autopilot):
    proc = subprocess.run([sys.executable, "-m", "groundstation.cli", f"udpin:127.0.0.1:{autopilot}", "--no-tlog",
                           "autopilot", "show"], capture_output=True, text=True, timeout=60, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    code, out, err = proc.returncode, proc.stdout, proc.stderr
    assert code == 0, err
    assert "PX4 1/1, landed: yes (on ground)" in out
    roll_p = next(line for line in out.splitlines() if line.startswith("MC_ROLLRATE_P"))
    assert roll_p.split()[1:5] == ["roll", "0.15", "0.21", "+40.0%"]
    assert "yaw not excited enough" in out and "62 -> 55" in out
    code, out, err = gcs(autopilot, "apply", "--yes")
    assert code == 0, err + out
    assert "6 applied to PX4 1/1" in out
    assert "MC_PITCHRATE_D   read back     0.0045  applied" in out
    now = currents(autopilot)  # the observer reports the autopilot's values: the new ones
    assert now["MC_ROLLRATE_P"] == 0.21 and now["MC_PITCHRATE_D"] == 0.0045
    assert now["MC_YAWRATE_P"] == 0.2  # no suggestion: untouched
    code, out, err = gcs(autopilot, "apply", "--yes")
    assert code == 0 and "nothing to apply: the autopilot already has ARC's suggestion" in out


def test_apply_asks_first_and_sends_nothing_unless_confirmed(autopilot):
    code, out, err = gcs(autopilot, "apply", stdin="n\n")
    assert code == 1 and "not confirmed" in err and "send 6 change(s) to PX4 1/1? [y/N]" in out
    assert currents(autopilot)["MC_ROLLRATE_P"] == 0.15


@pytest.mark.parametrize("autopilot", [["--p-max", "0.22"]], indirect=True)
def test_a_refused_set_is_shown_with_its_reason_and_the_exit_code_says_so(autopilot):
    code, out, err = gcs(autopilot, "apply", "--yes")
    assert code == 1
    assert "1 of 6 refused: MC_PITCHRATE_P" in err
    line = next(line for line in out.splitlines() if line.startswith("MC_PITCHRATE_P") and "read back" in line)
    assert "0.15  refused: refused by the autopilot (VALUE_OUT_OF_RANGE)" in line
    now = currents(autopilot)
    assert now["MC_PITCHRATE_P"] == 0.15 and now["MC_ROLLRATE_P"] == 0.21


@pytest.mark.parametrize("autopilot", [["--in-air"]], indirect=True)
def test_apply_refuses_while_airborne_unless_in_flight(autopilot):
    code, out, err = gcs(autopilot, "apply", "--yes")
    assert code == 1 and "not known to be landed (in air); --in-flight sends anyway" in err
    assert currents(autopilot)["MC_ROLLRATE_P"] == 0.15
    code, out, err = gcs(autopilot, "apply", "--yes", "--in-flight")
    assert code == 0, err
    assert currents(autopilot)["MC_ROLLRATE_P"] == 0.21


def test_without_an_observer_show_times_out_with_exit_code_3():
    code, out, err = gcs(free_udp_port(), "show", timeout="1")
    assert code == 3 and "no ARC_AUTOPILOT_GAIN about an autopilot" in err and out == ""
