"""arc-onboard: the adaptive rate controller process.

    arc-onboard --vehicle-link tcp:127.0.0.1:4560 --gcs udpout:127.0.0.1:14550 --airframe FILE
                --state-dir DIR [--auto] [--test-stand] [--param NAME=VALUE ...] [--tlog FILE]
                [--signing-key FILE | --signing-passphrase TEXT] [--gcs-secure | --gcs-insecure]
                [--realtime] [--save-period S]
"""

from __future__ import annotations

import argparse
import signal
import sys


def known_parameter_names():
    from protocol.params import PARAMS
    return {p.name for p in PARAMS}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-onboard", description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle-link", default="tcp:127.0.0.1:4560",
                    help="the simulator/vehicle: tcp:HOST:PORT or udpout:HOST:PORT (PX4 simulator protocol)")
    ap.add_argument("--gcs", default="udpout:127.0.0.1:14550",
                    help="ground-station link: udpout:, udpin:, tcp:, tcpin: or DEVICE:BAUD; 'none' for no GCS")
    ap.add_argument("--airframe", required=True, help="vehicle or airframe TOML file (only [airframe] is read)")
    ap.add_argument("--state-dir", default=None, help="where learned estimates and parameters persist")
    ap.add_argument("--auto", action="store_true", help="arm, take off to 1.5 m, calibrate, hover, without a GCS")
    ap.add_argument("--test-stand", action="store_true",
                    help="the vehicle is on a gimbal test stand: no attitude/altitude hold, fixed thrust")
    ap.add_argument("--takeoff-alt", type=float, default=1.5, help="take-off altitude for --auto, m")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter")
    ap.add_argument("--tlog", default=None, help="record the GCS link to this tlog file")
    ap.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    key = ap.add_mutually_exclusive_group()
    key.add_argument("--signing-key", metavar="FILE", default=None,
                     help="sign the GCS link with this key (32 raw bytes or 64 hex digits)")
    key.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                     help="sign the GCS link with SHA-256(TEXT), as MAVProxy's 'signing key TEXT'")
    secure = ap.add_mutually_exclusive_group()
    secure.add_argument("--gcs-secure", dest="gcs_secure", action="store_const", const=True, default=None,
                        help="accept SETUP_SIGNING on the GCS link even if it is not serial")
    secure.add_argument("--gcs-insecure", dest="gcs_secure", action="store_const", const=False,
                        help="refuse SETUP_SIGNING even on a serial GCS link")
    ap.add_argument("--realtime", action="store_true",
                    help="the vehicle link runs in real time (not lockstep): 100 ms of silence is a failsafe")
    ap.add_argument("--save-period", type=float, default=None, metavar="S",
                    help="vehicle seconds between state saves (default 5)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from onboard.airframe import AirframeError, load_airframe
    from onboard.node.process import NodeConfig, OnboardNode
    from protocol.params import validate
    from protocol.signing import SigningError, resolve_key

    try:
        key = resolve_key(args.signing_key, args.signing_passphrase)
    except SigningError as exc:
        print(f"arc-onboard: {exc}", file=sys.stderr)
        return 2
    if args.save_period is not None and not (args.save_period > 0.0 and args.save_period < 1e6):
        print(f"arc-onboard: --save-period must be a positive number of seconds, got {args.save_period}",
              file=sys.stderr)
        return 2
    try:
        airframe = load_airframe(args.airframe)
    except (AirframeError, OSError) as exc:
        print(f"arc-onboard: {exc}", file=sys.stderr)
        return 2
    overrides = {}
    for text in args.param:
        name, sep, value = text.partition("=")
        name = name.strip().upper()
        try:
            number = float(value)
        except ValueError:
            number = float("nan")
        ok, _code, message = validate(name, number)
        if not sep or not ok:
            print(f"arc-onboard: --param {text}: {message or 'expected NAME=VALUE'}", file=sys.stderr)
            return 2
        overrides[name] = number
    config = NodeConfig(vehicle_link=args.vehicle_link, gcs=None if args.gcs == "none" else args.gcs,
                        airframe_path=args.airframe, state_dir=args.state_dir, auto=args.auto,
                        test_stand=args.test_stand, takeoff_altitude=args.takeoff_alt,
                        param_overrides=overrides, tlog=args.tlog, system_id=args.sysid, signing_key=key,
                        gcs_secure=args.gcs_secure, realtime=args.realtime)
    if args.save_period is not None:
        config.save_period = args.save_period
    try:
        node = OnboardNode(airframe, config)
    except ValueError as exc:
        print(f"arc-onboard: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        node.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
