"""arc-bench runs and reports every speed and memory figure (the figures themselves are not tested: no timed tests)."""
import json
import subprocess
import sys

import pytest

from harness.bench.cli import KEYS
from harness.bench.lockstep import soak_figures


def test_quick_bench_json_has_every_key():
    done = subprocess.run([sys.executable, "-m", "harness.bench.cli", "--quick", "--json"], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert set(KEYS) <= set(out)
    m = out["machine"]
    assert m["cores"] >= 1 and m["python"] and m["numpy"] and m["cpu"]
    for key in ("onboard_step_us", "onboard_cycle_us", "sim_step_us"):
        assert out[key]["median"] > 0 and out[key]["p99"] >= out[key]["median"]
    for key in ("lockstep_rtf_1khz", "lockstep_rtf_250hz", "batch_vehicle_steps_per_s", "onboard_rss_mb"):
        assert out[key] > 0
    # what is not built yet is null with a reason, never missing
    for key, note in (("gcs_ingest_msgs_per_s", "gcs_note"), ("flood_latency", "flood_note")):
        assert out[key] is not None or out.get(note)


def test_soak_figures_compare_the_first_minute_with_the_end():
    run = {"sim_time_s": 300.0, "wall_time_s": 40.0,
           "rss": [(10.0, 50.0, 60.0), (61.0, 51.0, 61.0), (200.0, 51.5, 62.0), (299.0, 52.0, 67.5)]}
    fig = soak_figures(run)
    assert fig["rss_after_first_minute_mb"]["onboard"] == 61.0 and fig["rss_end_mb"]["onboard"] == 67.5
    assert fig["growth_mb"] == {"sim": 1.0, "onboard": 6.5}
    assert fig["pass"] is False
    assert "error" in soak_figures({"sim_time_s": 30.0, "wall_time_s": 5.0, "rss": [(20.0, 1.0, 1.0)]})


@pytest.mark.slow
def test_lockstep_soak_memory_does_not_grow():
    # a shortened soak (arc-bench --soak 3600 is the full hour): 6 simulated minutes
    from harness.bench.lockstep import run_lockstep

    fig = soak_figures(run_lockstep("case3", duration=360.0, rss_period=1.0))
    assert fig["pass"], fig
