"""Thesis ch. 6 over real processes: mass RLS in hover, a wrong kn, payload pick-up and drop."""

import math

import pytest

from harness.scenarios.run import run_scenario

pytestmark = pytest.mark.slow


def test_mass_hover_within_1_percent_in_2_seconds():
    result = run_scenario("mass-hover")
    assert result["mass_true"] == 0.298
    assert abs(result["mass_error_pct"]) < 1.0
    assert result["mass_time_to_1pct_s"] is not None and result["mass_time_to_1pct_s"] <= 2.0
    assert not result["mass_flagged"]


def test_wrong_kn_is_flagged_and_the_vehicle_keeps_flying_without_nan():
    result = run_scenario("mass-kn-wrong")
    assert result["mass_flagged"] and result["mass_fallback_used"]
    assert result["mass_finite"]
    assert result["diverged"] is False
    assert any("implausible" in text for text in result["statustext"])
    truth = result["_truth_rows"]
    final_alt = [-row["pos"][2] for row in truth if row["t"] > result["sim_time_s"] - 5.0]
    assert all(abs(a - 1.5) < 0.3 for a in final_alt)
    assert all(math.isfinite(x) for row in truth for x in row["pos"])


def test_payload_pickup_and_drop_reconverge_within_3_seconds():
    result = run_scenario("payload")
    assert result["mass_true"] == pytest.approx(0.298)          # dropped again at the end
    assert len(result["payload_reconverge_s"]) == 2
    assert all(t is not None and t <= 3.0 for t in result["payload_reconverge_s"]), result["payload_reconverge_s"]
    assert all(e is not None and e < 0.6 for e in result["payload_altitude_error_m"])
    assert not result["mass_flagged"]
