"""Interoperability with the standard tools: MAVProxy (the terminal GCS, from PyPI) flies with the
onboard process, and pymavlink's mavlogdump reads the onboard's tlogs with our dialect.

MAVProxy is driven through its stdin (one command a line, as a user types them) and read from its
stdout by a thread; every wait is bounded, and the process is killed if it does not exit."""
import importlib
import json
import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from harness.rigs import OnboardRig
from onboard.node.persistence import STATE_FILE
from protocol.dialect.install import install, installed
from protocol.dialect.regenerate import COMMITTED

importlib.import_module("MAVProxy")  # a dependency of the test extra: fail, never skip
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


class MAVProxy:
    def __init__(self, master: str, home: Path, *args: str) -> None:
        env = dict(os.environ, HOME=str(home), PYTHONUNBUFFERED="1")  # no user config, no saved state
        self.proc = subprocess.Popen([sys.executable, str(MAVPROXY), f"--master={master}", "--no-state", "--nowait",
                                      *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, env=env, cwd=str(home))
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def cmd(self, text: str) -> None:
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float) -> re.Match:
        """The first output line (from now) matching ``pattern``; fails after ``timeout`` s."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(line)
            match = regex.search(line)
            if match:
                return match
        raise AssertionError(f"MAVProxy never printed /{pattern}/ within {timeout} s; last lines:\n"
                             + "\n".join(self.seen[-30:]))

    def close(self) -> None:
        try:
            self.proc.stdin.close()  # EOF: MAVProxy stops
        except OSError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.mark.slow
def test_mavproxy_fetches_parameters_sets_arc_gamma_and_receives_the_named_value_mirror(tmp_path):
    # GIVEN the onboard flying the simulated vehicle in real time, its GCS link UDP to MAVProxy's port
    rig = OnboardRig(tmp_path, "--realtime", "--auto", "--tlog", str(tmp_path / "flight.tlog"), gcs="udp")
    port = rig.gcs.port.getsockname()[1]
    rig.gcs.close()  # MAVProxy listens there instead
    rig.gcs = None
    mp = MAVProxy(f"udpin:127.0.0.1:{port}", tmp_path)
    try:
        mp.expect(r"Detected vehicle 1:1", 30)
        # WHEN it fetches the parameters (it tries MAVFTP first: the onboard NAKs, it falls back)
        mp.cmd("param fetch")
        count = mp.expect(r"Received (\d+) parameters", 30)
        from protocol.params import PARAMS
        assert int(count.group(1)) == len(PARAMS)
        # AND sets ARC_GAMMA, then reads it back from the vehicle
        mp.cmd("param set ARC_GAMMA 2.5")
        time.sleep(1.0)
        mp.cmd("param fetch ARC_GAMMA")
        value = mp.expect(r"ARC_GAMMA = ([0-9.]+)", 15)
        assert float(value.group(1)) == 2.5
        # AND it has the NAMED_VALUE_FLOAT mirror of the estimates (no ARC dialect needed for these)
        mp.cmd("status NAMED_VALUE_FLOAT")
        mirror = mp.expect(r"NAMED_VALUE_FLOAT \{.*name : (ARC_\w+), value : ([-0-9.e]+)", 10)
        assert mirror.group(1) in ("ARC_JXX", "ARC_JYY", "ARC_JZZ", "ARC_MASS")
    finally:
        mp.close()
        rig.close()
    # THEN the onboard really holds (and saved) the new gain
    saved = json.loads((rig.state_dir / STATE_FILE).read_text())
    assert saved["params"]["ARC_GAMMA"] == 2.5
    # AND mavlogdump (pymavlink's, unchanged) reads the onboard's tlog with our dialect
    out = subprocess.run([sys.executable, "-m", "protocol.logdump", "--format", "json",
                          "--types", "ARC_INERTIA,PARAM_VALUE,NAMED_VALUE_FLOAT", str(tmp_path / "flight.tlog")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    kinds = {r["meta"]["type"] for r in rows}
    assert {"ARC_INERTIA", "PARAM_VALUE", "NAMED_VALUE_FLOAT"} <= kinds
    inertia = [r["data"] for r in rows if r["meta"]["type"] == "ARC_INERTIA"]
    assert all(len(r["inertia"]) == 3 for r in inertia)
    assert any(r["data"]["param_id"] == "ARC_GAMMA" and r["data"]["param_value"] == 2.5
               for r in rows if r["meta"]["type"] == "PARAM_VALUE")


def test_dialect_install_puts_the_committed_module_where_pymavlink_looks(tmp_path):
    assert not installed(tmp_path)
    dest = install(tmp_path)
    assert dest.read_bytes() == COMMITTED.read_bytes() and (tmp_path / "arc.xml").exists()
    assert installed(tmp_path)
