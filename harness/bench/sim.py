"""Measuring the simulator's hot path: one 1 kHz physics step with motors and sensors.

``measure_sim_step`` times ``Vehicle.step`` (motors, RK4 rigid body, battery, payload events) plus
``Vehicle.sensors`` (gyro, accelerometer, magnetometer, barometer, noise drawn) for a Hummingbird
in free flight near hover, commands varying a little every step so no branch is skipped;
``measure_server_step`` adds what the simulator does around it per lockstep step (HIL_SENSOR and
the 250 Hz state/ESC frames encoded, one HIL_ACTUATOR_CONTROLS frame read), without a socket.
The whole-system benchmark is ``harness.bench.cli`` (``arc-bench``); this module knows only sim/.

    python -m harness.bench.sim [--json] [--samples N]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time

from protocol import hil_codec
from sim.server import SimServer
from sim.vehicle import Vehicle


def _summary(samples_s: list) -> dict:
    us = sorted(x * 1e6 for x in samples_s)
    return {"median": statistics.median(us), "p99": us[min(len(us) - 1, int(0.99 * len(us)))],
            "mean": statistics.fmean(us), "n": len(us)}


def hover_vehicle(vehicle: str = "hummingbird", seed: int = 0) -> Vehicle:
    """A vehicle hovering at 1.5 m with the sensor noise of a flight (0.02 rad/s gyro, 0.05 m/s^2 accel)."""
    return Vehicle(vehicle, seed=seed, hovering=True, position=(0.0, 0.0, -1.5), gyro_noise=0.02, accel_noise=0.05)


def _controls(base, k: int) -> list:
    wobble = 0.002 * math.sin(0.01 * k)
    return [base[0] + wobble, base[1] - wobble, base[2] + wobble, base[3] - wobble] + list(base[4:])


def measure_sim_step(samples: int = 20000, vehicle: str = "hummingbird") -> dict:
    """sim_step_us: Vehicle.step(controls, 1 ms) + Vehicle.sensors(), per step (median, p99, mean)."""
    v = hover_vehicle(vehicle)
    base = v.hover_controls()
    controls = [_controls(base, k) for k in range(1000)]
    clock = time.perf_counter
    out = []
    for k in range(samples):
        c = controls[k % 1000]
        t0 = clock()
        v.step(c, 0.001)
        v.sensors()
        out.append(clock() - t0)
    if not (v.position[2] < 0.0 and all(math.isfinite(x) for x in v.rates)):
        raise RuntimeError(f"benchmark vehicle left the air: {v.position}")
    return _summary(out)


def measure_server_step(samples: int = 20000, vehicle: str = "hummingbird") -> dict:
    """sim_server_step_us: read one HIL_ACTUATOR_CONTROLS frame, step, encode this sample's frames."""
    v = hover_vehicle(vehicle)
    server = SimServer(v, "tcpin:127.0.0.1:0", rate_hz=1000.0)
    base = v.hover_controls()
    frames = [hil_codec.encode_hil_actuator_controls(k & 0xFF, 1, 1, k, _controls(base, k), 128, 1) for k in range(1000)]
    clock = time.perf_counter
    out = []
    for k in range(samples):
        frame = frames[k % 1000]
        t0 = clock()
        server._handle(frame)
        server._step()
        server.sensor_frames()
        out.append(clock() - t0)
    return _summary(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m harness.bench.sim", description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    result = {"sim_step_us": measure_sim_step(args.samples), "sim_server_step_us": measure_server_step(args.samples)}
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:20s} median {value['median']:6.2f} us  p99 {value['p99']:6.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
