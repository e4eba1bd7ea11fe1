"""The onboard control cycle against the simulated vehicle, in one process (tests/inproc.py)."""

import pytest

from onboard.modes import flight_modes as flight
from protocol.dialect import mavlink
from tests.inproc import Flight

HUMMINGBIRD_J = (5.6e-3, 5.6e-3, 8.9e-3)
HUMMINGBIRD_KN = 8.3929e-6


@pytest.fixture(scope="module")
def hover_flight():
    f = Flight("hummingbird")
    f.run(28.0)
    return f


def test_auto_flight_takes_off_calibrates_and_learns_inertia_and_mass(hover_flight):
    core = hover_flight.core
    assert core.supervisor.mode == flight.HOVER
    assert core.supervisor.calibrations_done == 1
    assert hover_flight.altitude == pytest.approx(1.5, abs=0.05)
    for est, true in zip(core.mrac.estimate, HUMMINGBIRD_J):
        assert est == pytest.approx(true, rel=0.02)
    assert core.mass.mass == pytest.approx(0.298, rel=0.01)
    # the motor-gain estimator found the motors' 0.9 (thesis sec. 3.4)
    assert all(g == pytest.approx(0.9, abs=0.01) for g in core.motor_gain.gains)


def test_kn_calibration_in_hover_finds_the_thrust_constant(hover_flight):
    result, _, _ = hover_flight.command(mavlink.MAV_CMD_ARC_KN_CALIBRATE, 0.298, 3.0, 1.0)
    assert result == mavlink.MAV_RESULT_ACCEPTED
    hover_flight.run(3.5)
    core = hover_flight.core
    assert core.kn_calibration is None
    assert core.kn_estimate == pytest.approx(HUMMINGBIRD_KN, rel=0.02)   # eq. 6.13
    assert core.params["ARC_KN"] == pytest.approx(core.kn_estimate)      # stored as a parameter
    assert any("kn =" in text for _, text in core.outbox)


def test_kn_calibration_is_refused_on_the_ground_and_with_a_bad_mass():
    f = Flight("hummingbird", auto=False)
    f.run(0.1)
    assert f.command(mavlink.MAV_CMD_ARC_KN_CALIBRATE, 0.3)[0] == mavlink.MAV_RESULT_DENIED
    assert f.command(mavlink.MAV_CMD_ARC_KN_CALIBRATE, float("nan"))[0] == mavlink.MAV_RESULT_DENIED


def test_wrong_kn_in_the_mass_estimator_is_flagged_and_the_vehicle_keeps_flying():
    # GIVEN thesis sec. 6.3 case II: the estimator's kn six orders of magnitude too small
    f = Flight("hummingbird", params={"MASS_KN": HUMMINGBIRD_KN * 1e-6, "MASS_MODE": 1})
    altitudes = []
    for _ in range(20):
        f.run(1.0)
        altitudes.append(f.altitude)
    core = f.core
    # THEN the estimate is implausible, flagged, and the feed-forward runs on a plausible fallback
    assert not core.mass_plausible
    assert any("implausible" in text for _, text in core.outbox)
    assert core.mass_for_control() == pytest.approx(0.298, rel=0.2)
    assert max(abs(a - 1.5) for a in altitudes[6:]) < 0.3
    assert core.supervisor.mode == flight.HOVER


def test_commands_in_the_wrong_state_are_refused_with_a_reason():
    f = Flight("hummingbird", auto=False)
    f.run(0.05)
    result, _, reason = f.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5)
    assert result == mavlink.MAV_RESULT_DENIED and "disarmed" in reason
    assert f.command(mavlink.MAV_CMD_NAV_LAND)[0] == mavlink.MAV_RESULT_DENIED
    assert f.command(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, 1)[0] == mavlink.MAV_RESULT_DENIED
    assert f.command(mavlink.MAV_CMD_ARC_SET_CONTROLLER, 5)[0] == mavlink.MAV_RESULT_DENIED
    # armed and flying, a disarm is refused
    assert f.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == mavlink.MAV_RESULT_ACCEPTED
    assert f.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)[0] == mavlink.MAV_RESULT_ACCEPTED
    f.run(4.0)
    assert f.altitude > 0.5
    assert f.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0] == mavlink.MAV_RESULT_DENIED
    # land, then disarm is fine
    assert f.command(mavlink.MAV_CMD_NAV_LAND)[0] == mavlink.MAV_RESULT_ACCEPTED
    assert f.run(10.0, until=lambda fl: fl.core.supervisor.mode == flight.IDLE)
    assert f.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0] == mavlink.MAV_RESULT_ACCEPTED


def test_reset_estimates_returns_to_the_initial_values(hover_flight):
    core = hover_flight.core
    assert core.mrac.estimate[0] > 1e-3
    hover_flight.command(mavlink.MAV_CMD_ARC_RESET_ESTIMATES, 1)
    assert core.mrac.estimate == [0.0, 0.0, 0.0]
    assert core.mass.mass == pytest.approx(0.298, rel=0.01)  # only the inertia was asked for


def test_nan_gyro_samples_never_reach_the_estimates():
    f = Flight("hummingbird")
    f.run(8.0)
    before = list(f.core.mrac.estimate)
    controls = list(f.core.controls)
    f.core.on_sensor((f.vehicle.time_us + 1000, 0.0, 0.0, -9.8, float("nan"), 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert f.core.mrac.estimate == before
    assert f.core.controls == controls


@pytest.mark.parametrize("lag", [0, 20])
def test_composite_law_learns_with_the_causal_filter_and_with_the_fixed_lag_smoother(lag):
    # ARC_KF_LAG picks the angular-acceleration estimate of composite adaptation (sec. 5.3.5)
    f = Flight(params={"ARC_CTRL": 1, "ARC_K": 0.1, "ARC_GAMMA": 0.1, "ARC_GAMMA_RLS": 200.0},
               test_stand=True, gyro_noise=0.005)
    f.core.apply_param("ARC_CTRL", 2)
    f.core.apply_param("ARC_KF_LAG", lag)
    assert f.core.rate_ctrl.kf.lag == lag
    f.run(22.0)
    truth = (5.6e-3, 5.6e-3, 8.9e-3)
    for estimate, true in zip(f.core.rate_ctrl.estimate, truth):
        assert estimate == pytest.approx(true, rel=0.02)
