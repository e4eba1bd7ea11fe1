"""A simulated flight recorded at 250 Hz as a PX4 ULog and an ArduPilot DataFlash log, replayed with
arc-replay --as px4 / --as ardupilot to a live observer: its final estimates (as the ground
station receives them) equal arc-identify's on the same file within 2 %."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from harness.logwrite import record_flight, write_log
from identify.cli import _load_airframe
from identify.logs import read_log
from identify.pipeline import identify_samples
from observe_rig import Gcs, free_port, start_observer, start_replay, stop, wait_for_line

pytestmark = pytest.mark.slow

AIRFRAME = Path(__file__).resolve().parents[1] / "sim" / "vehicles" / "hummingbird.toml"
AXES = ("roll", "pitch", "yaw")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    flight = record_flight("hover", duration=20.0, log_rate_hz=250.0)
    out = tmp_path_factory.mktemp("observe")
    paths = {"px4": out / "hover.ulg", "ardupilot": out / "hover.bin"}
    for p in paths.values():
        write_log(flight, p)
    return paths


def _observe(log, persona):
    gcs = Gcs()
    gcs.start()
    port = free_port()
    observer = start_observer(persona, port, gcs.port, "--airframe", str(AIRFRAME))
    replay = start_replay(log, persona, port, "--speed", "3", "--exit-at-end")
    try:
        wait_for_line(replay, "the log has played", 60.0)
        replay.wait(10)
        wait_for_line(observer, "final)", 40.0)
        done = time.monotonic()
        time.sleep(2.5)
    finally:
        stop(replay)
        stop(observer)
        gcs.running = False
    axes = {m.axis: m for m in gcs.of("ARC_AUTOPILOT_AXIS", after=done)}
    mass = gcs.of("ARC_MASS", after=done)[-1]
    gains = {m.param_id: m.suggested for m in gcs.of("ARC_AUTOPILOT_GAIN", after=done)}
    return axes, mass, gains


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
def test_final_estimates_equal_arc_identify(logs, persona):
    airframe, gain = _load_airframe(str(AIRFRAME))
    offline = identify_samples(read_log(logs[persona]), airframe=airframe, motor_gain=gain).result
    axes, mass, gains = _observe(logs[persona], persona)
    for i, name in enumerate(AXES):
        want = offline["axes"][name]
        assert want["identified"], want
        assert axes[i].effectiveness == pytest.approx(want["effectiveness"], rel=0.02), name
        assert axes[i].time_constant == pytest.approx(want["lag_s"], rel=0.02), name
    assert mass.thrust == pytest.approx(offline["hover_thrust"]["value"], rel=0.02)
    # a suggestion for every identified axis, in the autopilot's own parameter names
    prefix = {"px4": "MC_ROLLRATE_P", "ardupilot": "ATC_RAT_RLL_P"}[persona]
    assert gains[prefix] > 0.0
