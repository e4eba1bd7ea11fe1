"""The observer's CPU share beside a 250 Hz autopilot stream.

A simulated hover recorded at 250 Hz (harness.logwrite) is played by arc-replay --as px4 in real
time to arc-onboard --observe over loopback UDP; the observer's CPU time (its process and its
identification worker) over the time the stream plays, as a percentage of one core.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _cpu_s(proc) -> tuple[float, float]:
    """(the receive process's CPU s, its identification worker's)."""
    import psutil

    own = proc.cpu_times()
    worker = 0.0
    for p in proc.children(recursive=True):
        try:
            t = p.cpu_times()
            worker += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return own.user + own.system, worker


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure_observer_cpu(seconds: float = 30.0) -> dict:
    """{"observer_cpu_pct": ..., "observe_detail": {...}} for a ``seconds``-long 250 Hz replay."""
    import psutil

    from harness.logwrite import record_log

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "hover.ulg"
        record_log("hover", log, 250.0, duration=seconds)
        port = _free_port()
        observer = subprocess.Popen(
            [sys.executable, "-m", "observe.entry", "--observe", "px4", "--vehicle-link", f"udpin:127.0.0.1:{port}",
             "--gcs", f"udpout:127.0.0.1:{_free_port()}", "--airframe", str(ROOT / "sim/vehicles/hummingbird.toml")],
            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        replay = subprocess.Popen(
            [sys.executable, "-m", "observe.replay_cli", str(log), "--as", "px4", "--to", f"udpout:127.0.0.1:{port}",
             "--exit-at-end"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            proc = psutil.Process(observer.pid)
            started = None
            for line in replay.stdout:          # the stream starts 0.5 s after the first interval request
                if "interval of message" in line and started is None:
                    time.sleep(1.0)
                    started = (time.monotonic(), _cpu_s(proc))
                if "the log has played" in line:
                    break
            ended = (time.monotonic(), _cpu_s(proc))
        finally:
            for p in (replay, observer):
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
    if started is None:
        return {"observer_cpu_pct": None, "observe_detail": {"note": "the replay never started"}}
    wall = ended[0] - started[0]
    own, worker = ended[1][0] - started[1][0], ended[1][1] - started[1][1]
    return {"observer_cpu_pct": round(100.0 * (own + worker) / wall, 1),
            "observe_detail": {"stream_hz": 250.0, "wall_s": round(wall, 2),
                               "receive_pct": round(100.0 * own / wall, 1),
                               "identification_pct": round(100.0 * worker / wall, 1),
                               "load_average": round(os.getloadavg()[0], 2)}}
