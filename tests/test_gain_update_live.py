"""The issue's live recipe with real processes (slow): the simulator, ``onboard --auto`` and a
ground station over loopback; ARC_GAMMA 1.75 sent 4, 5 or 6 s into the flight (during the roll
excitation, where the plain law of eq. 5.20 tripped the monitor and ended on a zero estimate).
The estimate ends within 2 % on every axis, the monitor never trips, and the vehicle reports
"converged" for an axis only once its estimate is within its band."""
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.session import GroundStation

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = ROOT / "sim" / "vehicles" / "hummingbird.toml"
TRUTH_J = (5.6e-3, 5.6e-3, 8.9e-3)


def _free_tcp_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("at", [4.0, 5.0, 6.0])
def test_gamma_175_sent_during_the_calibration_learns_within_2_percent(at, tmp_path):
    station = GroundStation("udpin:127.0.0.1:0", tlog=tmp_path / "live.tlog")
    gcs_port = station.conn.port.getsockname()[1]
    port = _free_tcp_port()
    sim = subprocess.Popen([sys.executable, "-m", "sim.cli", "--vehicle", str(VEHICLE), "--link",
                            f"tcpin:127.0.0.1:{port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    onboard = subprocess.Popen(
        [sys.executable, "-m", "onboard.node.cli", "--vehicle-link", f"tcp:127.0.0.1:{port}", "--gcs",
         f"udpout:127.0.0.1:{gcs_port}", "--airframe", str(VEHICLE), "--state-dir", str(tmp_path / "state"),
         "--auto"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        station.start()
        v = station.wait_vehicle(1, timeout=30.0)
        assert v is not None
        assert station.wait(lambda: v.t_vehicle >= at, timeout=120.0)
        ok, reason = station.set_param(1, "ARC_GAMMA", 1.75)
        assert ok, reason
        early_converged = []

        def done():
            j = v.inertia_estimate()
            if j is not None:
                for k in range(3):  # converged is never said of an estimate 5 % off (e.g. a zero one)
                    if v.converged_mask >> k & 1 and abs(j[k] - TRUTH_J[k]) > 0.05 * TRUTH_J[k]:
                        early_converged.append((v.t_vehicle, k, j[k]))
            return v.t_vehicle >= 40.0
        assert station.wait(done, timeout=300.0)
        j = v.inertia_estimate()
        print(f"ARC_GAMMA 1.75 at {at:.0f} s: J error", [round(100.0 * (a / t - 1.0), 2) for a, t in zip(j, TRUTH_J)], "%")
        texts = [m.text for m in v.messages]
        assert not any("drift" in t or "bursting" in t for t in texts), texts
        for k in range(3):
            assert j[k] == pytest.approx(TRUTH_J[k], rel=0.02), (k, j)
        assert v.converged_mask == 7
        assert not early_converged, early_converged[:5]
    finally:
        station.stop()
        for p in (onboard, sim):
            p.terminate()
        for p in (onboard, sim):
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
