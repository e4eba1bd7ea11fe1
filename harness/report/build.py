"""Build a report: run the scenarios the selected figures need, draw them, write ``summary.md``.

    report = build_report(["case1", "hover"], tlogs=[], out="docs/figures")

Each distinct run (scenario + parameter overrides) runs once, through ``harness.scenarios.run`` (the
simulator and the onboard as two processes over loopback MAVLink).  Its public JSON goes to
``OUT/runs/KEY.json``, so every number in the table can be checked against the run it came from.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from harness.report import catalogue as C
from harness.report import figures as F
from harness.report.telemetry import read_tlog, recording_flight_telemetry


@dataclass
class TableRow:
    figure: str
    run: str
    quantity: str
    thesis: str
    ours: str
    verdict: str


@dataclass
class Report:
    out: Path
    rows: list = field(default_factory=list)
    figures: list = field(default_factory=list)    # (path, caption)
    skipped: list = field(default_factory=list)    # messages
    failed: list = field(default_factory=list)     # messages
    runs: dict = field(default_factory=dict)       # key -> public JSON
    command: str = ""

    @property
    def summary_path(self) -> Path:
        return self.out / "summary.md"


class SelectionError(ValueError):
    pass


def available_scenarios() -> set:
    from harness.scenarios.definitions import SCENARIOS
    return set(SCENARIOS)


def select(names) -> list:
    """Figure specs for the given scenario names / figure ids ('5.3', 'fig5.3'); all when empty."""
    if not names or "all" in names:
        extra = sorted(available_scenarios() - set().union(*(s.scenarios for s in C.CATALOGUE)))
        return list(C.CATALOGUE) + [C.generic_spec(n) for n in extra]
    chosen, unknown = [], []
    for name in names:
        ident = name[3:] if name.lower().startswith("fig") else name
        hits = [s for s in C.CATALOGUE if s.id == ident or s.runs[0].scenario == name]
        if not hits:
            hits = [s for s in C.CATALOGUE if name in s.scenarios]
        if not hits and name in available_scenarios():
            hits = [C.generic_spec(name)]
        if not hits:
            unknown.append(name)
        for spec in hits:
            if spec not in chosen:
                chosen.append(spec)
    if unknown:
        known = sorted(available_scenarios().union(*(s.scenarios for s in C.CATALOGUE)))
        raise SelectionError(f"unknown scenario or figure: {', '.join(unknown)} "
                             f"(scenarios: {', '.join(known)}; figures: {', '.join(s.id for s in C.CATALOGUE)})")
    return chosen


def _runs_needed(specs, available) -> list:
    runs, seen = [], set()
    for spec in specs:
        for run in spec.runs + tuple(r for r in spec.optional_runs if r.scenario in available):
            if run.scenario in available and run.key not in seen:
                seen.add(run.key)
                runs.append(run)
    return runs


def execute(run: C.Run, duration=None, seed: int = 0, keep: str | None = None) -> dict:
    """One scenario run with the report's telemetry recorder; its work directory is removed unless kept
    (or the run failed)."""
    from harness.scenarios.run import run_scenario

    workdir = os.path.join(keep, run.key) if keep else tempfile.mkdtemp(prefix=f"arc-report-{run.key}-")
    with recording_flight_telemetry():
        result = run_scenario(run.scenario, params=run.param_dict, seed=seed, duration=duration, keep_dir=workdir)
    if not keep:  # a failed run's logs stay where its error message points
        shutil.rmtree(workdir, ignore_errors=True)
        result.pop("workdir", None)
    result["run_key"] = run.key
    return result


def public(result: dict) -> dict:
    return {k: v for k, v in result.items() if not k.startswith("_")}


def build_report(names=(), tlogs=(), out="report", duration=None, seed: int = 0, keep: str | None = None,
                 log=print, command: str = "", results: dict | None = None) -> Report:
    """Run, draw and tabulate; ``results`` (run key -> result dict) skips running those runs."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out=out, command=command)
    specs = select(names) if (names or not tlogs) else []
    available = available_scenarios()
    results = dict(results or {})

    for run in _runs_needed(specs, available):
        if run.key in results:
            continue
        label = run.key + (f" ({', '.join(f'{k}={v}' for k, v in run.params)})" if run.params else "")
        log(f"arc-report: running {label}" + (f", {duration} s" if duration else ""))
        try:
            results[run.key] = execute(run, duration=duration, seed=seed, keep=keep)
        except Exception as exc:  # noqa: BLE001 - a failed run becomes a row, the report goes on
            results[run.key] = exc
            report.failed.append(f"run {run.key} failed: {exc}")
            log(f"arc-report: run {run.key} failed: {exc}")

    runs_dir = out / "runs"
    for key, result in results.items():
        if isinstance(result, dict):
            runs_dir.mkdir(exist_ok=True)
            report.runs[key] = public(result)
            (runs_dir / f"{key}.json").write_text(json.dumps(report.runs[key], indent=1) + "\n")

    for spec in specs:
        _figure(spec, results, available, report, log)
    for path in tlogs:
        _tlog(path, report, log)
    write_summary(report)
    log(f"arc-report: wrote {report.summary_path} and {len(report.figures)} figure(s)")
    return report


def _figure(spec, results, available, report: Report, log) -> None:
    missing = sorted({r.scenario for r in spec.runs} - available)
    failed = [r.key for r in spec.runs if isinstance(results.get(r.key), Exception)]
    fig_label = spec.label
    if missing:
        msg = f"{fig_label}: skipped, scenario {', '.join(missing)} not available"
        report.skipped.append(msg)
        log(f"arc-report: {msg}")
    elif failed:
        msg = f"{fig_label}: skipped, run {', '.join(failed)} failed"
        report.skipped.append(msg)
    else:
        path = report.out / f"{spec.slug}.png"
        try:
            F.save(spec.draw(results), path)
            report.figures.append((path, f"{fig_label} (ours): {spec.caption}"))
        except Exception as exc:  # noqa: BLE001
            report.failed.append(f"{fig_label}: drawing failed: {exc!r}")
            log(f"arc-report: {fig_label}: drawing failed: {exc!r}")
    for row in spec.rows:
        keys = row.runs or tuple(r.key for r in spec.runs)
        needed = [r for r in spec.runs + spec.optional_runs if r.key in keys]
        absent = sorted({r.scenario for r in needed} - available)
        broken = [k for k in keys if isinstance(results.get(k), Exception)]
        if absent:
            ours = C.NOT_AVAILABLE + f" ({', '.join(absent)})"
            verdict = "—"
        elif broken:
            ours, verdict = f"run failed: {results[broken[0]]}", "—"
        else:
            try:
                ours, verdict = row.evaluate(results)
            except C.MissingKey as exc:
                ours, verdict = f"not in the scenario JSON yet (`{exc.args[0]}`)", "—"
            except Exception as exc:  # noqa: BLE001
                ours, verdict = f"could not evaluate: {exc!r}", "—"
        report.rows.append(TableRow(spec.id, ", ".join(keys), row.quantity, row.thesis, ours, verdict))


def _tlog(path, report: Report, log) -> None:
    name = Path(path).stem
    label = f"tlog {Path(path).name}"
    try:
        tel = read_tlog(path)
    except Exception as exc:  # noqa: BLE001
        report.failed.append(f"{label}: cannot read: {exc}")
        report.rows.append(TableRow("tlog", Path(path).name, "recorded flight", "—", f"cannot read: {exc}", "—"))
        log(f"arc-report: {label}: cannot read: {exc}")
        return
    notes = "; ".join(getattr(tel, "notes", []))
    slug = "tlog_" + "".join(c if c.isalnum() else "_" for c in name)
    drawn = []
    if tel.rate_rows or tel.inertia:
        if tel.rate_rows:
            drawn.append((f"{slug}_rates.png", F.fig_rates_estimate(
                tel, f"{label}: desired rate, tracking error, inertia estimate (as fig. 5.3)", note=notes or None),
                "rates and inertia estimate (as fig. 5.3)"))
            drawn.append((f"{slug}_in_flight.png", F.fig_in_flight(
                tel, f"{label}: inertia estimate and roll rate (as fig. 5.14)", C.roll_window(tel),
                note=notes or None), "inertia estimate and roll rate (as fig. 5.14)"))
        else:
            fig, axes = F.stacked(1, f"{label}: inertia estimate (as fig. 5.14)", height=3.2)
            F.panel_inertia(axes[0], tel)
            drawn.append((f"{slug}_in_flight.png", F.finish(fig, axes, note=notes or None),
                          "inertia estimate (as fig. 5.14)"))
    if tel.mass:
        drawn.append((f"{slug}_mass.png", F.fig_tlog_mass(tel, f"{label}: mass estimate (as fig. 6.4)",
                                                           note=notes or None), "mass estimate (as fig. 6.4)"))
    if not drawn:
        msg = f"{label}: no ARC_* or NAMED_VALUE_FLOAT estimates in the log, nothing to plot"
        report.skipped.append(msg)
        log(f"arc-report: {msg}")
    for filename, fig, caption in drawn:
        F.save(fig, report.out / filename)
        report.figures.append((report.out / filename, f"{label}: {caption}"))
    for quantity, thesis, ours, verdict in C.tlog_rows(name, tel):
        report.rows.append(TableRow("tlog", Path(path).name, quantity, thesis, ours, verdict))


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def summary_markdown(report: Report) -> str:
    lines = ["# ARC against the thesis", "",
             "Numbers from our scenarios (simulator and onboard as two processes over MAVLink) or recorded "
             "flights, against T. Hinzmann, *Adaptive Rate Control for Multirotor UAVs* (ETH Zurich ASL, 2014).",
             ""]
    if report.command:
        lines += [f"Regenerate with `{report.command}`.", ""]
    lines += ["| Fig. | Run | Quantity | Thesis | Ours | At least as good? |",
              "|---|---|---|---|---|---|"]
    for r in report.rows:
        lines.append("| " + " | ".join(_cell(x) for x in (r.figure, r.run, r.quantity, r.thesis, r.ours, r.verdict))
                     + " |")
    if report.figures:
        lines += ["", "## Figures", ""]
        for path, caption in report.figures:
            lines.append(f"- [{caption}]({path.name})")
    if report.skipped or report.failed:
        lines += ["", "## Not drawn", ""]
        lines += [f"- {m}" for m in report.skipped + report.failed]
    if report.runs:
        lines += ["", "## Runs", "", "| Run | Scenario | Parameters | Simulated | Wall | JSON |", "|---|---|---|---|---|---|"]
        for key, r in report.runs.items():
            params = ", ".join(f"{k}={v:g}" for k, v in r.get("params", {}).items())
            lines.append(f"| {key} | {r.get('scenario')} | {_cell(params)} | {C.num(r.get('sim_time_s'))} s "
                         f"| {C.num(r.get('wall_time_s'))} s | [runs/{key}.json](runs/{key}.json) |")
    return "\n".join(lines) + "\n"


def write_summary(report: Report) -> Path:
    report.summary_path.write_text(summary_markdown(report))
    return report.summary_path
