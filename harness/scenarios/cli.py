"""arc-scenario: run a named scenario (sim + onboard, two processes, lockstep) and print its figures.

    arc-scenario NAME [--vehicle FILE] [--param NAME=VALUE ...] [--seed N] [--duration S] [--json]
                 [--record-log FILE.ulg|FILE.bin|FILE.tlog [--log-rate HZ]]
    arc-scenario fleet --count N --seed S [--jobs J] [--json]     (random vehicles, docs/fleet.md)
"""

from __future__ import annotations

import argparse
import json
import sys

from harness.scenarios.definitions import SCENARIOS


def parse_param(text: str):
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        number = float(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from exc
    return name.strip().upper(), number


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-scenario", description=__doc__.splitlines()[0])
    ap.add_argument("name", choices=sorted(SCENARIOS), help="scenario (or: fleet --count N --seed S, see docs/fleet.md)")
    ap.add_argument("--vehicle", default=None, help="vehicle TOML file or shipped name")
    ap.add_argument("--param", action="append", type=parse_param, default=[], metavar="NAME=VALUE",
                    help="set an onboard parameter (repeatable)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None, help="override the scenario's simulated duration, s")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep logs and the truth log in DIR")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--record-log", default=None, metavar="FILE.ulg|FILE.bin|FILE.tlog",
                    help="fly the scenario in this process and write the log an autopilot would (PX4 ULog, "
                         "ArduPilot DataFlash or tlog, by extension) instead of the two-process run")
    ap.add_argument("--log-rate", type=float, default=250.0, metavar="HZ",
                    help="rate of the recorded log, dividing the sensor rate (default 250)")
    return ap


def _fmt(values, unit="", digits=3):
    return "[" + ", ".join("-" if v is None else f"{v:.{digits}g}{unit}" for v in values) + "]"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["fleet"]:
        from harness.fleet.cli import main as fleet_main
        return fleet_main(argv[1:])
    args = build_parser().parse_args(argv)
    from protocol.params import PARAMS  # the parameter table is shared through protocol/
    known = {p.name for p in PARAMS}
    unknown = [n for n, _ in args.param if n not in known]
    if unknown:
        print(f"arc-scenario: unknown parameter(s): {', '.join(unknown)}", file=sys.stderr)
        return 2
    from harness.scenarios.run import run_scenario
    from sim.vehicle_file import VehicleFileError, load_vehicle

    try:  # a vehicle file is refused here, before any process starts
        load_vehicle(args.vehicle or SCENARIOS[args.name].vehicle)
    except VehicleFileError as exc:
        print(f"arc-scenario: {exc}", file=sys.stderr)
        return 2
    if args.record_log:
        from harness.logwrite import record_log
        try:
            summary = record_log(args.name, args.record_log, args.log_rate, vehicle=args.vehicle,
                                 params=dict(args.param), seed=args.seed, duration=args.duration)
        except (ValueError, OSError) as exc:
            print(f"arc-scenario: {exc}", file=sys.stderr)
            return 2
        print(json.dumps(summary) if args.json else f"{summary['scenario']}: {summary['sim_time_s']:.1f} s of "
              f"{summary['vehicle']} at {args.log_rate:g} Hz, {summary['messages']} messages in {args.record_log}")
        return 0
    try:
        result = run_scenario(args.name, vehicle=args.vehicle, params=dict(args.param), seed=args.seed,
                              duration=args.duration, keep_dir=args.keep)
    except (RuntimeError, TimeoutError, OSError, ValueError) as exc:  # a process failed or a run went wrong
        print(f"arc-scenario: {exc}", file=sys.stderr)
        return 1
    public = {k: v for k, v in result.items() if not k.startswith("_")}
    if args.json:
        print(json.dumps(public))
        return 0
    print(f"{public['scenario']}: {public['description']}")
    print(f"  vehicle {public['vehicle']}, {public['sim_time_s']:.1f} s simulated in {public['wall_time_s']:.1f} s "
          f"({public['transport']}, {public['rate_hz']:.0f} Hz)")
    print(f"  inertia true      {_fmt(public['inertia_true'])} kg m^2")
    print(f"  inertia estimate  {_fmt(public['inertia_estimate'])} kg m^2")
    print(f"  error             {_fmt(public['inertia_error_pct'], ' %')}")
    print(f"  time to 5 %       {_fmt(public['time_to_5pct_s'], ' s')}")
    print(f"  tracking rms      {_fmt(public['tracking_rms'], ' rad/s')}")
    print(f"  diverged          {public['diverged']}")
    if "mass_true" in public:
        t1 = public["mass_time_to_1pct_s"]
        print(f"  mass              {public['mass_estimate']:.4g} kg (true {public['mass_true']:.4g} kg, "
              f"{public['mass_error_pct']:+.2f} %), within 1 % "
              f"{'never' if t1 is None else f'{t1:.2f} s'} after lift-off"
              f"{', FLAGGED implausible' if public['mass_flagged'] else ''}")
    if "payload_reconverge_s" in public:
        print(f"  payload events    back within 1 % after {_fmt(public['payload_reconverge_s'], ' s')}, "
              f"altitude error {_fmt(public['payload_altitude_error_m'], ' m')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
