"""The onboard's GCS link over real UDP, with the sim and the onboard as processes: telemetry,
the parameter protocol and the commands of issue 2, as a ground station uses them."""

import pytest

from protocol.commands import send_command
from protocol.dialect import mavlink
from protocol.param_client import ParamClient, ParamError
from harness.scenarios.run import LiveRun

pytestmark = pytest.mark.slow
TARGET = (1, 1)


@pytest.fixture(scope="module")
def live():
    with LiveRun("hummingbird") as run:
        assert run.wait_for(lambda m: m.get_type() == "HEARTBEAT", timeout=30), "no heartbeat from the onboard"
        yield run


def test_telemetry_carries_heartbeat_sys_status_and_the_estimate_mirror(live):
    hb = live.wait_for(lambda m: m.get_type() == "HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    status = live.wait_for(lambda m: m.get_type() == "SYS_STATUS" and m.load > 0)  # after the first second
    assert status is not None and status.load < 1000         # loop utilisation, 0.1 % units
    assert 9000 < status.voltage_battery < 13000             # mV, a 3S pack
    names = set()
    live.wait_for(lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and names.add(m.name) is None
                  and {"ARC_JXX", "ARC_JYY", "ARC_JZZ"} <= names)
    assert {"ARC_JXX", "ARC_JYY", "ARC_JZZ"} <= names
    assert live.wait_for(lambda m: m.get_type() == "ARC_INERTIA") is not None


def test_parameters_fetch_set_and_refuse(live):
    client = ParamClient(live.gcs.mav.send, *TARGET)
    values = client.fetch_all(live.gcs, timeout=20)
    assert {"ARC_K", "ARC_GAMMA", "ARC_CTRL", "ARC_THR_MIN"} <= set(values)
    assert client.set(live.gcs, "ARC_GAMMA", 2.5) == pytest.approx(2.5)
    assert client.get(live.gcs, "ARC_GAMMA") == pytest.approx(2.5)
    with pytest.raises(ParamError):
        client.set(live.gcs, "ARC_GAMMA", -1.0)              # out of range
    with pytest.raises(ParamError):
        client.set(live.gcs, "ARC_NOPE", 1.0)                # unknown
    assert client.get(live.gcs, "ARC_GAMMA") == pytest.approx(2.5)   # unchanged by the refusals
    assert client.set(live.gcs, "ARC_GAMMA", 1.0) == pytest.approx(1.0)


def test_commands_arm_take_off_calibrate_and_land(live):
    takeoff = (0, 0, 0, 0, 0, 0, 1.5)
    ack = send_command(live.gcs, TARGET, mavlink.MAV_CMD_NAV_TAKEOFF, takeoff)
    assert ack.result == mavlink.MAV_RESULT_DENIED            # disarmed
    assert send_command(live.gcs, TARGET, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)).result == mavlink.MAV_RESULT_ACCEPTED
    assert send_command(live.gcs, TARGET, mavlink.MAV_CMD_NAV_TAKEOFF, takeoff).result == mavlink.MAV_RESULT_ACCEPTED
    hover = live.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 3, timeout=60)
    assert hover is not None, "never reached hover"
    progress = []
    ack = send_command(live.gcs, TARGET, mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, (1,), progress=progress.append,
                       progress_timeout=10)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.progress == 100
    assert progress and progress == sorted(progress)
    inertia = live.wait_for(lambda m: m.get_type() == "ARC_INERTIA")
    for est, true in zip(inertia.inertia, (5.6e-3, 5.6e-3, 8.9e-3)):
        assert est == pytest.approx(true, rel=0.05)
    assert send_command(live.gcs, TARGET, mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_ACCEPTED
    assert live.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 1, timeout=60) is not None
    assert send_command(live.gcs, TARGET, 31999).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_real_time_flight_learns_the_inertia_as_lockstep_does():
    # GIVEN the simulator paced to the wall clock (the demo), not lockstep
    with LiveRun("hummingbird", auto=True, realtime=True) as run:
        calibrated = run.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "calibration done" in m.text,
                                  timeout=60)
        inertia = run.wait_for(lambda m: m.get_type() == "ARC_INERTIA", timeout=5)
        loop = run.wait_for(lambda m: m.get_type() == "ARC_RATE_LOOP", timeout=5)
    # THEN the calibration finishes and the estimate is as good as in lockstep
    assert calibrated is not None
    for est, true in zip(inertia.inertia, (5.6e-3, 5.6e-3, 8.9e-3)):
        assert est == pytest.approx(true, rel=0.05)
    assert max(abs(m - r) for m, r in zip(loop.rate_meas, loop.rate_ref)) < 0.2
