"""The ground station against the real sim and onboard processes over loopback (slow).

- The TUI (Textual pilot) on a lockstep sim + ``onboard --auto``: after the calibration the
  estimates panel shows Jxx, Jyy, Jzz and the mass within 5 % of the vehicle file's truth; a
  gain edited in the parameter screen reaches the onboard (read back with PARAM_REQUEST_READ
  and in its saved state); an invalid one is refused by the UI and, sent anyway, by the onboard.
- arc-demo: the TUI in a pseudo-terminal comes up with live numbers and quitting it leaves no
  child process; ``--no-tui`` stops its children on SIGINT, SIGTERM and even SIGKILL (PDEATHSIG);
  ``arc-gcs watch --json --duration 10`` against it prints at least 9 lines with the keys.
"""
import asyncio
import codecs
import json
import os
import pty
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from textual.widgets import DataTable

from groundstation.app import ArcGcsApp
from groundstation.model import StatusText
from groundstation.screens import ParamEditScreen
from groundstation.session import GroundStation

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = ROOT / "sim" / "vehicles" / "hummingbird.toml"
TRUTH_J = (5.6e-3, 5.6e-3, 8.9e-3)  # hummingbird.toml [vehicle] inertia
TRUTH_MASS = 0.298


def free_tcp_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def children_of(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_gone(pids, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if alive(p)]


@pytest.fixture
def lockstep(tmp_path):
    """sim (lockstep) + onboard --auto, the GCS link to a station bound on a free UDP port."""
    station = GroundStation("udpin:127.0.0.1:0", tlog=tmp_path / "live.tlog")
    gcs_port = station.conn.port.getsockname()[1]
    port = free_tcp_port()
    sim = subprocess.Popen([sys.executable, "-m", "sim.cli", "--vehicle", str(VEHICLE), "--link",
                            f"tcpin:127.0.0.1:{port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    onboard = subprocess.Popen(
        [sys.executable, "-m", "onboard.node.cli", "--vehicle-link", f"tcp:127.0.0.1:{port}", "--gcs",
         f"udpout:127.0.0.1:{gcs_port}", "--airframe", str(VEHICLE), "--state-dir", str(tmp_path / "state"),
         "--auto"], stdout=subprocess.DEVNULL, stderr=open(tmp_path / "onboard.log", "wb"))
    station.state_dir = tmp_path / "state"
    yield station
    station.stop()
    for p in (onboard, sim):
        p.terminate()
    for p in (onboard, sim):
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


async def until(pilot, predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        await pilot.pause(0.1)
    return bool(predicate())


def shown_number(text, label):
    m = re.search(rf"{label}\s+(-?[\d.]+(?:e-?\d+)?)", text)
    assert m, f"{label} not shown in {text!r}"
    return float(m.group(1))


def test_tui_shows_converged_estimates_and_edits_reach_the_onboard(lockstep):
    station = lockstep
    app = ArcGcsApp(station, blink=False)
    done = []

    def calibration_done():
        v = station.fleet.vehicles.get(1)
        return v is not None and any("calibration done" in m.text for m in v.messages)

    async def go():
        async with app.run_test(size=(80, 24)) as pilot:
            assert await until(pilot, calibration_done, 240), "no 'calibration done' from the onboard"
            await pilot.pause(1.0)
            text = str(app.query_one("#estimates").render())
            for label, truth in zip(("Jxx", "Jyy", "Jzz"), TRUTH_J):
                assert shown_number(text, label) == pytest.approx(truth, rel=0.05), text
            assert shown_number(text, "mass") == pytest.approx(TRUTH_MASS, rel=0.05), text

            # A valid gain through the parameter screen
            v = station.vehicle(1)
            assert await until(pilot, lambda: v.params.fetch_status == "complete", 30)
            await pilot.press("slash", *"GAMMA", "enter")
            await pilot.pause(0.3)
            table = app.query_one("#param-table", DataTable)
            shown = [str(table.get_row_at(i)[0]) for i in range(table.row_count)]
            assert shown == ["ARC_GAMMA", "ARC_GAMMA_RLS"]   # the filter; Enter edits the first
            await pilot.press("enter")
            await pilot.pause(0.2)
            assert isinstance(app.screen, ParamEditScreen)
            await pilot.press("2", ".", "5", "enter")
            assert await until(pilot, lambda: v.params.edits.get("ARC_GAMMA") is not None
                               and v.params.edits["ARC_GAMMA"].status == "confirmed", 10)

            # read back with PARAM_REQUEST_READ
            with station.lock:
                del v.params.values["ARC_GAMMA"]
            station.read_param(1, "ARC_GAMMA")
            assert await until(pilot, lambda: "ARC_GAMMA" in v.params.values, 10)
            assert v.params.values["ARC_GAMMA"] == 2.5

            # An invalid one: refused by the UI (nothing sent), then by the onboard when forced
            await pilot.press("enter")
            await pilot.pause(0.2)
            await pilot.press("ctrl+a", "backspace", "minus", "3", "enter")
            await pilot.pause(0.3)
            assert isinstance(app.screen, ParamEditScreen)
            assert v.params.edits["ARC_GAMMA"].status == "confirmed" and v.params.edits["ARC_GAMMA"].value == 2.5
            await pilot.press("escape")
            ok, _ = station.set_param(1, "ARC_GAMMA", -3.0, check=False)
            assert ok
            assert await until(pilot, lambda: v.params.edits["ARC_GAMMA"].status == "failed", 10)
            assert "VALUE_OUT_OF_RANGE" in v.params.edits["ARC_GAMMA"].reason
            assert v.params.values["ARC_GAMMA"] == 2.5
            done.append(True)
            await pilot.press("q")

    asyncio.run(go())
    assert done
    # the onboard persisted the accepted value
    saved = [json.loads(p.read_text()) for p in Path(station.state_dir).glob("arc_state*.json")]
    assert saved and any(s.get("params", {}).get("ARC_GAMMA") == 2.5 for s in saved)


# ------------------------------------------------------------------ arc-demo


ESCAPE = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
PARTIAL_ESCAPE = re.compile(r"\x1b(\[[0-9;?]*)?")
PLAIN_WINDOW = 50_000  # characters of escape-stripped text searched: more than a whole 80x24 frame


def read_until(fd, pattern, timeout):
    """Read the pty until ``pattern`` (regex on the accumulated, escape-stripped text) appears.

    The escapes are stripped as the bytes arrive (an escape or a character cut by a read waits for
    the next one), so the text searched holds the whole first frame however many colour escapes it
    took: a window of the raw bytes could cut off the rows drawn first."""
    decoder = codecs.getincrementaldecoder("utf-8")("replace")
    pending, plain = "", ""
    deadline = time.monotonic() + timeout
    rx = re.compile(pattern)
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                break
            if not chunk:
                break
            text = pending + decoder.decode(chunk)
            cut = text.rfind("\x1b")
            if cut >= 0 and PARTIAL_ESCAPE.fullmatch(text, cut):   # an escape still arriving
                text, pending = text[:cut], text[cut:]
            else:
                pending = ""
            plain = (plain + ESCAPE.sub(" ", text))[-PLAIN_WINDOW:]
            if rx.search(plain):
                return plain
    return None


def test_arc_demo_tui_comes_up_and_quitting_leaves_no_child(tmp_path):
    master, slave = pty.openpty()
    os.set_inheritable(slave, True)
    env = {**os.environ, "ARC_GCS_LOG_DIR": str(tmp_path), "TERM": "xterm-256color", "COLUMNS": "80", "LINES": "24"}
    import fcntl
    import struct
    import termios

    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    demo = subprocess.Popen([sys.executable, "-m", "groundstation.demo"], stdin=slave, stdout=slave, stderr=slave,
                            env=env, start_new_session=True)
    os.close(slave)
    try:
        # every row drawn, in whatever order the frame's pieces arrive (a row may come after the
        # battery row: each label is looked for anywhere in the text read so far)
        labels = ("Jxx", "Jyy", "Jzz", "mass", r"CPU\s+\d+\.\d %", "battery")
        screen = read_until(master, r"\A" + "".join(f"(?=[\\s\\S]*{label})" for label in labels), 60)
        assert screen is not None, "the demo TUI did not show every row (estimates, mass, CPU load, battery)"
        for label in labels:
            assert re.search(label, screen)
        kids = children_of(demo.pid)
        assert len(kids) == 2  # sim and onboard
        os.write(master, b"q")
        assert demo.wait(30) == 0
        assert wait_gone(kids) == []
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
        os.close(master)


def start_headless(port, tmp_path):
    demo = subprocess.Popen([sys.executable, "-m", "groundstation.demo", "--no-tui", "--gcs-port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=open(tmp_path / "demo.log", "wb"),
                            start_new_session=True)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and len(children_of(demo.pid)) < 2:
        time.sleep(0.1)
    kids = children_of(demo.pid)
    assert len(kids) == 2
    return demo, kids


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_arc_demo_no_tui_stops_its_children(sig, tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    demo, kids = start_headless(port, tmp_path)
    try:
        time.sleep(1.0)
        demo.send_signal(sig)
        demo.wait(20)
        assert wait_gone(kids) == []
    finally:
        for k in kids:
            if alive(k):
                os.kill(k, signal.SIGKILL)


def test_watch_json_against_arc_demo_no_tui(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    demo, kids = start_headless(port, tmp_path)
    try:
        proc = subprocess.run([sys.executable, "-m", "groundstation.cli", f"udpin:0.0.0.0:{port}", "--no-tlog",
                               "watch", "--json", "--duration", "10"], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
        lines = [json.loads(line) for line in proc.stdout.splitlines()]
        assert len(lines) >= 9
        for key in ("inertia_estimate", "mass_estimate", "cpu_load_pct", "battery_voltage_v", "armed", "link"):
            assert all(key in line for line in lines)
        assert all({"packet_loss_pct", "msgs_per_s"} <= set(line["link"]) for line in lines)
        last = lines[-1]
        assert len(last["inertia_estimate"]) == 3 and last["cpu_load_pct"] is not None
        assert last["link"]["msgs_per_s"] > 10
    finally:
        demo.send_signal(signal.SIGTERM)
        demo.wait(20)
        assert wait_gone(kids) == []
