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


def test_soak_figures_fail_on_allocated_blocks_growing_with_the_steps():
    rss = [(10.0, 50.0, 60.0), (61.0, 51.0, 61.0), (120.0, 51.0, 61.0)]
    flat = {"sim": [(5.0, 1000), (60.5, 133_070), (119.5, 133_080)],
            "onboard": [(5.0, 1000), (60.5, 188_500), (119.5, 188_950)]}
    fig = soak_figures({"sim_time_s": 120.0, "wall_time_s": 90.0, "rss": rss, "blocks": flat})
    assert fig["pass"] is True and fig["growth_mb"] == {"sim": 0.0, "onboard": 0.0}
    assert fig["blocks_per_step"]["onboard"] == pytest.approx(450 / 59_000)
    # one object kept per step (a list appended every step): a block per step, the RSS still flat
    leak = dict(flat, onboard=[(5.0, 1000), (60.5, 188_500), (119.5, 188_500 + 59_000)])
    fig = soak_figures({"sim_time_s": 120.0, "wall_time_s": 90.0, "rss": rss, "blocks": leak})
    assert fig["pass"] is False and fig["blocks_per_step"]["onboard"] == pytest.approx(1.0)
    short = dict(flat, sim=[(5.0, 1000)])
    assert soak_figures({"sim_time_s": 120.0, "wall_time_s": 90.0, "rss": rss, "blocks": short})["pass"] is False


@pytest.mark.slow
def test_lockstep_soak_memory_does_not_grow():
    """A shortened soak (arc-bench --soak 3600 is the full hour): two simulated minutes, the second
    compared with the first, in RSS and in allocated blocks (harness.bench.memprobe).

    Why two minutes catch a leak: a list appended every step with a new object (a float: 32 B a step)
    adds a block per step, 60 000 over the second minute, and the soak fails at 0.1 block per step;
    measured without a leak: 0.008 (onboard, caches filling up to their bounds) and 0.0002 (sim);
    with that leak put into the onboard: 1.01 blocks per step, while its RSS grew 0.7 MB in the second
    minute and 0.6 MB from the first minute to 150 s: the new objects first fill free memory the
    onboard already holds, and the RSS alone (5 MB) does not show the leak."""
    from harness.bench.lockstep import run_lockstep

    fig = soak_figures(run_lockstep("case3", duration=120.0, rss_period=1.0, memory_probe=True))
    assert fig["pass"], fig
    assert set(fig["blocks_per_step"]) == {"sim", "onboard"}
