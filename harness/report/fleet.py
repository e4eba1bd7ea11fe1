"""arc-report fleet: the random fleet's errors against what was drawn, as PNGs and a markdown table.

    arc-report fleet --out DIR (--from FILE | --count N [--seed S] [--jobs J] [--duration S])

--from reads the JSON object of `arc-scenario fleet --json` (or its --out file), or the JSON
lines of its --journal (a FILE.jsonl: the vehicles flown so far); without it the fleet is flown
first. Writes DIR/fleet_<quantity>.png (the worst diagonal inertia error of each
vehicle against its mass, motor time constant, gyro noise, ESC telemetry, layout and rotor radius,
the aerodynamics' scale), DIR/fleet.md (the summary and one row per vehicle) and DIR/fleet.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from harness.fleet.draw import LAYOUTS

# (file stem, axis label, the drawn value, log x axis)
QUANTITIES = (
    ("mass", "mass m [kg]", lambda d: d["mass"], True),
    ("motor_tau", "motor time constant T [ms]", lambda d: 1e3 * d["motor_tau"], True),
    ("gyro_noise", "gyro noise [rad/s, 1-sigma]", lambda d: d["gyro_noise"], False),
    ("rotor_radius", "rotor radius R [m] (aerodynamics scale)", lambda d: d["rotor_radius"], True),
    ("com_offset", "CoM offset [% of the arm]", lambda d: d["com_offset_pct_of_arm"], False),
    ("motor_gain", "motor gain K", lambda d: d["motor_gain"], False),
)
CATEGORIES = (
    ("layout", "layout", lambda d: d["layout"], LAYOUTS),
    ("esc", "ESC telemetry", lambda d: "on" if d["esc"] else "off", ("on", "off")),
)


def _error(v):
    """The worst diagonal inertia error (%) of a vehicle, None if it has none (failed or diverged)."""
    return None if v["diverged"] else v["worst_inertia_error_pct"]


def _limit_lines(ax):
    for pct, style in ((2.0, ":"), (5.0, "--")):
        ax.axhline(pct, color="black", linestyle=style, linewidth=0.8, label=f"{pct:g} %")


def fleet_figures(fleet: dict) -> dict:
    """{stem: matplotlib Figure}: the worst-axis inertia error against each drawn quantity; a failed
    or diverged vehicle is drawn as a red cross at the top of its panel."""
    from harness.report import figures as F

    plt = F.plt
    vehicles = fleet["vehicles"]
    known = [e for e in (_error(v) for v in vehicles) if e is not None]
    top = max(known + [5.0]) * 1.15
    out = {}
    for stem, label, value, log_x in QUANTITIES:
        fig, ax = plt.subplots(figsize=(F.WIDTH, 3.6))
        for esc, colour in ((True, "tab:blue"), (False, "tab:orange")):
            pts = [(value(v["draw"]), _error(v)) for v in vehicles if bool(v["draw"]["esc"]) == esc]
            ok = [(x, y) for x, y in pts if y is not None]
            ax.scatter([x for x, _ in ok], [y for _, y in ok], s=18, color=colour,
                       label=f"ESC telemetry {'on' if esc else 'off'}")
            bad = [x for x, y in pts if y is None]
            if bad:
                ax.scatter(bad, [top] * len(bad), marker="x", color="tab:red", label="diverged / failed")
        if log_x:
            from matplotlib.ticker import FuncFormatter

            ax.set_xscale("log")
            ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
            # label the minor ticks at 2 and 5 times a power of ten only
            ax.xaxis.set_minor_formatter(FuncFormatter(
                lambda x, _: f"{x:g}" if f"{x:.0e}"[0] in "25" else ""))
        _limit_lines(ax)
        ax.set_xlabel(label)
        ax.set_ylabel("worst |J error| [%]")
        ax.set_ylim(0.0, top * 1.05)
        ax.set_title(f"Inertia error against {label.split(' [')[0]}")
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        out[f"fleet_{stem}"] = fig
    for stem, label, value, cats in CATEGORIES:
        fig, ax = plt.subplots(figsize=(F.WIDTH, 3.6))
        for k, cat in enumerate(cats):
            ys = [_error(v) for v in vehicles if value(v["draw"]) == cat]
            ok = [y for y in ys if y is not None]
            # a small deterministic spread so that equal errors do not hide each other
            ax.scatter([k + 0.3 * ((i * 0.618) % 1.0 - 0.5) for i in range(len(ok))], ok, s=18, color="tab:blue")
            bad = len(ys) - len(ok)
            if bad:
                ax.scatter([k] * bad, [top] * bad, marker="x", color="tab:red")
        ax.set_xticks(range(len(cats)), [f"{c} ({sum(1 for v in vehicles if value(v['draw']) == c)})" for c in cats])
        _limit_lines(ax)
        ax.set_xlabel(label)
        ax.set_ylabel("worst |J error| [%]")
        ax.set_ylim(0.0, top * 1.05)
        ax.set_title(f"Inertia error by {label}")
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        out[f"fleet_{stem}"] = fig
    out["fleet_mass_error_gain"] = _mass_error_figure(vehicles)
    return out


def _mass_error_figure(vehicles):
    """The mass error against the motor gain: without ESC telemetry the onboard cannot tell the
    gain from the mass (the thrust is kn K^2 n_cmd^2, only K^2 / m shows in the acceleration), so
    its estimate is m / K^2 there: the dashed line, 100 (1 / K^2 - 1)."""
    from harness.report import figures as F

    fig, ax = F.plt.subplots(figsize=(F.WIDTH, 3.6))
    for esc, colour in ((True, "tab:blue"), (False, "tab:orange")):
        pts = [(v["draw"]["motor_gain"], v["mass_error_pct"]) for v in vehicles
               if bool(v["draw"]["esc"]) == esc and v["mass_error_pct"] is not None]
        ax.scatter([x for x, _ in pts], [y for _, y in pts], s=18, color=colour,
                   label=f"ESC telemetry {'on' if esc else 'off'}")
    ks = [0.78 + 0.005 * i for i in range(67)]
    ax.plot(ks, [100.0 * (1.0 / (k * k) - 1.0) for k in ks], color="black", linestyle="--", linewidth=0.8,
            label="100 (1/K^2 - 1)")
    ax.axhspan(-1.0, 1.0, color="tab:green", alpha=0.15, label="within 1 %")
    ax.set_xlabel("motor gain K")
    ax.set_ylabel("mass error [%]")
    ax.set_title("Mass error against the motor gain")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def _f(x, fmt="{:.2f}", none="-"):
    return none if x is None else fmt.format(x)


def _worst(values):
    values = [abs(x) for x in (values or []) if x is not None]
    return max(values) if values else None


def fleet_markdown(fleet: dict, images=()) -> str:
    """The summary and one row per vehicle, as markdown."""
    s = fleet["summary"]
    frac = lambda x: "-" if x is None else f"{100.0 * x:.0f} %"
    lines = [f"# Random fleet: {s['count']} vehicles, seed {s.get('seed', '-')}", ""]
    if "wall_time_s" in s:
        lines += [f"{s.get('duration_s', '-')} s hover each, {s['wall_time_s']:.0f} s of wall time with "
                  f"{s.get('jobs', '-')} job(s).", ""]
    lines += ["| figure | value |", "|---|---|",
              f"| within 2 % (worst diagonal element) | {frac(s['within_2pct'])} |",
              f"| within 5 % | {frac(s['within_5pct'])} |",
              f"| within 10 % | {frac(s['within_10pct'])} |",
              f"| worst inertia error | {_f(s['worst_inertia_error_pct'])} % |",
              f"| worst mass error | {_f(s['worst_mass_error_pct'])} % |",
              f"| diverged | {s['diverged']} |"]
    for name, ok in s.get("targets", {}).items():
        lines.append(f"| target {name.replace('_', ' ')} | {'-' if ok is None else 'met' if ok else 'NOT met'} |")
    lines += ["", "| # | layout | m kg | T ms | ESC Hz | gyro rad/s | R m | J err % (x, y, z) | mass err % "
              "| T err % | D err % (worst) | track rms rad/s (worst) | diverged | warnings |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for v in fleet["vehicles"]:
        d = v["draw"]
        jerr = ", ".join(_f(e, "{:+.2f}") for e in (v["inertia_error_pct"] or []))
        lines.append(
            f"| {v['index']} | {d['layout']} | {d['mass']:.3f} | {1e3 * d['motor_tau']:.0f} | "
            f"{d['esc_rate_hz']:.0f} | {d['gyro_noise']:.4f} | {d['rotor_radius']:.3f} | {jerr or '-'} | "
            f"{_f(v['mass_error_pct'], '{:+.2f}')} | {_f(v.get('motor_tau_error_pct'), '{:+.1f}')} | "
            f"{_f(_worst(v.get('damping_error_pct')), '{:.1f}')} | {_f(_worst(v['tracking_rms']), '{:.4f}')} | "
            f"{'yes' if v['diverged'] else 'no'} | {'; '.join(v['warnings']) or v.get('error') or '-'} |")
    if images:
        lines += [""] + [f"![{stem}]({stem}.png)" for stem in images]
    return "\n".join(lines) + "\n"


def write_fleet_report(fleet: dict, out) -> list[Path]:
    """Write the PNGs, fleet.md and fleet.json into ``out``; the paths written."""
    from harness.report import figures as F

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    figs = fleet_figures(fleet)
    for stem, fig in figs.items():
        path = out / f"{stem}.png"
        F.save(fig, path)
        F.plt.close(fig)
        written.append(path)
    (out / "fleet.md").write_text(fleet_markdown(fleet, images=list(figs)), encoding="utf-8")
    (out / "fleet.json").write_text(json.dumps(fleet) + "\n", encoding="utf-8")
    return written + [out / "fleet.md", out / "fleet.json"]


def check_fleet(fleet) -> None:
    """Refuse a document that is not a fleet object (a clear error, not a traceback later)."""
    if not isinstance(fleet, dict) or not isinstance(fleet.get("vehicles"), list) or "summary" not in fleet:
        raise ValueError("not a fleet object: expected {\"vehicles\": [...], \"summary\": {...}} "
                         "(the output of arc-scenario fleet --json)")
    for i, v in enumerate(fleet["vehicles"]):
        missing = [k for k in ("draw", "worst_inertia_error_pct", "diverged", "inertia_error_pct",
                               "mass_error_pct", "tracking_rms", "warnings") if k not in v]
        if missing:
            raise ValueError(f"vehicles[{i}]: missing {', '.join(missing)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="arc-report fleet", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, metavar="DIR", help="output directory")
    ap.add_argument("--from", dest="source", default=None, metavar="FILE", help="a fleet JSON file")
    ap.add_argument("--count", type=int, default=None, help="fly a fleet of this many vehicles first")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds per flight")
    args = ap.parse_args(argv)
    if (args.source is None) == (args.count is None):
        print("arc-report fleet: give either --from FILE or --count N", file=sys.stderr)
        return 2
    if args.source is not None:
        try:
            text = Path(args.source).read_text(encoding="utf-8")
            if args.source.endswith(".jsonl"):
                from harness.fleet.run import read_journal

                fleet = read_journal(text)
            else:
                fleet = json.loads(text)
            check_fleet(fleet)
        except (OSError, ValueError) as exc:   # json.JSONDecodeError is a ValueError
            print(f"arc-report fleet: {args.source}: {exc}", file=sys.stderr)
            return 2
    else:
        from harness.fleet.run import HOVER_DURATION_S, fly_fleet, print_progress

        if args.count < 1 or args.jobs < 1:
            print("arc-report fleet: --count and --jobs must be >= 1", file=sys.stderr)
            return 2
        fleet = fly_fleet(args.count, args.seed, jobs=args.jobs, duration=args.duration or HOVER_DURATION_S,
                          progress=print_progress)
    for path in write_fleet_report(fleet, args.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
