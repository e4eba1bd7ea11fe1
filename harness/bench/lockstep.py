"""A measured two-process lockstep run: arc-sim and arc-onboard over loopback MAVLink, as ``harness.scenarios.run``.

The processes are started with the scenario runner's own command lines (``sim_command``,
``onboard_command``: TCP vehicle link, truth log, state directory, GCS telemetry over UDP), and
this process listens on the GCS link like a ground station.  What it measures:

* the steady-state real-time factor: the ATTITUDE messages carry the vehicle time
  (``time_boot_ms``), this process stamps them with the wall clock on arrival; the slope of
  vehicle time over wall time between 20 % and 95 % of the run leaves process start-up and
  shutdown out (``rtf``), while ``rtf_end_to_end`` counts everything from launch to exit;
* the resident memory of both processes (psutil), sampled every ``rss_period`` wall seconds,
  reported by vehicle time, so that a soak can compare the first minute with the end;
* with ``memory_probe``, each process's allocated memory blocks too (``harness.bench.memprobe``
  runs it and samples ``sys.getallocatedblocks()`` from a thread): a leak of Python objects counts
  there at once, where the RSS hides it until the free memory the process already holds is used up.

``same_core=True`` pins both processes to one CPU (the least busy one): see ``harness.affinity``.
"""

from __future__ import annotations

import dataclasses
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time

from harness.bench import memprobe
from protocol import hil_codec
from harness.affinity import least_busy_cpu, pin_processes
from sim.vehicle_file import resolve_vehicle
from harness.scenarios.run import free_port, onboard_command, sim_command, stop_processes
from harness.scenarios.definitions import SCENARIOS

MSG_ATTITUDE = 30
_U32 = struct.Struct("<I")


def _rss_mb(proc) -> float | None:
    try:
        import psutil
    except ImportError:
        return _rss_mb_proc(proc.pid)
    try:
        return psutil.Process(proc.pid).memory_info().rss / 1e6
    except psutil.Error:
        return None


def _rss_mb_proc(pid: int) -> float | None:
    """RSS from /proc (Linux) when psutil is missing."""
    try:
        with open(f"/proc/{pid}/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return None


def _cpu_s(proc) -> float | None:
    """user + system CPU seconds of a child so far (/proc/PID/stat, Linux)."""
    try:
        with open(f"/proc/{proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _slope(points):
    """Least-squares slope of y over x."""
    n = len(points)
    mx = sum(p[0] for p in points) / n
    my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    sxy = sum((p[0] - mx) * (p[1] - my) for p in points)
    return sxy / sxx if sxx > 0 else float("nan")


def run_lockstep(scenario: str = "case3", *, rate_hz: float | None = None, duration: float = 20.0, seed: int = 0,
                 rss_period: float = 0.5, wall_timeout: float | None = None, keep_dir: str | None = None,
                 progress=None, same_core: bool = False, memory_probe: bool = False) -> dict:
    """Run ``scenario`` (default the thesis's case3 setup) for ``duration`` simulated seconds; see the module docstring.

    Returns rtf, rtf_end_to_end, sim_time_s, wall_time_s, rate_hz, onboard_rss_mb / sim_rss_mb
    (largest sampled), rss (list of (vehicle time s, sim MB, onboard MB)), exit codes; with
    ``memory_probe``, blocks: {"sim": [(vehicle time s, allocated blocks), ...], "onboard": [...]},
    sampled every ``rss_period`` s.
    """
    base = SCENARIOS[scenario]
    sc = dataclasses.replace(base, duration=float(duration), rate_hz=float(rate_hz or base.rate_hz))
    vehicle_path = str(resolve_vehicle(sc.vehicle))
    workdir = keep_dir or tempfile.mkdtemp(prefix=f"arc-bench-{scenario}-")
    os.makedirs(workdir, exist_ok=True)
    truth_log = os.path.join(workdir, "truth.jsonl")
    state_dir = os.path.join(workdir, "state")
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    gcs_port = gcs.getsockname()[1]
    port = free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    logs = {k: open(os.path.join(workdir, f"{k}.log"), "w") for k in ("sim", "onboard")}
    wall_timeout = wall_timeout if wall_timeout is not None else 120.0 + 2.0 * sc.duration
    reader = hil_codec.FrameReader()
    points = []            # (wall s, vehicle s)
    rss = []               # (vehicle s, sim MB, onboard MB)
    cpu = []               # (wall s, vehicle s, sim CPU s, onboard CPU s)
    started = time.monotonic()
    commands = {"sim": sim_command(sc, vehicle_path, port, truth_log, seed),
                "onboard": onboard_command(sc, vehicle_path, port, gcs_port, state_dir, dict(sc.params))}
    probes = {}
    if memory_probe:
        for name, cmd in commands.items():
            assert cmd[:2] == [sys.executable, "-m"], cmd
            probes[name] = os.path.join(workdir, f"{name}.memory")
            commands[name] = memprobe.command(probes[name], rss_period, cmd[2], cmd[3:])
    sim = subprocess.Popen(commands["sim"], stdout=logs["sim"], stderr=subprocess.STDOUT, env=env)
    onboard = subprocess.Popen(commands["onboard"], stdout=logs["onboard"], stderr=subprocess.STDOUT, env=env)
    core = least_busy_cpu() if same_core else None
    pinned = pin_processes((sim.pid, onboard.pid), core)
    next_rss = started
    last_t = 0.0
    try:
        while sim.poll() is None:
            now = time.monotonic()
            if now - started > wall_timeout:
                raise TimeoutError(f"lockstep {scenario} did not finish within {wall_timeout:.0f} s of wall time")
            if onboard.poll() is not None:
                raise RuntimeError(f"onboard process exited early with code {onboard.returncode}; see {workdir}/onboard.log")
            if now >= next_rss:
                next_rss = now + rss_period
                rss.append((last_t, _rss_mb(sim), _rss_mb(onboard)))
                cpu.append((now, last_t, _cpu_s(sim), _cpu_s(onboard)))
            ready, _, _ = select.select([gcs], [], [], 0.05)
            if not ready:
                continue
            while True:
                try:
                    data = gcs.recv(65536, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    break
                stamp = time.monotonic()
                reader.feed(data)
                for msgid, _s, _c, payload, _raw in reader.frames():
                    if msgid == MSG_ATTITUDE:
                        last_t = _U32.unpack_from(payload)[0] * 1e-3
                        points.append((stamp, last_t))
                        if progress is not None:
                            progress(last_t, sc.duration)
    finally:
        wall = time.monotonic() - started
        if sim.poll() is None and onboard.poll() is None:
            rss.append((last_t, _rss_mb(sim), _rss_mb(onboard)))  # at least one sample, however short the run
        stop_processes((onboard, sim))
        for handle in logs.values():
            handle.close()
        gcs.close()
    if sim.returncode not in (0, -signal.SIGTERM):
        raise RuntimeError(f"simulator exited with code {sim.returncode}; see {workdir}/sim.log")
    steady = [p for p in points if 0.2 * sc.duration <= p[1] <= 0.95 * sc.duration]
    if len(steady) < 3:
        raise RuntimeError(f"too little telemetry to measure the lockstep rate ({len(points)} ATTITUDE messages)")
    rtf = _slope(steady)
    sim_time = points[-1][1] if points else 0.0
    # CPU per step of each process over the steady part (both processes' work, where the time goes)
    window = [c for c in cpu if 0.2 * sc.duration <= c[1] <= 0.95 * sc.duration and c[2] is not None and c[3] is not None]
    cpu_us = None
    if len(window) >= 2 and window[-1][1] > window[0][1]:
        steps = (window[-1][1] - window[0][1]) * sc.rate_hz
        wall_span = window[-1][0] - window[0][0]
        cpu_us = {"sim": (window[-1][2] - window[0][2]) / steps * 1e6,
                  "onboard": (window[-1][3] - window[0][3]) / steps * 1e6,
                  "wall": wall_span / steps * 1e6}
    late = [r for r in rss if r[0] >= 0.2 * sc.duration] or rss  # a short run may have no late sample
    result = {
        "scenario": scenario,
        "rate_hz": sc.rate_hz,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "rtf": rtf,
        "rtf_end_to_end": sc.duration / wall,
        "same_core": core if pinned else None,
        "step_us": 1e6 / (rtf * sc.rate_hz),
        "cpu_us_per_step": cpu_us,
        # steady state (after the first 20 % of the run) and the peak (start-up included)
        "sim_rss_mb": _median([r[1] for r in late if r[1] is not None]),
        "onboard_rss_mb": _median([r[2] for r in late if r[2] is not None]),
        "sim_rss_peak_mb": max((r[1] for r in rss if r[1] is not None), default=None),
        "onboard_rss_peak_mb": max((r[2] for r in rss if r[2] is not None), default=None),
        "rss": rss,
        "workdir": workdir if keep_dir else None,
    }
    if probes:
        result["blocks"] = {name: _on_vehicle_time(memprobe.read_samples(path), points)
                            for name, path in probes.items()}
    if not keep_dir:
        shutil.rmtree(workdir, ignore_errors=True)
    return result


def _on_vehicle_time(samples, points):
    """A probe's (monotonic s, blocks, RSS) samples as (vehicle time s, blocks): the vehicle time is that
    of the last ATTITUDE that had arrived by then (0 before the first).  Samples after the last ATTITUDE
    are left out: the run was over (the onboard saving its state on SIGTERM is not a leak)."""
    out, k, vehicle_t = [], 0, 0.0
    for wall, blocks, _rss in samples:
        if not points or wall > points[-1][0]:
            break
        while k < len(points) and points[k][0] <= wall:
            vehicle_t = points[k][1]
            k += 1
        out.append((vehicle_t, blocks))
    return out


def _median(values):
    values = sorted(values)
    return values[len(values) // 2] if values else None


RSS_GROWTH_MAX_MB = 5.0      # a soak fails beyond this RSS growth of either process ...
BLOCKS_PER_STEP_MAX = 0.1    # ... or this many allocated blocks more per step: one object kept every ten steps


def soak_figures(run: dict, first_minute: float = 60.0) -> dict:
    """RSS after the first simulated minute and at the end, per process, and the growth between them
    (MB); with the memory probe's samples (``run["blocks"]``), the allocated blocks likewise.

    Passes while each process's RSS grew less than RSS_GROWTH_MAX_MB and its blocks less than
    BLOCKS_PER_STEP_MAX per step between the two samples: a leak of one object per step adds a
    block per step, while the RSS first absorbs several MB of it into free memory already resident.
    """
    rows = [r for r in run["rss"] if r[1] is not None and r[2] is not None]
    after = next((r for r in rows if r[0] >= first_minute), None)
    end = rows[-1] if rows else None
    if after is None or end is None:
        return {"error": "run too short for a soak (no sample after the first minute)"}
    growth = {"sim": end[1] - after[1], "onboard": end[2] - after[2]}
    out = {
        "sim_seconds": run["sim_time_s"],
        "wall_seconds": run["wall_time_s"],
        "rss_after_first_minute_mb": {"sim": after[1], "onboard": after[2], "at_sim_s": after[0]},
        "rss_end_mb": {"sim": end[1], "onboard": end[2], "at_sim_s": end[0]},
        "growth_mb": growth,
        "pass": all(abs(g) < RSS_GROWTH_MAX_MB for g in growth.values()),
    }
    if "blocks" in run:
        rate = run.get("rate_hz", 1000.0)
        per_step, blocks_after, blocks_end = {}, {}, {}
        for name, samples in run["blocks"].items():
            first = next((b for b in samples if b[0] >= first_minute), None)
            last = samples[-1] if samples else None
            if first is None or last is None or not last[0] > first[0]:
                return {**out, "error": f"run too short for a soak: no {name} memory samples after the first minute",
                        "pass": False}
            blocks_after[name], blocks_end[name] = first, last
            per_step[name] = (last[1] - first[1]) / ((last[0] - first[0]) * rate)
        out["blocks_after_first_minute"] = blocks_after
        out["blocks_end"] = blocks_end
        out["blocks_per_step"] = per_step
        out["pass"] = out["pass"] and all(g < BLOCKS_PER_STEP_MAX for g in per_step.values())
    return out


if __name__ == "__main__":  # a quick look: python -m harness.bench.lockstep [SCENARIO] [RATE] [DURATION]
    args = sys.argv[1:]
    out = run_lockstep(args[0] if args else "case3", rate_hz=float(args[1]) if len(args) > 1 else None,
                       duration=float(args[2]) if len(args) > 2 else 20.0, same_core="--same-core" in args)
    out.pop("rss")
    print(out)
