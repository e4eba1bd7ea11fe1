"""The autopilot reboots under a live observer: one arc-replay process killed mid-log and a new one
started on the same port (its boot clock starts again at 1 s). The observer says so, reads the
parameters and asks for the streams again, and its next estimates hold only the new boot's samples."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from observe_rig import Gcs, free_port, start_observer, start_replay, stop, wait_for_line

pytestmark = pytest.mark.slow

LOG = Path(__file__).resolve().parent / "data" / "px4_logs" / "sample_px4_events.ulg"
SPEED = 4.0
LOG_RATE_HZ = 50.0                      # the sample log's rate-controller rate, the samples' time base


def _samples(line: str) -> int:
    return int(re.search(r"estimates \((\d+) samples", line).group(1))


def test_a_rebooted_autopilot_is_learnt_afresh():
    gcs = Gcs()
    gcs.start()
    port = free_port()
    observer = start_observer("px4", port, gcs.port)
    first = start_replay(LOG, "px4", port, "--speed", str(SPEED))
    second = None
    try:
        wait_for_line(first, "interval of message 32", 30.0)
        before = wait_for_line(observer, "arc-observe: estimates (", 30.0)[-1]
        while _samples(before) < 4 * LOG_RATE_HZ:           # some seconds of the first boot
            before = wait_for_line(observer, "arc-observe: estimates (", 30.0)[-1]
        first.kill()
        second = start_replay(LOG, "px4", port, "--speed", str(SPEED))
        restarted = time.monotonic()
        told = wait_for_line(observer, "autopilot rebooted", 30.0)
        asked = wait_for_line(second, "interval of message 32", 30.0)
        after = wait_for_line(observer, "arc-observe: estimates (", 30.0)
        elapsed = time.monotonic() - restarted
    finally:
        if second is not None:
            stop(second)
        stop(first)
        observer_out = stop(observer)
        gcs.running = False
    lines = "".join(after) + observer_out         # after the reboot was told
    assert "estimates started fresh" in told[-1] and "clock went from" in told[-1], told[-1]
    texts = gcs.texts()
    assert any(t.startswith("autopilot rebooted") for t in texts), texts
    # until the new boot is identified, the ground station's axis rows say so: nothing of the old to apply
    void = [m for m in gcs.of("ARC_AUTOPILOT_AXIS") if "rebooted" in m.reason]
    assert void and all(m.flags == 0 and m.effectiveness != m.effectiveness for m in void)
    # the new boot was asked again: its parameters (told once per boot) and its streams
    assert len(re.findall(r"rate-controller and output-mapping parameters|parameters not read", lines)) >= 1
    assert any("interval of message" in line for line in asked)
    # the estimates after the reboot hold no more than the new boot could have sent
    fresh = _samples(after[-1])
    assert fresh <= SPEED * LOG_RATE_HZ * elapsed + LOG_RATE_HZ, (fresh, elapsed)
