"""arc-sweep: configs, the order of runs, outputs, divergence, and the same results wherever the chunks ran."""
import importlib
import csv
import json
import subprocess
import sys

import pytest

from harness.sweep import SweepConfig, chunk_specs, expand, run_chunk

SMALL = """
[sweep]
vehicle = "hummingbird"
duration = {duration}
seed = 3
runs = 2
chunk = 3

[grid]
ARC_GAMMA = [1.0, 64.0]
ARC_DZ = [0.0, 0.01]

[random]
inertia_scale = {{ dist = "uniform", low = 0.8, high = 1.2 }}
gyro_noise = {{ dist = "choice", values = [0.0, 0.02] }}

[fixed]
ARC_MOD = 1

[maps]
x = "ARC_GAMMA"
y = "ARC_DZ"
"""


def small(duration=4.0) -> SweepConfig:
    return SweepConfig.from_toml(SMALL.format(duration=duration))


def test_config_rejects_unknown_names_and_bad_distributions():
    for text, needle in [("[grid]\nARC_NOPE = [1]\n", "ARC_NOPE"), ("[random]\nARC_K = { dist = 'pareto' }\n", "dist"),
                         ("[sweep]\nduraton = 3\n", "duraton"), ("[random]\nARC_MOD = { dist = 'choice', values = [0, 1] }\n", "ARC_MOD"),
                         ("[grid]\nARC_K = [1]\n[maps]\nx = 'ARC_GAMMA'\n", "ARC_GAMMA")]:
        with pytest.raises(ValueError, match=needle):
            SweepConfig.from_toml(text)


def test_runs_are_every_grid_point_times_the_repetitions_drawn_from_the_seed():
    cfg = small()
    runs = expand(cfg)
    assert len(runs) == 2 * 2 * 2
    assert {(r["ARC_GAMMA"], r["ARC_DZ"]) for r in runs} == {(1.0, 0.0), (1.0, 0.01), (64.0, 0.0), (64.0, 0.01)}
    assert runs == expand(small())                    # same seed, same draws
    assert all(0.8 <= r["inertia_scale"] <= 1.2 and r["ARC_MOD"] == 1 for r in runs)
    specs = chunk_specs(cfg, runs)
    assert [len(s["runs"]) for s in specs] == [3, 3, 2]
    assert len({s["seed"] for s in specs}) == 3


def test_a_huge_gain_diverges_and_the_thesis_gain_does_not():
    # Gamma = 64 with K = 1 at 1 kHz breaks the discrete law's stability bound (docs/architecture.md sec. 6)
    cfg = small(duration=6.0)
    rows = [row for spec in chunk_specs(cfg, expand(cfg)) for row in run_chunk(spec)]
    by_gamma = {g: [r["diverged"] for r in rows if r["ARC_GAMMA"] == g and r["ARC_DZ"] == 0.0] for g in (1.0, 64.0)}
    assert by_gamma[1.0] == [False, False]
    assert by_gamma[64.0] == [True, True]
    calm = [r for r in rows if r["ARC_GAMMA"] == 1.0 and r["ARC_DZ"] == 0.0]
    # on the thesis gains the roll axis (excited from 1.5 s to 5.5 s) has learnt its inertia by 6 s
    assert all(abs(r["Jxx_err_pct"]) < 10.0 for r in calm)


def read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_cli_writes_csv_summary_and_maps(tmp_path):
    config = tmp_path / "sweep.toml"
    config.write_text(SMALL.format(duration=2.0))
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "harness.sweep", str(config), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = read(out / "runs.csv")
    assert len(rows) == 8 and {"run", "ARC_GAMMA", "Jxx_est", "t5_max", "diverged"} <= set(rows[0])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 8 and summary["map"]["xs"] == [1.0, 64.0]
    importlib.import_module("matplotlib")  # a dependency of the test extra: fail, never skip
    for name in ("map_diverged.png", "map_time_to_5pct.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_config_is_a_clear_error(tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text("[grid]\nARC_NOPE = [1]\n")
    done = subprocess.run([sys.executable, "-m", "harness.sweep", str(config), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "ARC_NOPE" in done.stderr


def test_processes_and_dask_give_the_same_results_as_one_process(tmp_path):
    from harness.sweep import sweep

    cfg = small(duration=1.5)
    local = sweep(cfg, tmp_path / "local")
    jobs = sweep(cfg, tmp_path / "jobs", jobs=2)
    assert (tmp_path / "local" / "runs.csv").read_bytes() == (tmp_path / "jobs" / "runs.csv").read_bytes()
    assert local["runs"] == jobs["runs"] == 8
    importlib.import_module("dask.distributed")  # a dependency of the test extra: fail, never skip
    sweep(cfg, tmp_path / "dask", jobs=2, dask="local")
    assert (tmp_path / "local" / "runs.csv").read_bytes() == (tmp_path / "dask" / "runs.csv").read_bytes()
