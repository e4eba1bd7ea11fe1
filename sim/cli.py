"""arc-sim: the simulated vehicle, speaking PX4's simulator MAVLink protocol.

    arc-sim [--vehicle FILE] [--link tcpin:127.0.0.1:4560] [--rate 1000] [--realtime]
            [--duration S] [--seed N] [--test-stand] [--no-motor-dynamics] [--gyro-noise X]
            [--truth-log FILE]
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

def resolve_vehicle(name_or_path: str) -> Path:
    """A path, or the name of a shipped vehicle file (e.g. 'hummingbird', 'hexa'); VehicleFileError if neither."""
    from sim.vehicle_file import resolve_vehicle as resolve

    return resolve(name_or_path)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-sim", description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="hummingbird", help="vehicle TOML file or shipped name (default hummingbird)")
    ap.add_argument("--link", default="tcpin:127.0.0.1:4560", help="where to listen: tcpin:HOST:PORT or udpin:HOST:PORT")
    ap.add_argument("--rate", type=float, default=1000.0, help="physics and HIL_SENSOR rate, Hz (default 1000)")
    ap.add_argument("--realtime", action="store_true", help="pace to the wall clock instead of lockstep")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    ap.add_argument("--test-stand", action="store_true",
                    help="rotational dynamics only: the vehicle on a frictionless gimbal (thesis cases I-III)")
    ap.add_argument("--no-motor-dynamics", action="store_true", help="rotors reach the commanded speed at once (thesis case I)")
    ap.add_argument("--gyro-noise", type=float, default=None, help="override the vehicle file's gyro noise, rad/s 1-sigma")
    ap.add_argument("--gyro-quantization", type=float, default=None, help="override gyro quantisation step, rad/s")
    ap.add_argument("--accel-noise", type=float, default=None, help="override accelerometer noise, m/s^2 1-sigma")
    ap.add_argument("--state-hz", type=float, default=250.0, help="HIL_STATE_QUATERNION rate (default 250)")
    ap.add_argument("--esc-hz", type=float, default=None,
                    help="ESC_STATUS rate, 0 = none (default: the vehicle file's sensors.esc_rate_hz, 250 unless set)")
    ap.add_argument("--truth-log", default=None, help="write the true state as JSON lines here (50 Hz)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from sim.server import SimServer, SimLinkError
    from sim.vehicle import Vehicle
    from sim.vehicle_file import VehicleFileError, load_vehicle

    try:
        config = load_vehicle(resolve_vehicle(args.vehicle))
    except VehicleFileError as exc:
        print(f"arc-sim: {exc}", file=sys.stderr)
        return 2
    vehicle = Vehicle(config, seed=args.seed, rotational_only=args.test_stand,
                      motor_dynamics=not args.no_motor_dynamics, gyro_noise=args.gyro_noise,
                      gyro_quantization=args.gyro_quantization, accel_noise=args.accel_noise)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        server = SimServer(vehicle, args.link, rate_hz=args.rate, lockstep=not args.realtime,
                           state_hz=args.state_hz, esc_hz=args.esc_hz, duration=args.duration,
                           truth_log=args.truth_log)
        server.run()
    except (SimLinkError, ValueError, OSError) as exc:
        print(f"arc-sim: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
