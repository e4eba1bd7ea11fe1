"""arc-report: the thesis's figures and a summary table, from scenarios or recorded flights.

    arc-report [SCENARIO|FIGURE ...] [--tlog FILE ...] --out DIR [--duration S] [--seed N] [--keep DIR]
    arc-report fleet --out DIR (--from FILE | --count N --seed S)   (the random fleet, docs/fleet.md)

SCENARIO is a scenario name (case1, case3, hover, bursting, composite, mass-hover, payload, ...)
and selects every figure drawn from it; FIGURE is a thesis figure number (5.3, fig5.14).  With
neither and no --tlog, every figure.  A figure whose scenario does not exist yet is skipped and
its table rows say so.  --tlog FILE (repeatable) plots a recorded flight: a MAVProxy-format tlog
from the ground station or `arc-onboard --tlog`, read for ARC_INERTIA / ARC_RATE_LOOP / ARC_MASS
(or the NAMED_VALUE_FLOAT mirror ARC_JXX/JYY/JZZ/ARC_MASS when those are absent).
Writes DIR/*.png, DIR/summary.md and DIR/runs/RUN.json (each run's scenario JSON).

The README's figures and table:  arc-report case1 case3 hover --out docs/figures
(add bursting composite mass-hover payload products as those scenarios land).
"""

from __future__ import annotations

import argparse
import shlex
import sys


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-report", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n".join(__doc__.splitlines()[4:]))
    ap.add_argument("names", nargs="*", metavar="SCENARIO|FIGURE", help="scenarios or thesis figure numbers")
    ap.add_argument("--tlog", action="append", default=[], metavar="FILE", help="a recorded flight (repeatable)")
    ap.add_argument("--out", metavar="DIR", help="output directory (required unless --list)")
    ap.add_argument("--duration", type=float, default=None, help="override every run's simulated duration, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep each run's logs and truth log under DIR")
    ap.add_argument("--list", action="store_true", help="list the figures and their scenarios, then exit")
    return ap


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["fleet"]:
        from harness.report.fleet import main as fleet_main
        return fleet_main(argv[1:])
    args = build_parser().parse_args(argv)
    from harness.report import catalogue as C
    from harness.report.build import SelectionError, available_scenarios, build_report

    if args.list:
        available = available_scenarios()
        for spec in C.CATALOGUE:
            runs = ", ".join(r.key for r in spec.runs + spec.optional_runs)
            missing = sorted(spec.scenarios - available)
            state = "ready" if not ({r.scenario for r in spec.runs} - available) else "scenario not available"
            print(f"{spec.label:10s} {spec.slug:24s} runs: {runs:32s} {state}"
                  + (f" (missing: {', '.join(missing)})" if missing else ""))
        return 0
    if not args.out:
        print("arc-report: --out DIR is required", file=sys.stderr)
        return 2
    argv_list = list(sys.argv[1:] if argv is None else argv)
    command = "arc-report " + " ".join(shlex.quote(a) for a in argv_list)
    try:
        report = build_report(args.names, tlogs=args.tlog, out=args.out, duration=args.duration, seed=args.seed,
                              keep=args.keep, command=command,
                              log=lambda text: print(text, file=sys.stderr, flush=True))
    except SelectionError as exc:
        print(f"arc-report: {exc}", file=sys.stderr)
        return 2
    for message in report.failed:
        print(f"arc-report: {message}", file=sys.stderr)
    return 1 if report.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
