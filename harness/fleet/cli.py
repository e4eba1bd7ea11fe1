"""arc-scenario fleet: draw N random vehicles (docs/fleet.md) and fly each through the hover scenario.

    arc-scenario fleet --count N --seed S [--jobs J] [--duration S] [--param NAME=VALUE ...] [--keep DIR] [--json] [--out FILE] [--journal FILE]
"""

from __future__ import annotations

import argparse
import json
import sys

from harness.fleet.run import HOVER_DURATION_S
from harness.scenarios.cli import parse_param


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-scenario fleet", description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, required=True, help="number of vehicles")
    ap.add_argument("--seed", type=int, default=0, help="fleet seed (vehicle i depends on seed and i only)")
    ap.add_argument("--jobs", type=int, default=1, help="flights at once (worker processes, one CPU each)")
    ap.add_argument("--duration", type=float, default=HOVER_DURATION_S,
                    help=f"simulated seconds per flight (default: the hover scenario's {HOVER_DURATION_S:g})")
    ap.add_argument("--param", action="append", type=parse_param, default=[], metavar="NAME=VALUE",
                    help="set an onboard parameter on every flight (repeatable; the defaults otherwise)")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep each vehicle's file and logs in DIR/NNN")
    ap.add_argument("--json", action="store_true", help="print one JSON object (vehicles, summary)")
    ap.add_argument("--out", default=None, metavar="FILE", help="also write the JSON object to FILE")
    ap.add_argument("--journal", default=None, metavar="FILE",
                    help="append each vehicle's object to FILE (JSON lines) as its flight ends")
    ap.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    return ap


def _pct(v, signed=False):
    if v is None:
        return "-"
    return f"{v:+.2f} %" if signed else f"{v:.2f} %"


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.count < 1 or args.jobs < 1 or not args.duration > 0:
        print("arc-scenario fleet: --count and --jobs must be >= 1 and --duration > 0", file=sys.stderr)
        return 2
    from harness.fleet.run import fly_fleet, print_progress

    try:
        fleet = fly_fleet(args.count, args.seed, jobs=args.jobs, duration=args.duration, keep_dir=args.keep,
                          journal=args.journal, params=dict(args.param), progress=None if args.quiet else print_progress)
    except (OSError, ValueError) as exc:
        print(f"arc-scenario fleet: {exc}", file=sys.stderr)
        return 1
    text = json.dumps(fleet)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    if args.json:
        print(text)
        return 0
    s = fleet["summary"]
    print(f"fleet of {s['count']} (seed {s['seed']}), {s['duration_s']:g} s hover each, "
          f"{s['wall_time_s']:.0f} s wall with {s['jobs']} job(s)")
    print(f"  {'#':>3} {'layout':<10} {'mass kg':>8} {'worst J err':>11} {'mass err':>9}  diverged  warnings")
    for v in fleet["vehicles"]:
        d = v["draw"]
        print(f"  {v['index']:>3} {d['layout']:<10} {d['mass']:>8.3f} {_pct(v['worst_inertia_error_pct']):>11} "
              f"{_pct(v['mass_error_pct'], True):>9}  {'yes' if v['diverged'] else 'no':<8}  "
              f"{'; '.join(v['warnings']) or v.get('error') or '-'}")
    frac = lambda x: "-" if x is None else f"{100 * x:.0f} %"
    print(f"  within 2 / 5 / 10 %: {frac(s['within_2pct'])} / {frac(s['within_5pct'])} / {frac(s['within_10pct'])}"
          f" (worst axis); worst inertia error {_pct(s['worst_inertia_error_pct'])}, worst mass error "
          f"{_pct(s['worst_mass_error_pct'])}, diverged {s['diverged']}, failed {s['failed']}")
    if s.get("within_2pct_commanded") is not None:
        print(f"  against the inertia the commanded torque sees (S^-1 J's diagonal without ESC, docs/fleet.md): "
              f"{frac(s['within_2pct_commanded'])} / {frac(s['within_5pct_commanded'])} within 2 / 5 %")
    print("  targets: " + ", ".join(f"{k} {'-' if v is None else 'yes' if v else 'NO'}" for k, v in s["targets"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
