"""The thesis's simulation cases and a hover flight, end to end: arc-sim and arc-onboard as two
processes in lockstep over loopback MAVLink (TCP vehicle link, UDP GCS link)."""

import json
import subprocess
import sys

import pytest

from harness.scenarios.run import run_scenario

pytestmark = pytest.mark.slow

REQUIRED_KEYS = {"scenario", "sim_time_s", "wall_time_s", "transport", "inertia_true", "inertia_estimate",
                 "inertia_error_pct", "time_to_5pct_s", "tracking_rms", "diverged"}


def test_case1_cli_json_within_2_percent():
    # GIVEN thesis case I (rotational dynamics only, K = Gamma = 1, the fig. 5.3 excitation, 70 s)
    out = subprocess.run([sys.executable, "-m", "harness.scenarios.cli", "case1", "--json"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert REQUIRED_KEYS <= set(result)
    assert result["transport"] == "mavlink-tcp"
    assert result["sim_time_s"] == pytest.approx(70.0, abs=0.1)
    # THEN every estimate ends within 2 % of the truth, reached 5 % early, and nothing diverged
    assert result["inertia_true"] == [5.6e-3, 5.6e-3, 8.9e-3]
    assert all(abs(e) < 2.0 for e in result["inertia_error_pct"])
    assert all(t is not None and t < 20.0 for t in result["time_to_5pct_s"])
    assert result["diverged"] is False


@pytest.mark.parametrize("name", ["case2", "case3"])
def test_cases_with_actuator_dynamics_and_noise_within_5_percent(name):
    result = run_scenario(name)
    assert all(abs(e) < 5.0 for e in result["inertia_error_pct"]), result["inertia_error_pct"]
    assert result["diverged"] is False
    # the tracking error is the noise floor, not a transient that never settled
    assert max(result["tracking_rms"]) < 0.05


def test_hover_with_a_hexacopter_file_a_user_wrote(tmp_path):
    # GIVEN a hexacopter described with the documented keys only (not a shipped file)
    vehicle = tmp_path / "my_hexa.toml"
    vehicle.write_text("""
[vehicle]
name = "my-hexa"
mass = 1.2
inertia = [0.021, 0.023, 0.040]
[motors]
time_constant = 0.04
gain = 0.95
[sensors]
gyro_noise = 0.005
[airframe]
name = "my-hexa-x"
kn = 6.5e-6
km = 0.017
max_speed = 1100.0
min_speed = 50.0
""" + "".join(f"""
[[airframe.rotor]]
position = [{x:.4f}, {y:.4f}, 0.0]
spin = "{spin}"
""" for x, y, spin in [(0.0, 0.25, "cw"), (0.0, -0.25, "ccw"), (0.2165, -0.125, "cw"),
                       (-0.2165, 0.125, "ccw"), (0.2165, 0.125, "ccw"), (-0.2165, -0.125, "cw")]))
    # WHEN it takes off, calibrates and hovers (the onboard reads only [airframe])
    result = run_scenario("hover", vehicle=str(vehicle))
    # THEN the inertia is learnt within 5 % in under 60 s of simulated flight
    assert result["inertia_true"] == [0.021, 0.023, 0.040]
    assert all(abs(e) < 5.0 for e in result["inertia_error_pct"]), result["inertia_error_pct"]
    assert all(t is not None and t < 60.0 for t in result["time_to_5pct_s"]), result["time_to_5pct_s"]
    assert result["diverged"] is False
    assert result["max_tilt_deg"] < 30.0
    # and what it learnt about its motors reaches the scenario's result over the link (ARC_ACTUATOR):
    # T = 0.04 s from the ESC speeds, no aerodynamics so no damping to speak of
    assert result["motor_tau_true"] == 0.04
    assert result["motor_tau_source"] == "ESC" and result["motor_tau_identified"] is True
    assert abs(result["motor_tau_estimate"] - 0.04) < 0.2 * 0.04, result["motor_tau_estimate"]
    assert len(result["damping_estimate"]) == 3 and len(result["bias_estimate"]) == 3
