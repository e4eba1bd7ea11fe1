"""Measuring the onboard hot path: one control cycle of ``OnboardCore``, with and without the codec.

Not an algorithm and not part of the flying process: the benchmark (``harness.bench.cli``, ``arc-bench``)
and the profiling notes use it.  ``hover_core()`` builds a core the way the node does (parameter
defaults), arms it and flies it to HOVER on synthetic samples; ``measure_step`` then times
``core.on_sensor`` alone (reference model, MRAC and its adaptation, mass RLS, allocation, motor
gains: everything of one sample, no I/O) and ``measure_cycle`` times what the node does per
HIL_SENSOR frame on the vehicle link: read the frame, decode it, step, encode
HIL_ACTUATOR_CONTROLS.  ESC_STATUS and HIL_STATE_QUATERNION arrive every 4th sample as in the
simulator (250 Hz) and are handled outside the timed section.

The samples are synthetic but shaped like a hover: level attitude at 1.5 m, accelerometer at -g,
gyro noise of 0.02 rad/s (seeded), rotor speeds from the core's own commands through the motor
gain 0.9, so every branch of a hovering, adapting, mass-learning cycle runs.

    python -m harness.bench.hot [--json] [--samples N] [--test-stand] [--profile]
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
import time
from pathlib import Path
from types import SimpleNamespace

from onboard.modes import flight_modes as flight
from onboard.airframe import load_airframe
from onboard.core import OnboardCore
from protocol import hil_codec
from protocol.params import PARAMS
from sim.vehicle_file import shipped_vehicle

G = 9.80665
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
DEFAULT_AIRFRAME = shipped_vehicle("hummingbird")


class SyntheticVehicle:
    """Deterministic HIL_SENSOR field tuples and state/ESC messages of a vehicle hovering at ``altitude``."""

    def __init__(self, n_rotors: int, seed: int = 0, altitude: float = 1.5, gyro_noise: float = 0.02,
                 motor_gain: float = 0.9) -> None:
        self.rng = random.Random(seed)
        self.n_rotors = n_rotors
        self.altitude = altitude
        self.gyro_noise = gyro_noise
        self.motor_gain = motor_gain
        self.t_us = 0

    def sensor(self) -> tuple:
        self.t_us += 1000
        g = self.rng.gauss
        s = self.gyro_noise
        return (self.t_us, g(0.0, 0.05), g(0.0, 0.05), -G + g(0.0, 0.05), g(0.0, s), g(0.0, s), g(0.0, s),
                0.216, 0.008, 0.424, 1013.25 - 0.12 * self.altitude, 0.0, self.altitude, 15.0, 0x1FFF, 0)

    def state(self):
        return SimpleNamespace(attitude_quaternion=[1.0, 0.0, 0.0, 0.0], alt=int(round(self.altitude * 1000.0)),
                               vz=0, time_usec=self.t_us)

    def esc(self, controls, max_speed: float) -> list:
        rpm = [int(round(self.motor_gain * c * max_speed * RAD_S_TO_RPM)) for c in controls[: self.n_rotors]]
        out = []
        for first in range(0, self.n_rotors, 4):
            chunk = rpm[first:first + 4] + [0] * (4 - len(rpm[first:first + 4]))
            out.append(SimpleNamespace(index=first, time_usec=self.t_us, rpm=chunk))
        return out


def _params(overrides: dict | None = None) -> dict:
    values = {p.name: p.default for p in PARAMS}
    values.update(overrides or {})
    return values


def feed(core: OnboardCore, vehicle: SyntheticVehicle, index: int) -> tuple:
    """Untimed per-sample inputs other than HIL_SENSOR (state and ESC at 250 Hz); returns the sensor tuple."""
    if index % 4 == 0:
        core.on_state(vehicle.state())
        for msg in vehicle.esc(core.controls, core.airframe.max_speed):
            core.on_esc(msg)
    return vehicle.sensor()


def hover_core(airframe_path=DEFAULT_AIRFRAME, params: dict | None = None, seed: int = 0):
    """(core, vehicle): a core armed and in HOVER at 1.5 m, MRAC adapting, mass RLS learning."""
    airframe = load_airframe(airframe_path)
    core = OnboardCore(airframe, _params(params), None, test_stand=False, auto=False)
    vehicle = SyntheticVehicle(len(airframe.rotors), seed=seed, altitude=0.0)
    core.on_sensor(feed(core, vehicle, 0))
    core.supervisor.arm(True, on_ground=True)
    core.mrac.reset_tracking()
    core.supervisor.takeoff(1.5, 0.0)
    vehicle.altitude = 1.5  # the synthetic vehicle is up at once; the setpoint ramp follows
    for i in range(1, 4000):
        core.on_sensor(feed(core, vehicle, i))
        if core.supervisor.mode == flight.HOVER:
            break
    if core.supervisor.mode != flight.HOVER:
        raise RuntimeError(f"synthetic flight did not reach HOVER (mode {core.supervisor.mode})")
    return core, vehicle


def test_stand_core(airframe_path=DEFAULT_AIRFRAME, params: dict | None = None, seed: int = 0):
    """(core, vehicle): the thesis's test stand (case3 setup), armed, the calibration manoeuvre running."""
    airframe = load_airframe(airframe_path)
    core = OnboardCore(airframe, _params({"ARC_K": 1.0, "ARC_GAMMA": 1.0, **(params or {})}), None,
                       test_stand=True, auto=True)
    vehicle = SyntheticVehicle(len(airframe.rotors), seed=seed, altitude=0.0)
    for i in range(1000):  # --auto arms at 0.5 s and starts the manoeuvre
        core.on_sensor(feed(core, vehicle, i))
    if not core.supervisor.calibrating:
        raise RuntimeError("test stand core is not calibrating")
    return core, vehicle


def _summary(samples_s: list) -> dict:
    us = sorted(x * 1e6 for x in samples_s)
    p99 = us[min(len(us) - 1, int(0.99 * len(us)))]
    return {"median": statistics.median(us), "p99": p99, "mean": statistics.fmean(us), "n": len(us)}


def measure_step(samples: int = 20000, *, test_stand: bool = False, params: dict | None = None) -> dict:
    """onboard_step_us: ``core.on_sensor`` alone, per sample (median, p99, mean in microseconds)."""
    core, vehicle = (test_stand_core if test_stand else hover_core)(params=params)
    clock = time.perf_counter
    out = []
    start = 10_000
    for i in range(start, start + samples):
        fields = feed(core, vehicle, i)
        t0 = clock()
        core.on_sensor(fields)
        out.append(clock() - t0)
    result = _summary(out)
    result["adapting"] = bool(core.adapting)
    result["mass_learning"] = bool(core.mass_learning)
    result["mode"] = core.supervisor.mode
    return result


def measure_cycle(samples: int = 20000, *, test_stand: bool = False, params: dict | None = None) -> dict:
    """onboard_cycle_us: HIL_SENSOR frame in -> FrameReader -> decode -> step -> HIL_ACTUATOR_CONTROLS out.

    The node's own steps (``OnboardNode.run``'s loop and ``_send_actuators``), without the socket.
    """
    core, vehicle = (test_stand_core if test_stand else hover_core)(params=params)
    reader = hil_codec.FrameReader()
    clock = time.perf_counter
    out = []
    seq = 0
    start = 10_000
    encode_sensor = hil_codec.encode_hil_sensor
    for i in range(start, start + samples):
        fields = feed(core, vehicle, i)
        frame = encode_sensor(i & 0xFF, 1, 51, *fields)
        t0 = clock()
        reader.feed(frame)
        for msgid, _sys, _comp, payload, _raw in reader.frames():
            if msgid == hil_codec.HIL_SENSOR_ID:
                core.on_sensor(hil_codec.decode_hil_sensor(payload))
                mode = 128 if core.supervisor.armed else 0
                reply = hil_codec.encode_hil_actuator_controls(seq, 1, 1, core.t_us, core.controls, mode, 1)
                seq = (seq + 1) & 0xFF
        out.append(clock() - t0)
    if not reply:
        raise RuntimeError("no HIL_ACTUATOR_CONTROLS was encoded")
    return _summary(out)


def profile_step(samples: int = 20000, *, test_stand: bool = False, sort: str = "tottime", limit: int = 30) -> str:
    """cProfile of ``samples`` control cycles; the report as text."""
    import cProfile
    import io
    import pstats

    core, vehicle = (test_stand_core if test_stand else hover_core)()
    inputs = []
    prof = cProfile.Profile()
    for i in range(10_000, 10_000 + samples):
        fields = feed(core, vehicle, i)
        prof.enable()
        core.on_sensor(fields)
        prof.disable()
        inputs.append(fields)
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats(sort).print_stats(limit)
    return text.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m harness.bench.hot", description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--test-stand", action="store_true", help="the case3 setup instead of a hover")
    ap.add_argument("--profile", action="store_true", help="print a cProfile of the control cycle")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.profile:
        print(profile_step(args.samples, test_stand=args.test_stand))
        return 0
    result = {"onboard_step_us": measure_step(args.samples, test_stand=args.test_stand),
              "onboard_cycle_us": measure_cycle(args.samples, test_stand=args.test_stand)}
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:18s} median {value['median']:6.2f} us  p99 {value['p99']:6.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
