"""arc-scenario fleet end to end: two drawn vehicles flown through the real two-process MAVLink
loop (short flights), the JSON has the fields users script against, and its summary is its vehicles'."""
import json
import os
import subprocess
import sys

import pytest

from harness.fleet.draw import draw_vehicle
from harness.fleet.run import read_journal
from harness.fleet.summary import fleet_summary

pytestmark = pytest.mark.slow

VEHICLE_FIELDS = {"draw", "inertia_true", "inertia_estimate", "inertia_error_pct", "damping_true", "damping_estimate",
                  "motor_tau_true", "motor_tau_estimate", "mass_error_pct", "tracking_rms", "diverged", "warnings"}
SUMMARY_FIELDS = {"count", "within_2pct", "within_5pct", "within_10pct", "worst_inertia_error_pct",
                  "worst_mass_error_pct", "diverged"}


def test_fleet_json_through_real_processes(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-m", "harness.scenarios.cli", "fleet", "--count", "2", "--seed", "5",
                          "--jobs", "2", "--duration", "4", "--json", "--quiet", "--keep", str(tmp_path),
                          "--journal", str(tmp_path / "fleet.jsonl")],
                         capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    fleet = json.loads(out.stdout)
    assert len(fleet["vehicles"]) == 2
    for i, v in enumerate(fleet["vehicles"]):
        assert VEHICLE_FIELDS <= set(v)
        assert v["error"] is None, v["error"]
        assert v["draw"] == draw_vehicle(5, i).draw             # the drawn vehicle, as the generator drew it
        # the simulator flew the drawn truth, and the onboard was told only the [airframe] table
        assert v["inertia_true"] == pytest.approx(list(draw_vehicle(5, i).inertia))
        assert v["mass_error_pct"] is not None and abs(v["mass_error_pct"]) < 50.0
        assert len(v["tracking_rms"]) == 3 and v["damping_true"][0] > 0 and v["motor_tau_true"] > 0
        assert (tmp_path / f"{i:03d}" / "run" / "truth.jsonl").stat().st_size > 0
    s = fleet["summary"]
    assert SUMMARY_FIELDS <= set(s)
    recomputed = fleet_summary(fleet["vehicles"])
    for key in SUMMARY_FIELDS:
        assert s[key] == recomputed[key]
    assert s["count"] == 2 and s["cpu_time_s"] > 0
    # the journal holds the same vehicles, one line each, as they landed
    journal = read_journal((tmp_path / "fleet.jsonl").read_text())
    assert journal["vehicles"] == fleet["vehicles"]
    assert {k: journal["summary"][k] for k in SUMMARY_FIELDS} == {k: s[k] for k in SUMMARY_FIELDS}


def test_fleet_refuses_bad_arguments():
    out = subprocess.run([sys.executable, "-m", "harness.scenarios.cli", "fleet", "--count", "0", "--seed", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--count" in out.stderr
