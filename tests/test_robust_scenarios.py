"""The robust-adaptation scenarios: composite adaptation against MRAC on the same inputs and noise
(thesis fig. 5.12) and the six-parameter law on a vehicle with products of inertia, over real
processes; the dead-zone on the thesis's bursting setup (fig. 5.10) for its 600 s in one process
(tests/inproc.py's fly_scenario: the simulator and the onboard core coupled through the vehicle
link's frames without the socket, several times faster), after a test that it flies exactly as
the two processes do."""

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
    # GIVEN the dead-zone on the bursting setup for its first 10 s, over the link and in process
    # (Jzz learns from zero on the first yaw pulse, 1.5-3 s, then the dead-zone holds it)
    link = run_scenario("bursting", params={"ARC_MOD": 1}, duration=10.0)
    here = fly_scenario("bursting", params={"ARC_MOD": 1}, duration=10.0)
    assert (link["transport"], here["transport"]) == ("mavlink-tcp", "in-process")
    # THEN every figure is the same to the last bit, and so is every sample of the telemetry: the
    # same frames, the same noise, the same parameters, the same streams at the same vehicle times
    figures = [k for k in link if k not in ("wall_time_s", "transport", "workdir", "statustext")
               and not k.startswith("_")]
    assert {k: here[k] for k in figures} == {k: link[k] for k in figures}
    assert here["inertia_error_pct"][2] > 5.0  # Jzz from zero: a real transient, not a trivial agreement
    mine, theirs = here["_telemetry"], link["_telemetry"]
    assert mine.messages == theirs.messages > 700
    assert (mine.inertia_t, mine.inertia) == (theirs.inertia_t, theirs.inertia)
    assert (mine.rate_t, mine.rate_errors) == (theirs.rate_t, theirs.rate_errors)
    assert (mine.monitor_t, mine.monitor_flags) == (theirs.monitor_t, theirs.monitor_flags)
    assert [(r["t"], r["pos"], r["q"]) for r in here["_truth_rows"]] == \
        [(r["t"], r["pos"], r["q"]) for r in link["_truth_rows"]]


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
