"""Drawn fleet vehicles flown 20 s in the simulator and recorded at 250 Hz, replayed with arc-replay
--as px4 / --as ardupilot to a live observer: its final estimates (as the ground station receives
them) equal arc-identify's on the same file within 2 %.

* a hexacopter with ESC telemetry (fleet seed 2, vehicle 4): its ULog as PX4 (rotor speeds in
  ESC_STATUS, two per sample time: rotors 1-4 and 5-6) and as ArduPilot (ESC_TELEMETRY_1_TO_4 and
  5_TO_8), and its DataFlash log as ArduPilot. The observer has the motor outputs, not the torque
  command, and ARC's onboard divides each motor's gain out of its outputs: the torque they make is
  found with each motor's gain from its ESC speeds (with the vehicle file's common gain roll is 3 %
  off);
* an octocopter without ESC telemetry (seed 0, vehicle 7): its DataFlash log as ArduPilot.

The DataFlash logs carry ArduCopter's land detector events (EV NOT_LANDED / LAND_COMPLETE): both
arc-identify and the replayed EXTENDED_SYS_STATE leave out the spool-up on the ground, where the
onboard is still learning the motor gains and its logged command is not what its outputs give.
"""

from __future__ import annotations

import json
import math
import time

import pytest

from harness.fleet.draw import draw_vehicle
from harness.logwrite import record_flight, write_log
from identify.cli import _load_airframe
from identify.logs import read_log
from identify.pipeline import identify_samples
from observe_rig import Gcs, free_port, start_observer, start_replay, stop, wait_for_line

pytestmark = pytest.mark.slow

AXES = ("roll", "pitch", "yaw")
VEHICLES = {"octo": (0, 7), "hexa-esc": (2, 4)}         # (fleet seed, index)
CASES = [("hexa-esc", ".ulg", "px4"), ("hexa-esc", ".ulg", "ardupilot"), ("hexa-esc", ".bin", "ardupilot"),
         ("octo", ".bin", "ardupilot")]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """vehicle -> (vehicle file, {suffix: log}), each vehicle flown once, when a case first needs it."""
    out, cache = tmp_path_factory.mktemp("observe"), {}

    def get(name):
        if name not in cache:
            seed, index = VEHICLES[name]
            drawn = draw_vehicle(seed, index)
            vehicle = out / f"{name}.toml"
            vehicle.write_text(drawn.text)
            flight = record_flight("hover", vehicle=str(vehicle), duration=20.0, log_rate_hz=250.0)
            logs = {suffix: out / f"{name}{suffix}" for suffix in (".ulg", ".bin")}
            for path in logs.values():
                write_log(flight, path)
            cache[name] = (vehicle, logs, drawn.draw)
        return cache[name]
    return get


def _observe(log, persona, vehicle, result, meanwhile):
    """The ground station's final report of an observer the log is replayed to; ``meanwhile()`` runs
    (and its value is returned) while the log plays."""
    gcs = Gcs()
    gcs.start()
    port = free_port()
    observer = start_observer(persona, port, gcs.port, "--airframe", str(vehicle), "--result", str(result))
    replay = start_replay(log, persona, port, "--speed", "4", "--exit-at-end")
    try:
        offline = meanwhile()
        wait_for_line(replay, "the log has played", 90.0)
        replay.wait(30)                         # the link goes quiet: the observer's last identification
        wait_for_line(observer, "final)", 60.0)
        done = time.monotonic()
        deadline = done + 3.0                   # the next telemetry (once a second) carries the final
        while time.monotonic() < deadline and not gcs.of("ARC_MASS", after=done):
            time.sleep(0.1)
        time.sleep(0.2)
    finally:
        stop(replay)
        stop(observer)
        gcs.running = False
    axes = {m.axis: m for m in gcs.of("ARC_AUTOPILOT_AXIS", after=done)}
    mass = gcs.of("ARC_MASS", after=done)[-1]
    gains = {m.param_id: m.suggested for m in gcs.of("ARC_AUTOPILOT_GAIN", after=done)}
    return offline, axes, mass, gains


@pytest.mark.parametrize("vehicle_name, suffix, persona", CASES)
def test_final_estimates_equal_arc_identify(recorded, tmp_path, vehicle_name, suffix, persona):
    vehicle, logs, draw = recorded(vehicle_name)
    airframe, gain = _load_airframe(str(vehicle))
    offline, axes, mass, gains = _observe(
        logs[suffix], persona, vehicle, tmp_path / "result.json",
        lambda: identify_samples(read_log(logs[suffix]), airframe=airframe, motor_gain=gain).result)
    print(f"\n{vehicle_name} {suffix} as {persona}, observer / arc-identify: " + ", ".join(
        f"{n} {axes[i].effectiveness:.4g} / {offline['axes'][n]['effectiveness']:.4g} "
        f"lag {axes[i].time_constant * 1e3:.1f} / {(offline['axes'][n]['lag_s'] or math.nan) * 1e3:.1f} ms"
        for i, n in enumerate(AXES)) + f", hover {mass.thrust:.4f} / {offline['hover_thrust']['value']:.4f}")
    for i, name in enumerate(AXES):
        want = offline["axes"][name]
        assert want["identified"] and want["lag_identified"], want      # a comparison that means something
        assert axes[i].effectiveness == pytest.approx(want["effectiveness"], rel=0.02), name
        assert axes[i].time_constant == pytest.approx(want["lag_s"], rel=0.02), name
    assert mass.thrust == pytest.approx(offline["hover_thrust"]["value"], rel=0.02)
    # a suggestion for every identified axis, in the autopilot's own parameter names
    prefix = {"px4": "MC_ROLLRATE_P", "ardupilot": "ATC_RAT_RLL_P"}[persona]
    assert gains[prefix] > 0.0
    # with ESC telemetry the observer had every rotor's speed, and used it
    live = json.loads((tmp_path / "result.json").read_text())
    if draw["esc"]:
        kinds = ("ESC_STATUS",) if persona == "px4" else ("ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8")
        assert all(live["received"].get(k, 0) > 0 for k in kinds), live["received"]
        assert any("motor gains from the ESC speeds" in n for n in live["result"]["log"]["notes"])
    else:
        assert not any(k.startswith("ESC") for k in live["received"])
