"""arc-sweep: many vehicles at once over a grid or distributions of gains, modifications, inertia and noise.

    arc-sweep CONFIG.toml --out DIR [--jobs N] [--dask ADDRESS|local] [--quiet]

The runs of a sweep are simulated in chunks of up to ``chunk`` vehicles, each chunk one vectorised
batch: the plant ``sim.batch_plant.BatchPlant`` (the simulator's test-stand dynamics) and the
controller ``onboard.control.batch_controller.BatchTestStandController`` (the onboard's MRAC with its
actuator-aware reference, modifications, allocation and motor gains) on numpy arrays of shape
(component, vehicle), coupled as over the vehicle link (ESC_STATUS at 250 Hz in whole RPM, then
HIL_SENSOR, then the controls for the next step).  Chunks run in this process, in ``--jobs N``
worker processes, or on a dask.distributed cluster (``--dask tcp://host:8786``, or ``local`` for a
LocalCluster on this machine).  The parameters of every run are drawn here, before any chunk runs,
and each chunk's gyro noise is seeded from (seed, chunk index): the results do not depend on where
or in which order the chunks ran (the tests compare a local and a dask run byte for byte).

Why here: the driver couples sim/ and onboard/, which must never import each other (see
``harness``); the plant and the controller stay in their own packages.

Config (TOML)::

    [sweep]
    vehicle = "hummingbird"   # shipped name or vehicle file
    duration = 30.0           # simulated s per run (the thesis's test-stand manoeuvre takes 22 s)
    seed = 1
    runs = 4                  # Monte-Carlo repetitions of every grid point
    chunk = 500               # vehicles per batch
    motor_dynamics = true

    [grid]                    # full factorial; any onboard parameter or plant quantity below
    ARC_GAMMA = [0.5, 1, 2, 4, 8, 16]
    ARC_DZ = [0.0, 0.005, 0.01, 0.02]

    [random]                  # drawn per run: uniform, normal, lognormal, choice
    inertia_scale = { dist = "uniform", low = 0.7, high = 1.3 }
    gyro_noise = { dist = "choice", values = [0.0, 0.02] }

    [fixed]
    ARC_MOD = 1               # dead-zone
    ARC_K = 1.0               # (ARC_MON defaults to 1 here: the monitors observe; 2 is not vectorised)

    [maps]                    # the PNG maps: fraction diverged, time to 5 % over this grid
    x = "ARC_GAMMA"
    y = "ARC_DZ"

Plant quantities: ``inertia_scale`` (all of Jxx, Jyy, Jzz), ``Jxx``, ``Jyy``, ``Jzz`` (kg m^2),
``motor_gain`` (K), ``motor_tau`` (s), ``gyro_noise`` (rad/s), ``gyro_quantization`` (rad/s).
Anything else must be a parameter of ``protocol.params`` (ARC_*), stored as the onboard stores it
(float32 for REAL32).  Output in DIR: ``runs.csv`` (one row per run: its parameters, the final
estimate and its error, time to 5 % per axis, tracking rms and max, diverged), ``summary.json``,
and with a [maps] section ``map_diverged.png`` and ``map_time_to_5pct.png``.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

PLANT_KEYS = ("inertia_scale", "Jxx", "Jyy", "Jzz", "motor_gain", "motor_tau", "gyro_noise", "gyro_quantization")
BATCH_UNIFORM = ("ARC_MOD", "ARC_PARAMS", "ARC_CTRL", "ARC_MON", "ARC_EST")   # must be the same within one batch
DIVERGE_RATE = 2.0          # rad/s tracking error: as harness.scenarios.definitions.inertia_summary
RECORD_PERIOD = 0.1         # s, the estimate history (the onboard's ARC_INERTIA rate)
TRACK_EVERY = 10            # steps between tracking-error samples
RATE_HZ = 1000.0


@dataclass
class SweepConfig:
    vehicle: str = "hummingbird"
    duration: float = 30.0
    seed: int = 0
    runs: int = 1
    chunk: int = 500
    motor_dynamics: bool = True
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    fixed: dict = field(default_factory=dict)
    maps: dict = field(default_factory=dict)

    @classmethod
    def from_toml(cls, text: str) -> "SweepConfig":
        data = tomllib.loads(text)
        unknown = set(data) - {"sweep", "grid", "random", "fixed", "maps"}
        if unknown:
            raise ValueError(f"unknown config tables: {sorted(unknown)}")
        sweep = dict(data.get("sweep", {}))
        known = {"vehicle", "duration", "seed", "runs", "chunk", "motor_dynamics"}
        if set(sweep) - known:
            raise ValueError(f"unknown [sweep] keys: {sorted(set(sweep) - known)}")
        cfg = cls(**sweep, grid=data.get("grid", {}), random=data.get("random", {}), fixed=data.get("fixed", {}),
                  maps=data.get("maps", {}))
        cfg.validate()
        return cfg

    def validate(self) -> None:
        from protocol.params import PARAMS

        names = {p.name for p in PARAMS}
        for table in (self.grid, self.random, self.fixed):
            for key in table:
                if key not in names and key not in PLANT_KEYS:
                    raise ValueError(f"{key}: neither an onboard parameter nor one of {', '.join(PLANT_KEYS)}")
        for key, values in self.grid.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"[grid] {key} must be a non-empty list")
        for key, spec in self.random.items():
            if not isinstance(spec, dict) or spec.get("dist") not in ("uniform", "normal", "lognormal", "choice"):
                raise ValueError(f"[random] {key}: dist must be uniform, normal, lognormal or choice")
        for key in BATCH_UNIFORM:
            if key in self.random:
                raise ValueError(f"{key} cannot be random (it must be the same within a batch); put it in [grid]")
        if not (self.duration > 0 and self.runs >= 1 and self.chunk >= 1):
            raise ValueError("duration > 0, runs >= 1 and chunk >= 1 are required")
        for axis in ("x", "y"):
            if axis in self.maps and self.maps[axis] not in self.grid:
                raise ValueError(f"[maps] {axis} = {self.maps[axis]!r} is not a [grid] key")


def _draw(spec: dict, rng: np.random.Generator) -> float:
    d = spec["dist"]
    if d == "uniform":
        return float(rng.uniform(spec["low"], spec["high"]))
    if d == "normal":
        return float(rng.normal(spec["mean"], spec["std"]))
    if d == "lognormal":
        return float(rng.lognormal(spec["mean"], spec["sigma"]))
    values = spec["values"]
    return values[int(rng.integers(len(values)))]


def expand(cfg: SweepConfig) -> list[dict]:
    """Every run's parameters (grid point x repetition, random draws), in a fixed order, from the seed."""
    rng = np.random.default_rng(cfg.seed)
    keys = list(cfg.grid)
    points = list(itertools.product(*(cfg.grid[k] for k in keys))) if keys else [()]
    runs = []
    for point in points:
        for rep in range(cfg.runs):
            run = {"run": len(runs), "rep": rep, **cfg.fixed, **dict(zip(keys, point))}
            for key, spec in cfg.random.items():
                run[key] = _draw(spec, rng)
            runs.append(run)
    return runs


def chunk_specs(cfg: SweepConfig, runs: list[dict]) -> list[dict]:
    """Runs grouped by the batch-uniform parameters, then cut into chunks of ``cfg.chunk``."""
    groups: dict = {}
    for run in runs:
        groups.setdefault(tuple(run.get(k) for k in BATCH_UNIFORM), []).append(run)
    specs = []
    for _key, members in groups.items():
        for start in range(0, len(members), cfg.chunk):
            index = len(specs)
            seed = int(np.random.SeedSequence([cfg.seed, index]).generate_state(1)[0])
            specs.append({"index": index, "vehicle": cfg.vehicle, "duration": cfg.duration,
                          "motor_dynamics": cfg.motor_dynamics, "seed": seed, "runs": members[start:start + cfg.chunk]})
    return specs


def _build(spec: dict):
    """(plant, controller, truth inertia (N, 3)) for a chunk spec."""
    from onboard.airframe import load_airframe
    from onboard.control.batch_controller import BatchTestStandController
    from protocol.params import PARAMS, coerce
    from sim.batch_plant import BatchPlant
    from sim.vehicle_file import resolve_vehicle
    from sim.vehicle_file import load_vehicle

    path = str(resolve_vehicle(spec["vehicle"]))
    config = load_vehicle(path)
    runs = spec["runs"]
    n = len(runs)
    base = np.array(config.inertia, dtype=float)
    inertia = np.empty((n, 3))
    for i, run in enumerate(runs):
        j = base * float(run.get("inertia_scale", 1.0))
        for axis, key in enumerate(("Jxx", "Jyy", "Jzz")):
            if key in run:
                j[axis] = float(run[key])
        inertia[i] = j
    products = np.tile(np.array(config.products, dtype=float), (n, 1))

    def column(key, default):
        return np.array([float(run.get(key, default)) for run in runs])

    plant = BatchPlant(config, n, dt=1.0 / RATE_HZ, inertia=np.hstack([inertia, products]),
                       motor_gain=column("motor_gain", config.motors.gain),
                       motor_tau=column("motor_tau", config.motors.time_constant),
                       gyro_noise=column("gyro_noise", config.sensors.gyro_noise),
                       gyro_quantization=column("gyro_quantization", config.sensors.gyro_quantization),
                       motor_dynamics=spec["motor_dynamics"], seed=spec["seed"])
    defs = {p.name: p for p in PARAMS}
    params = {}
    for name, d in defs.items():
        values = [coerce(d, run.get(name, d.default)) for run in runs]
        params[name] = values[0] if all(v == values[0] for v in values) else np.array(values, dtype=float)
    # The thesis's test-stand gains unless the sweep sets them (as the case1-3 scenarios), and the
    # drift monitor in its observing mode (ARC_MON 1) and the law's own gradient (ARC_EST 0): a
    # sweep studies the adaptation law itself, and the batch controller vectorises neither the
    # monitor's freeze (ARC_MON 2) nor the least-squares rate model (ARC_EST 1).
    for name, value in (("ARC_K", 1.0), ("ARC_GAMMA", 1.0), ("ARC_MON", 1), ("ARC_EST", 0)):
        if all(name not in run for run in runs):
            params[name] = coerce(defs[name], value)
    controller = BatchTestStandController(load_airframe(path), params, n)
    return plant, controller, inertia


def run_chunk(spec: dict) -> list[dict]:
    """Simulate one chunk (a dict from ``chunk_specs``); one result row per run, in the chunk's order."""
    from harness.scenarios.definitions import time_to_within

    plant, ctrl, truth = _build(spec)
    n = plant.n
    steps = int(round(spec["duration"] * RATE_HZ))
    record_every = int(round(RECORD_PERIOD * RATE_HZ))
    times, history = [], []
    sq = np.zeros((3, n))
    count = 0
    worst = np.zeros(n)
    with np.errstate(all="ignore"):
        for k in range(steps):
            if k % 4 == 0:
                ctrl.on_esc(plant.esc_rpm(), plant.time_us)
            ctrl.on_sensor(plant.time_us, plant.gyro())
            if k % TRACK_EVERY == 0 and ctrl.supervisor.armed:
                e = ctrl.error
                sq += e * e
                count += 1
                worst = np.fmax(worst, np.where(np.isfinite(e).all(axis=0), np.abs(e).max(axis=0), np.inf))
            plant.step(ctrl.controls)
            if (k + 1) % record_every == 0:
                times.append((k + 1) / RATE_HZ)
                history.append(ctrl.estimate[:3].copy())
    hist = np.array(history)  # (T, 3, N)
    final = ctrl.estimate[:3]
    rows = []
    for i, run in enumerate(spec["runs"]):
        est = final[:, i]
        row = dict(run)
        diverged = (not np.all(np.isfinite(est))) or not np.isfinite(worst[i]) or worst[i] > DIVERGE_RATE
        err = [100.0 * (est[a] - truth[i, a]) / truth[i, a] for a in range(3)]
        t5 = [time_to_within(times, list(hist[:, a, i]), truth[i, a], 5.0) for a in range(3)]
        rms = [math.sqrt(sq[a, i] / count) if count else float("nan") for a in range(3)]
        row.update({"chunk": spec["index"], "Jxx_true": truth[i, 0], "Jyy_true": truth[i, 1], "Jzz_true": truth[i, 2],
                    "Jxx_est": est[0], "Jyy_est": est[1], "Jzz_est": est[2],
                    "Jxx_err_pct": err[0], "Jyy_err_pct": err[1], "Jzz_err_pct": err[2],
                    "t5_x": t5[0], "t5_y": t5[1], "t5_z": t5[2],
                    "t5_max": None if diverged or any(t is None for t in t5) else max(t5),
                    "track_rms_x": rms[0], "track_rms_y": rms[1], "track_rms_z": rms[2],
                    "track_max": float(worst[i]), "diverged": bool(diverged)})
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------- execution

def _progress(total: int, quiet: bool):
    if quiet:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="run", file=sys.stderr, desc="arc-sweep")


def execute(specs: list[dict], *, jobs: int = 1, dask: str | None = None, quiet: bool = True) -> list[dict]:
    """Run every chunk (locally, in ``jobs`` processes, or on dask); rows sorted by run number."""
    bar = _progress(sum(len(s["runs"]) for s in specs), quiet)
    results: dict = {}

    def done(index, rows):
        results[index] = rows
        if bar is not None:
            bar.update(len(rows))

    try:
        if dask:
            from dask.distributed import Client, LocalCluster, as_completed

            cluster = LocalCluster(n_workers=max(1, jobs), threads_per_worker=1, processes=True,
                                   dashboard_address=None) if dask == "local" else None
            client = Client(cluster if cluster is not None else dask)
            try:
                futures = client.map(run_chunk, specs, pure=False)
                index_of = {f.key: s["index"] for f, s in zip(futures, specs)}
                for future in as_completed(futures):
                    done(index_of[future.key], future.result())
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
        elif jobs > 1:
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(run_chunk, s): s["index"] for s in specs}
                for future in as_completed(futures):
                    done(futures[future], future.result())
        else:
            for s in specs:
                done(s["index"], run_chunk(s))
    finally:
        if bar is not None:
            bar.close()
    rows = [row for index in sorted(results) for row in results[index]]
    return sorted(rows, key=lambda r: r["run"])


def write_csv(rows: list[dict], path: Path) -> None:
    keys = []
    for row in rows:
        for k in row:
            if k not in keys:
                keys.append(k)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in keys})


def grid_maps(rows: list[dict], x: str, y: str) -> dict:
    """Per (x, y) cell: fraction diverged and median of the slowest axis's time to 5 % (None if none got there)."""
    xs = sorted({r[x] for r in rows})
    ys = sorted({r[y] for r in rows})
    diverged = np.full((len(ys), len(xs)), np.nan)
    t5 = np.full((len(ys), len(xs)), np.nan)
    for iy, vy in enumerate(ys):
        for ix, vx in enumerate(xs):
            cell = [r for r in rows if r[x] == vx and r[y] == vy]
            if not cell:
                continue
            diverged[iy, ix] = sum(r["diverged"] for r in cell) / len(cell)
            times = [r["t5_max"] for r in cell if r["t5_max"] is not None]
            if times:
                t5[iy, ix] = float(np.median(times))
    return {"x": x, "y": y, "xs": xs, "ys": ys, "fraction_diverged": diverged, "median_time_to_5pct": t5}


def plot_maps(maps: dict, out: Path) -> list[str]:
    """map_diverged.png and map_time_to_5pct.png (matplotlib, headless)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for key, name, title, cmap, unit in (
            ("fraction_diverged", "map_diverged.png", "fraction diverged", "Reds", ""),
            ("median_time_to_5pct", "map_time_to_5pct.png", "median time to 5 % (slowest axis)", "viridis_r", "s")):
        data = maps[key]
        fig, ax = plt.subplots(figsize=(1.2 + 0.9 * len(maps["xs"]), 1.2 + 0.7 * len(maps["ys"])))
        im = ax.imshow(data, origin="lower", cmap=cmap, aspect="auto",
                       vmin=0.0 if key == "fraction_diverged" else None, vmax=1.0 if key == "fraction_diverged" else None)
        ax.set_xticks(range(len(maps["xs"])), [f"{v:g}" for v in maps["xs"]])
        ax.set_yticks(range(len(maps["ys"])), [f"{v:g}" for v in maps["ys"]])
        ax.set_xlabel(maps["x"])
        ax.set_ylabel(maps["y"])
        ax.set_title(title)
        for iy in range(data.shape[0]):
            for ix in range(data.shape[1]):
                v = data[iy, ix]
                text = "-" if not np.isfinite(v) else (f"{v:.2f}" if key == "fraction_diverged" else f"{v:.1f}")
                ax.text(ix, iy, text, ha="center", va="center", fontsize=8,
                        color="black" if not np.isfinite(v) or key != "fraction_diverged" or v < 0.6 else "white")
        fig.colorbar(im, ax=ax, label=unit or None)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)
    return written


def sweep(cfg: SweepConfig, out: Path, *, jobs: int = 1, dask: str | None = None, quiet: bool = True) -> dict:
    """Run a sweep and write its outputs to ``out``; returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    runs = expand(cfg)
    specs = chunk_specs(cfg, runs)
    started = time.monotonic()
    rows = execute(specs, jobs=jobs, dask=dask, quiet=quiet)
    wall = time.monotonic() - started
    write_csv(rows, out / "runs.csv")
    steps = len(rows) * int(round(cfg.duration * RATE_HZ))
    summary = {"runs": len(rows), "chunks": len(specs), "wall_s": wall, "vehicle_steps_per_s": steps / wall,
               "diverged": sum(r["diverged"] for r in rows), "outputs": ["runs.csv"]}
    if cfg.maps.get("x") and cfg.maps.get("y"):
        maps = grid_maps(rows, cfg.maps["x"], cfg.maps["y"])
        summary["map"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in maps.items()}
        try:
            summary["outputs"] += plot_maps(maps, out)
        except ImportError as exc:
            summary["maps_note"] = f"no PNG maps: {exc} (install matplotlib)"
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    summary["outputs"].append("summary.json")
    return summary


def measure_batch(n_vehicles: int = 1000, steps: int = 2000, vehicle: str = "hummingbird") -> dict:
    """batch_vehicle_steps_per_s: one batch of ``n_vehicles`` (case3 setup: PT1 motors, 0.02 rad/s gyro noise,
    a spread of Gamma), plant + controller + the link's ESC quantisation, wall clock, in this process."""
    spec = {"index": 0, "vehicle": vehicle, "duration": steps / RATE_HZ, "motor_dynamics": True, "seed": 1,
            "runs": [{"run": i, "ARC_GAMMA": 0.5 + 4.0 * i / max(1, n_vehicles - 1), "gyro_noise": 0.02}
                     for i in range(n_vehicles)]}
    plant, ctrl, _truth = _build(spec)
    for k in range(200):  # warm-up past the arming at 0.5 s is not needed: the cost is the same
        if k % 4 == 0:
            ctrl.on_esc(plant.esc_rpm(), plant.time_us)
        ctrl.on_sensor(plant.time_us, plant.gyro())
        plant.step(ctrl.controls)
    clock = time.perf_counter
    cpu = time.process_time
    t0, c0 = clock(), cpu()
    for k in range(steps):
        if k % 4 == 0:
            ctrl.on_esc(plant.esc_rpm(), plant.time_us)
        ctrl.on_sensor(plant.time_us, plant.gyro())
        plant.step(ctrl.controls)
    wall, cpu_s = clock() - t0, cpu() - c0
    return {"vehicle_steps_per_s": n_vehicles * steps / wall, "vehicles": n_vehicles, "steps": steps,
            "us_per_step": wall / steps * 1e6, "cpu_vehicle_steps_per_s": n_vehicles * steps / cpu_s if cpu_s > 0 else None}


def _measure_half(args):
    return measure_batch(*args)


def measure_batch_parallel(n_vehicles: int = 1000, steps: int = 2000, jobs: int = 2) -> dict:
    """The same 1000 vehicles as ``jobs`` concurrent batches of n/jobs (arc-sweep --jobs): aggregate throughput."""
    from concurrent.futures import ProcessPoolExecutor

    share = n_vehicles // jobs
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        parts = list(pool.map(_measure_half, [(share, steps)] * jobs))
    slowest = max(p["us_per_step"] for p in parts) * 1e-6 * steps
    return {"vehicle_steps_per_s": share * jobs * steps / slowest, "jobs": jobs, "vehicles": share * jobs,
            "steps": steps, "per_process": [p["vehicle_steps_per_s"] for p in parts]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="arc-sweep", description=__doc__.splitlines()[0])
    ap.add_argument("config", help="sweep description (TOML, see the module docstring)")
    ap.add_argument("--out", required=True, help="output directory (runs.csv, summary.json, map_*.png)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (or LocalCluster workers with --dask local)")
    ap.add_argument("--dask", default=None, metavar="ADDRESS|local", help="run the chunks on a dask.distributed cluster")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    try:
        cfg = SweepConfig.from_toml(Path(args.config).read_text())
    except (OSError, ValueError, tomllib.TOMLDecodeError, TypeError) as exc:
        print(f"arc-sweep: {args.config}: {exc}", file=sys.stderr)
        return 2
    from sim.vehicle_file import VehicleFileError, load_vehicle

    try:  # the vehicle is refused here, not in every chunk's worker
        load_vehicle(cfg.vehicle)
    except VehicleFileError as exc:
        print(f"arc-sweep: {args.config}: sweep.vehicle: {exc}", file=sys.stderr)
        return 2
    try:
        summary = sweep(cfg, Path(args.out), jobs=max(1, args.jobs), dask=args.dask, quiet=args.quiet)
    except ImportError as exc:
        print(f"arc-sweep: {exc} (pip install 'dask[distributed]' for --dask)", file=sys.stderr)
        return 2
    print(f"arc-sweep: {summary['runs']} runs in {summary['chunks']} chunks, {summary['wall_s']:.1f} s "
          f"({summary['vehicle_steps_per_s']:.3g} vehicle-steps/s), {summary['diverged']} diverged; "
          f"wrote {', '.join(summary['outputs'])} to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
