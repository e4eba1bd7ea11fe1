"""Link failsafes of the onboard process, as a process: vehicle link silent in real-time mode, GCS heartbeat lost.

The vehicle side is either arc-sim in real time or a scripted PX4-protocol peer (``VehicleDriver``),
which can go silent while keeping its TCP connection, as a hung simulator or a stalled radio does.
"""
import math

import pytest

from onboard.airframe import load_airframe
from harness.rigs import HUMMINGBIRD, OnboardRig, VehicleDriver, start_onboard, stop
from onboard.core import OnboardCore
from onboard.modes.failsafe import GcsLinkMonitor, VehicleLinkFailsafe, hover_controls
from onboard.modes.flight_modes import MODE_NUMBER
from protocol.dialect import mavlink
from protocol.links import open_link
from protocol.params import defaults

LAND_AFTER_S = 1.0


def test_failsafe_state_machine_holds_then_lands_then_resumes():
    fs = VehicleLinkFailsafe(land_after_s=2.0)
    assert fs.update(10.0) is None and not fs.active        # never had a sample: nothing to hold
    fs.on_sample(10.0)
    assert fs.update(10.05) is None                         # 50 ms: still normal
    assert fs.update(10.125) == "hold" and fs.thrust_fraction(10.5) == 1.0
    assert fs.send_due(10.125) and not fs.send_due(10.13) and fs.send_due(10.136)
    assert fs.update(12.0) is None and fs.update(12.125) == "land"
    fractions = [fs.thrust_fraction(12.125 + k) for k in range(10)]
    assert fractions[0] == 1.0 and all(b < a for a, b in zip(fractions, fractions[1:7])) and fractions[-1] == 0.0
    assert fs.on_sample(13.0) == "regained" and not fs.active


def test_gcs_monitor_lost_after_five_seconds_and_regained():
    mon = GcsLinkMonitor()
    assert mon.update(100.0) is None                        # no GCS ever: nothing lost
    assert mon.heartbeat(100.0) == "first"
    assert mon.update(104.9) is None and mon.update(105.0) == "lost" and mon.update(106.0) is None
    assert mon.heartbeat(107.0) == "regained" and not mon.lost


def test_hover_controls_hold_the_vehicle_with_zero_torque():
    core = OnboardCore(load_airframe(HUMMINGBIRD), dict(defaults()))
    controls = hover_controls(core)
    speeds = [c * core.airframe.max_speed for c in controls[:core.n_rotors]]
    L, M, N, T = core.allocator.wrench(speeds)
    assert T == pytest.approx(core.mass_for_control() * 9.80665, rel=1e-6)
    assert max(abs(L), abs(M), abs(N)) < 1e-9
    assert hover_controls(core, 0.0)[:4] == [0.0] * 4


@pytest.fixture
def silent_vehicle(tmp_path):
    """An onboard process in real-time mode flying a scripted vehicle that will go silent."""
    driver = VehicleDriver(rate_hz=250.0)
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)
    onboard = start_onboard(f"tcp:127.0.0.1:{driver.port}", f"udpout:127.0.0.1:{gcs.port.getsockname()[1]}",
                            "--realtime", "--auto", "--param", f"ARC_FS_LAND_S={LAND_AFTER_S}",
                            "--state-dir", str(tmp_path / "state"), workdir=tmp_path)
    driver.accept()
    yield driver, gcs, onboard
    driver.close()
    stop(onboard)
    gcs.close()


def _texts(gcs):
    out = []
    while (m := gcs.recv_match(blocking=False)) is not None:
        if m.get_type() == "STATUSTEXT":
            out.append(m.text)
        elif m.get_type() == "HEARTBEAT":
            out.append(("HEARTBEAT", m.custom_mode, bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)))
    return out


def test_silent_vehicle_link_holds_level_hover_thrust_then_lands_then_resumes(silent_vehicle):
    driver, gcs, onboard = silent_vehicle
    # GIVEN a vehicle armed and taking off (--auto arms at 0.5 s), samples at 250 Hz in real time
    answered = driver.run_realtime(1.5)
    assert answered and all(flags == 1 for *_, flags in answered)          # lockstep answers
    last_t_us = driver.t_us - driver.dt_us
    # WHEN the vehicle link goes silent (the connection stays up)
    blind = driver.actuators(2.2)
    # THEN the onboard keeps commanding, on its own clock, without the lockstep flag ...
    assert len(blind) > 50
    t_us = [t for _, t, *_ in blind]
    assert all(b > a for a, b in zip(t_us, t_us[1:]))
    assert t_us[0] - last_t_us >= 100_000                                 # after 100 ms of silence
    assert all(flags == 0 and mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for *_, mode, flags in blind)
    # ... a level hover at the mass estimate's thrust first (what a fresh core computes: nothing learnt) ...
    core = OnboardCore(load_airframe(HUMMINGBIRD), dict(defaults(), ARC_FS_LAND_S=LAND_AFTER_S))
    hover = hover_controls(core)[:4]
    since = [(t - t_us[0]) * 1e-6 for t in t_us]
    holding = [c[:4] for s, (_, _, c, *_) in zip(since, blind) if s < LAND_AFTER_S - 0.05]
    assert holding and all(list(c) == pytest.approx(hover, rel=1e-5) for c in holding)
    # ... then a landing: thrust ramps down, never up
    landing = [sum(x * x for x in c[:4]) for s, (_, _, c, *_) in zip(since, blind) if s > LAND_AFTER_S + 0.05]
    assert len(landing) > 20
    assert landing[-1] < 0.95 * sum(x * x for x in hover)
    assert all(b <= a + 1e-12 for a, b in zip(landing, landing[1:]))
    texts = _texts(gcs)
    assert any(isinstance(t, str) and "vehicle link silent" in t for t in texts)
    assert any(isinstance(t, str) and "landing" in t for t in texts)
    assert ("HEARTBEAT", MODE_NUMBER["LANDING"], True) in texts  # the GCS still hears the vehicle, landing
    # WHEN the samples come back, THEN it answers them again and finishes the landing closed-loop
    resumed = driver.run_realtime(0.5)
    assert resumed and resumed[-1][-1] == 1
    texts = _texts(gcs) + [m.text for m in iter(lambda: gcs.recv_match(type="STATUSTEXT", blocking=True,
                                                                       timeout=1.0), None)]
    assert any(isinstance(t, str) and "vehicle link back" in t for t in texts)
    assert onboard.poll() is None


def test_lockstep_link_silence_is_a_pause_not_a_failsafe(tmp_path):
    driver = VehicleDriver()
    onboard = start_onboard(f"tcp:127.0.0.1:{driver.port}", None, "--auto", workdir=tmp_path)
    try:
        driver.accept()
        for _ in range(700):  # armed at 0.5 s
            driver.step()
        assert driver.actuators(0.5) == []  # without --realtime nothing is sent between samples
        driver.step()
    finally:
        driver.close()
        stop(onboard)


@pytest.mark.slow
def test_gcs_heartbeat_lost_keeps_flying_and_says_so_then_resumes(tmp_path):
    with OnboardRig(tmp_path, "--realtime", "--auto") as rig:
        # GIVEN a GCS that has been heard and a vehicle in flight
        assert rig.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_NUMBER["HOVER"], 30)
        # WHEN the GCS goes quiet
        assert rig.wait_text("GCS heartbeat lost", 9, heartbeat=False)
        # THEN the vehicle keeps flying what it flew, and its monitor says the GCS is lost
        monitor = rig.wait(lambda m: m.get_type() == "ARC_MONITOR" and m.flags & mavlink.ARC_MONITOR_FLAG_GCS_LOST,
                           3, heartbeat=False)
        assert monitor is not None
        hb = rig.wait_type("HEARTBEAT", 3, heartbeat=False)
        assert hb.custom_mode in (MODE_NUMBER["HOVER"], MODE_NUMBER["TAKEOFF"])
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        att = rig.wait_type("ATTITUDE", 3, heartbeat=False)
        assert abs(att.roll) < 1.2 and abs(att.pitch) < 1.2  # flying (the calibration manoeuvre tilts it), upright
        # WHEN it comes back, THEN the vehicle says so and the flag clears
        assert rig.wait_text("GCS heartbeat back", 5)
        assert rig.wait(lambda m: m.get_type() == "ARC_MONITOR" and not m.flags & mavlink.ARC_MONITOR_FLAG_GCS_LOST,
                        5) is not None
        assert not math.isnan(att.yaw)
