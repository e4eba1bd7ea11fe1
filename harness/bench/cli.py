"""arc-bench: the performance figures in one command (hot paths, lockstep, batch, memory), with the machine named.

    arc-bench [--json] [--quick] [--repeat N] [--only KEY[,KEY...]] [--soak SECONDS]

Keys of the JSON object (times in microseconds, medians and 99th percentiles):

  machine                    CPU model, cores, Python, numpy, platform, load average at the start
  onboard_step_us            OnboardCore.on_sensor alone, armed in hover, MRAC adapting and mass RLS
                             learning (harness.bench.hot.measure_step): controller, adaptation, mass
                             RLS, allocation, motor gains for one sample, no I/O
  onboard_step_composite_us  the same with composite adaptation (ARC_CTRL = 2)
  onboard_cycle_us           HIL_SENSOR frame read and decoded, the step, HIL_ACTUATOR_CONTROLS encoded
  sim_step_us                Vehicle.step (motors, RK4, battery) + Vehicle.sensors at 1 kHz (harness.bench.sim)
  sim_server_step_us         the simulator's whole step without the socket (frames in and out)
  lockstep_rtf_1khz          simulated s per wall s, arc-sim + arc-onboard as two processes over loopback
  lockstep_rtf_250hz         MAVLink in lockstep, the case3 setup (harness.bench.lockstep; steady state, both
                             processes on one core, best of --repeat runs; the *_detail keys give every
                             run, the unpinned runs and the end-to-end figure)
  gcs_ingest_msgs_per_s      harness.bench.gcs.measure_ingest (the GCS model and TUI redraw), or null
  batch_vehicle_steps_per_s  vectorised plant + controller, 1000 vehicles in one process on one core
                             (harness.sweep.measure_batch); batch_detail.two_processes: the same 1000
                             as two concurrent batches of 500 (arc-sweep --jobs 2)
  onboard_rss_mb             resident memory of the onboard process during the 1 kHz lockstep run
                             (steady state; rss_detail has the start-up peak)
  sim_rss_mb                 the same for the simulator process
  gcs_rss_mb                 the same for the ground-station process (harness.bench.gcs)
  flood_latency              harness.bench.link.measure_flood_latency(), or null with a note if it failed
  identify_log_s             arc-identify's identification of a 10-minute airborne 250 Hz log (--quick: one
                             minute; identify_detail.per_10_minutes_s scales it), harness.bench.identify
  observer_cpu_pct           arc-onboard --observe's CPU (its process and its identification worker), % of one
                             core, beside arc-replay playing a 250 Hz PX4 stream in real time (30 s; --quick:
                             10 s), harness.bench.observe; observe_detail splits receive and identification
  soak                       with --soak S: RSS and allocated memory blocks (harness.bench.memprobe) after
                             the first simulated minute and at the end of an S-second lockstep run (both
                             processes), growth, pass (< 5 MB and < 0.1 block per step)

A benchmark, not a test: it asserts nothing.  The test suite runs ``--quick --json`` and checks
that every key is there.  Figures on a shared machine vary with its load: the load average is
printed with them, and lockstep runs can be repeated (best and median are both given).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys

GROUPS = ("onboard", "sim", "lockstep", "batch", "gcs", "flood", "identify", "observe")  # what --only can name
KEYS = ("machine", "onboard_step_us", "onboard_step_composite_us", "onboard_cycle_us", "sim_step_us",
        "sim_server_step_us", "lockstep_rtf_1khz", "lockstep_rtf_250hz", "gcs_ingest_msgs_per_s",
        "batch_vehicle_steps_per_s", "onboard_rss_mb", "sim_rss_mb", "gcs_rss_mb", "flood_latency", "identify_log_s",
        "observer_cpu_pct")

TARGETS = {  # the performance targets: each figure is printed with "ok" or the target it misses
    "onboard_step_us": ("<=", 15.0), "onboard_step_composite_us": ("<=", 40.0), "onboard_cycle_us": ("<=", 60.0),
    "sim_step_us": ("<=", 25.0), "lockstep_rtf_1khz": (">=", 10.0), "lockstep_rtf_250hz": (">=", 30.0),
    "batch_vehicle_steps_per_s": (">=", 2e6), "onboard_rss_mb": ("<=", 80.0),
    "identify_log_s": ("<=", 20.0), "observer_cpu_pct": ("<=", 30.0),
}


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import numpy
        numpy_version = numpy.__version__
    except ImportError:
        numpy_version = None
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": numpy_version,
            "platform": platform.platform(), "load_average": load}


def _compact(stats: dict) -> dict:
    return {k: stats[k] for k in ("median", "p99") if k in stats}


def measure_onboard(quick: bool) -> dict:
    from harness.bench import hot as bench_hot

    n = 3000 if quick else 30000
    out = {"onboard_step_us": _compact(bench_hot.measure_step(n)),
           "onboard_cycle_us": _compact(bench_hot.measure_cycle(n))}
    out["onboard_step_composite_us"] = _compact(bench_hot.measure_step(n, params={"ARC_CTRL": 2}))
    return out


def measure_sim(quick: bool) -> dict:
    from harness.bench import sim as sim_bench

    n = 3000 if quick else 30000
    return {"sim_step_us": _compact(sim_bench.measure_sim_step(n)),
            "sim_server_step_us": _compact(sim_bench.measure_server_step(n))}


def measure_lockstep(quick: bool, repeat: int, progress: bool) -> dict:
    """Both processes pinned to one core (the headline, see harness.bench.lockstep) and, in full mode, unpinned too."""
    from harness.bench.lockstep import run_lockstep

    out = {}
    duration = {1000.0: 4.0 if quick else 30.0, 250.0: 8.0 if quick else 60.0}
    for rate, key in ((1000.0, "lockstep_rtf_1khz"), (250.0, "lockstep_rtf_250hz")):
        runs = [run_lockstep("case3", rate_hz=rate, duration=duration[rate], same_core=True)
                for _ in range(1 if quick else repeat)]
        free = [] if quick else [run_lockstep("case3", rate_hz=rate, duration=duration[rate], same_core=False)
                                 for _ in range(repeat)]
        best = max(runs, key=lambda r: r["rtf"])
        out[key] = best["rtf"]
        out[key + "_detail"] = {
            "scenario": "case3", "rate_hz": rate, "same_core": best["same_core"],
            "runs_rtf": [r["rtf"] for r in runs], "median_rtf": statistics.median(r["rtf"] for r in runs),
            "unpinned_runs_rtf": [r["rtf"] for r in free],
            "rtf_end_to_end": best["rtf_end_to_end"], "step_us": best["step_us"], "sim_time_s": best["sim_time_s"],
            "wall_time_s": best["wall_time_s"], "cpu_us_per_step": best["cpu_us_per_step"],
        }
        if rate == 1000.0:
            every = runs + free
            out["onboard_rss_mb"] = max((r["onboard_rss_mb"] for r in every if r["onboard_rss_mb"] is not None),
                                        default=None)
            out["sim_rss_mb"] = max((r["sim_rss_mb"] for r in every if r["sim_rss_mb"] is not None), default=None)
            out["rss_detail"] = {"onboard_peak_mb": max((r["onboard_rss_peak_mb"] for r in every
                                                          if r["onboard_rss_peak_mb"] is not None), default=None),
                                 "sim_peak_mb": max((r["sim_rss_peak_mb"] for r in every
                                                     if r["sim_rss_peak_mb"] is not None), default=None),
                                 "note": "onboard_rss_mb/sim_rss_mb: steady state (median after the first 20 % of "
                                         "the run, largest over the runs); peak: start-up included"}
    return out


def measure_batch(quick: bool) -> dict:
    try:
        from harness.sweep import measure_batch as batch
    except ImportError as exc:  # numpy is a dependency; this is for a broken install only
        return {"batch_vehicle_steps_per_s": None, "batch_note": f"batch unavailable: {exc}"}
    from harness.sweep import measure_batch_parallel

    result = batch(n_vehicles=1000, steps=200 if quick else 2000)
    out = {"batch_vehicle_steps_per_s": result["vehicle_steps_per_s"], "batch_detail": result}
    if not quick and (os.cpu_count() or 1) > 1:
        out["batch_detail"]["two_processes"] = measure_batch_parallel(1000, 2000, jobs=2)
    return out


_GCS_CHILD = """
import json, os, sys
from harness.bench.gcs import measure_ingest
result = measure_ingest(float(sys.argv[1]))
with open(f"/proc/{os.getpid()}/statm") as f:
    result["rss_mb"] = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
print(json.dumps(result))
"""


def measure_gcs(quick: bool) -> dict:
    """harness.bench.gcs.measure_ingest in a process of its own, so its RSS is the ground station's."""
    import subprocess

    done = subprocess.run([sys.executable, "-c", _GCS_CHILD, "1.0" if quick else "5.0"], capture_output=True,
                          text=True, timeout=300)
    if done.returncode != 0:
        return {"gcs_ingest_msgs_per_s": None, "gcs_rss_mb": None,
                "gcs_note": f"harness.bench.gcs failed: {done.stderr.strip().splitlines()[-1:] }"}
    result = json.loads(done.stdout.strip().splitlines()[-1])
    return {"gcs_ingest_msgs_per_s": result.get("msgs_per_s"), "gcs_rss_mb": result.get("rss_mb"), "gcs_detail": result}


def measure_flood(quick: bool) -> dict:
    from harness.bench.link import measure_flood_latency

    try:
        return {"flood_latency": measure_flood_latency(steps=500, warmup_steps=200) if quick
                else measure_flood_latency()}
    except (OSError, RuntimeError, TimeoutError, ConnectionError) as exc:  # a process or socket failed:
        return {"flood_latency": None, "flood_note": f"measure_flood_latency failed: {exc!r}"}  # report, go on


def measure_identify(quick: bool) -> dict:
    from harness.bench.identify import measure_identify as identify

    return identify(quick)


def measure_observe(quick: bool) -> dict:
    from harness.bench.observe import measure_observer_cpu

    try:
        return measure_observer_cpu(10.0 if quick else 30.0)
    except Exception as exc:  # a benchmark reports, never raises
        return {"observer_cpu_pct": None, "observe_detail": {"note": f"observer bench failed: {exc}"}}


def run(quick: bool = False, repeat: int = 3, only=None, soak: float | None = None, progress: bool = False) -> dict:
    out = {"machine": machine(), "quick": quick}
    groups = [("onboard", measure_onboard), ("sim", measure_sim), ("batch", measure_batch),
              ("gcs", measure_gcs), ("flood", measure_flood), ("identify", measure_identify),
              ("observe", measure_observe)]
    for name, fn in groups:
        if only and name not in only:
            continue
        out.update(fn(quick))
    if not only or "lockstep" in only:
        out.update(measure_lockstep(quick, repeat, progress))
    for key in KEYS:
        out.setdefault(key, None)
    if soak:
        from harness.bench.lockstep import run_lockstep, soak_figures

        bar = _progress_bar(soak) if progress else None
        result = run_lockstep("case3", duration=soak, rss_period=1.0, progress=bar, same_core=True,
                              memory_probe=True)
        if bar is not None:
            bar.close()
        out["soak"] = soak_figures(result)
    out["targets"] = {k: _verdict(out.get(k), *t) for k, t in TARGETS.items()}
    return out


def _value(v):
    return v.get("median") if isinstance(v, dict) else v


def _verdict(value, op, target):
    v = _value(value)
    if v is None:
        return None
    return bool(v <= target) if op == "<=" else bool(v >= target)


class _Bar:
    def __init__(self, total):
        from tqdm import tqdm

        self.bar = tqdm(total=round(total), unit="sim s", file=sys.stderr)

    def __call__(self, t, total):
        self.bar.update(max(0, round(t) - self.bar.n))

    def close(self):
        self.bar.close()


def _progress_bar(total):
    try:
        return _Bar(total)
    except ImportError:
        return None


def _print_text(out: dict) -> None:
    m = out["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, load {m['load_average']}")
    for key in KEYS[1:]:
        value = out.get(key)
        target = TARGETS.get(key)
        mark = ""
        if target is not None and value is not None:
            mark = "  ok" if out["targets"][key] else f"  (target {target[0]} {target[1]:g})"
        if isinstance(value, dict) and "median" in value:
            text = f"median {value['median']:.2f}  p99 {value['p99']:.2f}"
        elif isinstance(value, dict):
            text = json.dumps(value, default=str)[:200]
        elif value is None:
            note = next((out[k] for k in out if k.endswith("_note") and k.split("_")[0] in key), "")
            text = f"null {note}".rstrip()
        else:
            text = f"{value:.4g}"
        print(f"{key:27s} {text}{mark}")
    if "soak" in out:
        print(f"soak: {json.dumps(out['soak'])}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="arc-bench", description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="few samples and short runs (what the tests use)")
    ap.add_argument("--repeat", type=int, default=3, help="lockstep runs per rate (best and median reported)")
    ap.add_argument("--only", default=None, help="comma-separated groups: " + ", ".join(GROUPS))
    ap.add_argument("--soak", type=float, default=None, metavar="SECONDS",
                    help="also run a lockstep soak of this many simulated seconds (3600: an hour)")
    args = ap.parse_args(argv)
    only = set(args.only.split(",")) if args.only else None
    if only and not only <= set(GROUPS):
        ap.error(f"--only: unknown group(s) {', '.join(sorted(only - set(GROUPS)))} (groups: {', '.join(GROUPS)})")
    if args.repeat < 1 or (args.soak is not None and not args.soak > 0):
        ap.error("--repeat must be >= 1 and --soak > 0 s")
    out = run(quick=args.quick, repeat=max(1, args.repeat), only=only, soak=args.soak, progress=not args.json)
    if args.json:
        print(json.dumps(out))
    else:
        _print_text(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
