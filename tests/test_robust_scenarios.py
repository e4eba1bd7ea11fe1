"""The robust-adaptation scenarios: composite adaptation against MRAC on the same inputs and noise
(thesis fig. 5.12) and the six-parameter law on a vehicle with products of inertia, over real
processes; the dead-zone on the thesis's bursting setup (fig. 5.10) for its 600 s in one process
(tests/inproc.py: the same simulator and onboard core, coupled as the vehicle link carries them,
two to five times faster than the two processes), after a test that the two agree on that scenario."""

import pytest

from harness.scenarios.run import run_scenario
from tests.inproc import fly_scenario

pytestmark = pytest.mark.slow


def test_composite_adaptation_tracks_better_than_mrac_on_the_same_inputs():
    result = run_scenario("composite")
    assert len(result["tracking_rms_mrac"]) == 3 and len(result["tracking_rms_composite"]) == 3
    # worst axis: composite over MRAC at most 0.6 (thesis fig. 5.12: about half)
    assert result["tracking_rms_ratio"] <= 0.6, result["tracking_rms_ratio"]
    assert all(c < m for c, m in zip(result["tracking_rms_composite"], result["tracking_rms_mrac"]))
    # and both learn the inertia
    assert all(abs(e) < 2.0 for e in result["inertia_error_pct"])
    assert all(abs(e) < 2.0 for e in result["inertia_error_pct_mrac"])


def test_six_parameter_law_learns_the_products_of_inertia():
    result = run_scenario("products")
    truth = result["inertia_true"]
    assert len(truth) == 6 and min(abs(x) for x in truth[3:]) >= 0.1 * max(truth[:3])
    # every element within 10 % (products relative to the largest diagonal element)
    assert all(abs(e) < 10.0 for e in result["inertia_error_pct"]), result["inertia_error_pct"]
    assert result["diverged"] is False


def test_the_bursting_scenario_flies_the_same_in_process_as_over_the_link():
    # GIVEN the dead-zone on the bursting setup for its first 10 s: Jzz learns from zero on the first
    # yaw pulse (1.5-3 s), then the dead-zone holds it (both ways the 600 s flight ends on the 3 s value)
    link = run_scenario("bursting", params={"ARC_MOD": 1}, duration=10.0)
    here = fly_scenario("bursting", params={"ARC_MOD": 1}, duration=10.0)
    assert (link["transport"], here["transport"]) == ("mavlink-tcp", "in-process")
    # THEN the figures agree within the noise (same seed; the simulator's second accelerometer draw
    # per HIL_STATE_QUATERNION and the float32 of the link make the noise differ; measured: Jzz
    # 0.009665 over the link, 0.009657 here, tracking rms within 6 %, max 0.141 and 0.139 rad/s;
    # after 600 s: Jzz the same, rms [0.00571, 0.00583, 0.00976] and [0.00570, 0.00571, 0.00977])
    assert here["sim_time_s"] == link["sim_time_s"]
    assert here["telemetry_messages"] == link["telemetry_messages"]  # the same streams at the same times
    assert here["inertia_estimate"][2] == pytest.approx(link["inertia_estimate"][2], rel=0.005)
    assert here["inertia_error_pct"][2] > 5.0  # Jzz from zero: a real transient, not a trivial agreement
    assert all(abs(j) < 1e-6 for j in here["inertia_estimate"][:2] + link["inertia_estimate"][:2])
    assert here["tracking_rms"] == pytest.approx(link["tracking_rms"], rel=0.15)
    assert here["tracking_max"] == pytest.approx(link["tracking_max"], rel=0.1)
    assert here["monitor_flagged_at_s"] is None and link["monitor_flagged_at_s"] is None


def test_dead_zone_learns_jzz_and_leaves_the_unexcited_axes_alone_over_600_s():
    # thesis fig. 5.10: quantised gyro, only yaw excited, K = Gamma = 0.1, the dead-zone modification
    # (in process: the test above checks that it flies as over the link)
    result = fly_scenario("bursting", params={"ARC_MOD": 1})
    assert result["sim_time_s"] > 599.0
    assert result["diverged"] is False
    assert abs(result["inertia_error_pct"][2]) <= 10.0, result["inertia_error_pct"]
    # Jxx and Jyy carry no information (roll and pitch never excited): they keep their initial zero
    assert all(abs(j) < 1e-6 for j in result["inertia_estimate"][:2]), result["inertia_estimate"]
    assert result["tracking_max"] < 0.4
    # and the drift/bursting monitor (ARC_MON = 1) raises no false alarm in 600 s of yaw pulses
    assert result["monitor_flagged_at_s"] is None
