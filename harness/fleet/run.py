"""Fly a drawn fleet: every vehicle through the hover scenario's two-process MAVLink loop, J at once.

Each vehicle's file is written to a work directory and flown as ``arc-scenario hover --vehicle
FILE`` flies it (harness.scenarios.run.run_scenario, default parameters): the simulator reads the
whole file, the onboard only its [airframe] table. With ``jobs`` > 1 the vehicles are flown by
worker processes, each kept to one CPU of its own (the lockstep pair of a flight then shares that
CPU: the hand-over between the two processes stays on one core, and two flights do not compete
for the same one).
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import os
import resource
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from harness.fleet.draw import GRAVITY, draw_vehicle
from harness.fleet.summary import failed_entry, fleet_summary, monitor_warnings, vehicle_entry
from harness.scenarios.definitions import SCENARIOS

HOVER_DURATION_S = SCENARIOS["hover"].duration


def truth_figures(config) -> tuple[list[float] | None, float]:
    """(damping_true, motor_tau_true) of a loaded vehicle: the rotors' rate damping (D_x, D_y, D_z)
    N m s about the CoM at the level-hover rotor speeds (sim/aero.py's ``Aero.damping``; None
    without aerodynamics), and the mean of the motors' time constants (s)."""
    from sim.aero import Aero
    from sim.airframe import allocation_matrix
    import numpy as np

    motors = config.motors
    taus = motors.time_constants or (motors.time_constant,) * len(config.airframe.rotors)
    tau = sum(taus) / len(taus)
    aero = config.aero
    if aero is None or not aero.enabled:
        return None, tau
    af = config.airframe
    a = allocation_matrix(af.rotors, af.kn, af.km, config.com)
    n2, *_ = np.linalg.lstsq(a, np.array([0.0, 0.0, 0.0, config.mass * GRAVITY]), rcond=None)
    speeds = [math.sqrt(max(float(v), 0.0)) for v in n2]
    model = Aero(af.rotors, rotor_drag=aero.rotor_drag, inflow_thrust=aero.inflow_thrust, flapping=aero.flapping,
                 rotor_radius=aero.rotor_radius, kn=af.kn, com=config.com)
    return list(model.damping(speeds)), tau


def commanded_inertia(config, esc: bool) -> list[float]:
    """Per axis, the inertia the commanded torque sees: the diagonal of M = S^-1 J, J the full
    tensor (products included) and S = (A diag(K_i^2) A^+) restricted to the torques, the torque
    the rotors deliver per unit of the torque the onboard commands (A the rotors' allocation
    matrix, K_i the motors' gains).  The body obeys J w' = S tau_cmd (+ rate terms), so the rates
    determine M w' = tau_cmd: with unequal gains S has large off-diagonal entries (a yaw command is
    a large differential thrust, and a 5 % gain spread makes a share of it roll or pitch torque),
    and M's diagonal is not J_ii / S_ii.  With ESC telemetry the onboard divides the gains out:
    S = I and M = J.  Without it the gains, and so the physical J, are in no measurement."""
    import numpy as np
    from sim.airframe import allocation_matrix

    tensor = np.array(config.inertia_tensor(), dtype=float)
    if esc:
        return [float(tensor[i, i]) for i in range(3)]
    n = len(config.airframe.rotors)
    gains = config.motors.gains or (config.motors.gain,) * n
    af = config.airframe
    a = allocation_matrix(af.rotors, af.kn, af.km)
    s = (a @ np.diag(np.square(np.asarray(gains, dtype=float))) @ np.linalg.pinv(a))[:3, :3]
    m = np.linalg.solve(s, tensor)
    return [float(m[i, i]) for i in range(3)]


def fly_vehicle(seed: int, index: int, duration: float = HOVER_DURATION_S, keep_dir: str | None = None,
                wall_timeout: float = 900.0, params: dict | None = None) -> dict:
    """Draw vehicle ``index`` of fleet ``seed``, fly the hover scenario with it, return its entry.
    ``params``: onboard parameters set on every flight (the defaults otherwise)."""
    from harness.scenarios.run import run_scenario
    from sim.vehicle_file import load_vehicle_text

    vehicle = draw_vehicle(seed, index)
    config = load_vehicle_text(vehicle.text, source=vehicle.draw["name"])
    damping_true, tau_true = truth_figures(config)
    workdir = Path(keep_dir) / f"{index:03d}" if keep_dir else Path(tempfile.mkdtemp(prefix="arc-fleet-"))
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / f"{vehicle.draw['name']}.toml"
    path.write_text(vehicle.text)
    cpu_before = _children_cpu_s()
    try:
        result = run_scenario("hover", vehicle=str(path), seed=seed * 1000 + index, duration=duration,
                              params=params, wall_timeout=wall_timeout, keep_dir=str(workdir / "run"))
    except (RuntimeError, TimeoutError, OSError, ValueError) as exc:
        return failed_entry(vehicle.draw, str(exc), damping_true=damping_true, motor_tau_true=tau_true)
    finally:
        if not keep_dir:
            shutil.rmtree(workdir, ignore_errors=True)
    telemetry = result["_telemetry"]
    warnings = monitor_warnings(telemetry.monitor_t, telemetry.monitor_flags, result["sim_time_s"])
    public = {k: v for k, v in result.items() if not k.startswith("_")}
    entry = vehicle_entry(vehicle.draw, public, damping_true=damping_true, motor_tau_true=tau_true,
                          warnings=warnings, commanded_inertia=commanded_inertia(config, bool(vehicle.draw.get("esc"))))
    entry["cpu_time_s"] = _children_cpu_s() - cpu_before
    return entry


def _children_cpu_s() -> float:
    """User + system CPU seconds of the finished child processes (the flights' sim and onboard)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


@contextlib.contextmanager
def _bytecode_cache():
    """With PYTHONDONTWRITEBYTECODE set, every flight's two processes would compile their sources
    again (about 1 s of CPU each, measured): give the fleet's processes a bytecode cache of their
    own in a temporary directory (PYTHONPYCACHEPREFIX, nothing written next to the sources),
    removed when the fleet is done."""
    if not os.environ.get("PYTHONDONTWRITEBYTECODE") or os.environ.get("PYTHONPYCACHEPREFIX"):
        yield
        return
    cache = tempfile.mkdtemp(prefix="arc-fleet-pyc-")
    saved = os.environ.pop("PYTHONDONTWRITEBYTECODE")
    os.environ["PYTHONPYCACHEPREFIX"] = cache
    try:
        yield
    finally:
        os.environ["PYTHONDONTWRITEBYTECODE"] = saved
        os.environ.pop("PYTHONPYCACHEPREFIX", None)
        shutil.rmtree(cache, ignore_errors=True)


def _pin_worker(cpus) -> None:
    """Keep this worker (and the flights it starts) on the next CPU of the shared queue."""
    try:
        cpu = cpus.get_nowait()
        os.sched_setaffinity(0, {cpu})
    except Exception:  # no affinity on this platform, or more workers than CPUs: run unpinned
        pass


def fly_fleet(count: int, seed: int, *, jobs: int = 1, duration: float = HOVER_DURATION_S,
              keep_dir: str | None = None, progress=None, journal: str | None = None,
              params: dict | None = None) -> dict:
    """Fly ``count`` vehicles of fleet ``seed`` with ``jobs`` flights at once; the fleet JSON object
    (``vehicles`` in index order, ``summary``), with the wall time of the whole fleet.

    ``journal``: a file each vehicle's object is appended to as one JSON line the moment its
    flight is done, so that a fleet stopped half-way keeps what it flew (``read_journal``)."""
    if count < 1:
        raise ValueError(f"--count must be >= 1, got {count}")
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    started = time.monotonic()
    entries = []

    journal_file = open(journal, "a", encoding="utf-8") if journal else None

    def done(entry):
        entries.append(entry)
        if journal_file is not None:
            journal_file.write(json.dumps(entry) + "\n")
            journal_file.flush()
        if progress is not None:
            progress(entry, len(entries), count)

    try:
        with _bytecode_cache():
            _fly_all(count, seed, jobs, duration, keep_dir, done, params)
    finally:
        if journal_file is not None:
            journal_file.close()
    entries.sort(key=lambda e: e["index"])
    summary = fleet_summary(entries)
    cpu = [e.get("cpu_time_s") for e in entries if e.get("cpu_time_s") is not None]
    summary.update({"seed": seed, "jobs": jobs, "duration_s": duration, "params": dict(params or {}),
                    "wall_time_s": time.monotonic() - started,
                    "cpu_time_s": sum(cpu), "cpu_time_per_vehicle_s": sum(cpu) / len(cpu) if cpu else None})
    return {"vehicles": entries, "summary": summary}


def read_journal(text: str) -> dict:
    """The fleet object of a journal's lines (the vehicles flown so far, the summary of those);
    ValueError naming the line that is not a vehicle object."""
    entries = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except ValueError as exc:
            raise ValueError(f"line {number}: not JSON ({exc})") from None
        if not isinstance(entry, dict) or "draw" not in entry:
            raise ValueError(f"line {number}: not a vehicle object")
        entries.append(entry)
    entries.sort(key=lambda e: e["index"])
    return {"vehicles": entries, "summary": fleet_summary(entries)}


def _fly_all(count, seed, jobs, duration, keep_dir, done, params=None) -> None:
    if jobs == 1:
        for i in range(count):
            done(fly_vehicle(seed, i, duration, keep_dir, params=params))
    else:
        ctx = multiprocessing.get_context("spawn")
        cpus = ctx.Queue()
        try:
            allowed = sorted(os.sched_getaffinity(0))
        except AttributeError:
            allowed = []
        for k in range(jobs):
            if allowed:
                cpus.put(allowed[k % len(allowed)])
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_pin_worker,
                                 initargs=(cpus,)) as pool:
            futures = [pool.submit(fly_vehicle, seed, i, duration, keep_dir, params=params) for i in range(count)]
            for future in as_completed(futures):
                done(future.result())


def print_progress(entry, n_done: int, count: int, stream=sys.stderr) -> None:
    worst = entry["worst_inertia_error_pct"]
    mass = entry["mass_error_pct"]
    print(f"[{n_done}/{count}] {entry['name']}: worst inertia error "
          f"{'-' if worst is None else f'{worst:.2f} %'}, mass "
          f"{'-' if mass is None else f'{mass:+.2f} %'}"
          f"{', DIVERGED' if entry['diverged'] else ''}{', ' + entry['error'] if entry.get('error') else ''}"
          f"{', warnings: ' + '; '.join(entry['warnings']) if entry['warnings'] else ''}", file=stream, flush=True)
