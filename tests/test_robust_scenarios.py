"""The robust-adaptation scenarios over real processes: composite adaptation against MRAC on the same inputs
and noise (thesis fig. 5.12), the six-parameter law on a vehicle with products of inertia, and the
dead-zone on the thesis's bursting setup (fig. 5.10)."""

import pytest

from harness.scenarios.run import run_scenario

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


def test_dead_zone_learns_jzz_and_leaves_the_unexcited_axes_alone_over_600_s():
    # thesis fig. 5.10: quantised gyro, only yaw excited, K = Gamma = 0.1, the dead-zone modification
    result = run_scenario("bursting", params={"ARC_MOD": 1})
    assert result["sim_time_s"] > 599.0
    assert result["diverged"] is False
    assert abs(result["inertia_error_pct"][2]) <= 10.0, result["inertia_error_pct"]
    # Jxx and Jyy carry no information (roll and pitch never excited): they keep their initial zero
    assert all(abs(j) < 1e-6 for j in result["inertia_estimate"][:2]), result["inertia_estimate"]
    assert result["tracking_max"] < 0.4
    # and the drift/bursting monitor (ARC_MON = 1) raises no false alarm in 600 s of yaw pulses
    assert result["monitor_flagged_at_s"] is None
