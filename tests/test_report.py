"""arc-report: figures and the summary table from scenario results (synthetic and real) and tlogs.

The fast tests feed synthetic results (closed-form telemetry) through the whole report, so every
figure of the catalogue, including those whose scenarios are still being built, is drawn and
tabulated; the slow ones run real scenarios and a real recorded flight.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import re
import signal
import socket
import subprocess

import pytest

matplotlib = importlib.import_module("matplotlib")  # a dependency of the test extra: fail, never skip
import matplotlib.image as mpimg  # noqa: E402

from harness.report import catalogue as C  # noqa: E402
from harness.report.build import SelectionError, build_report, select  # noqa: E402
from harness.report.cli import main  # noqa: E402
from harness.report.telemetry import FlightTelemetry, read_tlog  # noqa: E402
from harness.scenarios.definitions import SCENARIOS, Scenario  # noqa: E402

TRUTH = [5.6e-3, 5.6e-3, 8.9e-3]
ALL_FIGURES = [spec.id for spec in C.CATALOGUE]  # not "all": that would also run scenarios the catalogue lacks
MASS = 0.298


# ---- helpers ---------------------------------------------------------------------------------------

def assert_png(path, max_bytes=150_000):
    """A real image of sane size: decodes, 300-1500 px a side, not blank, small on disk."""
    assert os.path.exists(path), path
    assert os.path.getsize(path) < max_bytes, (path, os.path.getsize(path))
    img = mpimg.imread(path)
    h, w = img.shape[:2]
    assert 300 <= h <= 1500 and 300 <= w <= 1500, (path, img.shape)
    assert float(img[..., :3].std()) > 0.02, f"{path} looks blank"


def table_rows(summary_md: str):
    """The rows of the comparison table (the first table in summary.md)."""
    lines = summary_md.splitlines()
    start = lines.index("| Fig. | Run | Quantity | Thesis | Ours | At least as good? |") + 2
    rows = []
    for line in lines[start:]:
        if not line.startswith("| "):
            break
        cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        assert len(cells) == 6, line
        rows.append(dict(zip(("figure", "run", "quantity", "thesis", "ours", "verdict"), cells)))
    return rows


def numbers_after(cell: str, key: str):
    """The slash-separated numbers printed after `key` in a table cell."""
    m = re.search(r"`" + re.escape(key) + r"` ([-+0-9.e/never]+)", cell)
    assert m, (key, cell)
    return [None if x == "never" else float(x) for x in m.group(1).split("/")]


def agrees(printed, value, digits=3):
    if value is None or printed is None:
        return printed is value
    return math.isclose(printed, value, rel_tol=10 ** (1 - digits), abs_tol=1e-12)


def synthetic_telemetry(duration=30.0, truth=TRUTH, n=3, mass=MASS, noise=0.0, burst_at=None, seed=1):
    """Telemetry of an ideal calibration: axis i excited from 2 + 6 i s, its estimate converging with 0.3 s."""
    import random
    rnd = random.Random(seed)
    tel = FlightTelemetry()
    steps = int(duration * 25)
    for k in range(steps + 1):
        t = k / 25.0
        des = [math.sin(2 * math.pi * (t - (2 + 6 * i)) / 2.0) if 2 + 6 * i <= t < 6 + 6 * i else 0.0
               for i in range(3)]
        err = [0.01 * math.exp(-max(0.0, t - (2 + 6 * i)) / 0.5) * (1 if des[i] else 0) + rnd.gauss(0, noise)
               for i in range(3)]
        if burst_at is not None and t > burst_at:
            err = [e + 0.5 * math.exp((t - burst_at) / 5.0) for e in err]
        ref = des
        tel.rate_t.append(t)
        tel.rate_rows.append((des, ref, [r + e for r, e in zip(ref, err)]))
        tel.rate_errors.append(tuple(err))
        tel.rate_thrust.append(mass * 9.81)
    for k in range(int(duration * 10) + 1):
        t = k / 10.0
        est = [truth[i] * (1 - math.exp(-max(0.0, t - (2 + 6 * i)) / 0.3)) for i in range(n)]
        tel.inertia_t.append(t)
        tel.inertia.append(est + [0.0] * (6 - n))
        learning = t >= 1.0
        m = mass + (1.0 - mass) * math.exp(-max(0.0, t - 1.0) / 0.05)
        tel.mass_t.append(t)
        tel.mass.append((m if learning else 1.0, 1e-9 + math.exp(-t), 1 if learning else 0))
        tel.mass_thrust.append(mass * 9.81)
        tel.mass_kn.append(8.39e-6)
        tel.attitude_t.append(t)
        tel.attitude.append((0.01 * math.sin(t), 0.0, 0.0))
    return tel


def truth_rows(duration=30.0, masses=((0.0, MASS),), inertia=TRUTH):
    rows = []
    for k in range(int(duration * 50) + 1):
        t = k / 50.0
        m = [mm for t0, mm in masses if t >= t0][-1]
        rows.append({"t": t, "pos": [0.0, 0.0, -1.5 + (0.1 if any(0 < t - t0 < 2 for t0, _ in masses[1:]) else 0)],
                     "q": [1, 0, 0, 0], "mass": m, "inertia": list(inertia) + [0.0, 0.0, 0.0]})
    return rows


def synthetic_result(name, tel, **extra):
    from harness.scenarios.definitions import inertia_summary
    n = len(extra.get("inertia_true", TRUTH))
    truth = extra.pop("inertia_true", TRUTH)
    r = {"scenario": name, "vehicle": "hummingbird", "sim_time_s": tel.rate_t[-1], "wall_time_s": 1.0,
         "params": extra.pop("params", {"ARC_K": 1.0, "ARC_GAMMA": 1.0})}
    r.update(inertia_summary(truth, tel.inertia_t, [h[:n] for h in tel.inertia], tel.rate_errors))
    r.update(extra)
    r["_telemetry"] = tel
    r["_truth_rows"] = extra.get("_truth_rows", truth_rows(tel.rate_t[-1]))
    return r


def _add_placeholders(monkeypatch):
    for spec in C.CATALOGUE:
        for name in spec.scenarios:
            if name not in SCENARIOS:
                monkeypatch.setitem(SCENARIOS, name, Scenario(name, "placeholder for the report's tests"))


@pytest.fixture
def every_scenario(monkeypatch):
    """Every scenario the catalogue names exists (the ones still being built as placeholders)."""
    _add_placeholders(monkeypatch)


@pytest.fixture(scope="module")
def catalogue_report(tmp_path_factory):
    """(results, report): the whole catalogue drawn and tabulated once from the synthetic results,
    for the tests that only read it."""
    with pytest.MonkeyPatch.context() as monkeypatch:
        _add_placeholders(monkeypatch)
        results = synthetic_results()
        out = tmp_path_factory.mktemp("catalogue")
        yield results, build_report(ALL_FIGURES, out=out, results=results, log=lambda *_: None)


def synthetic_results():
    products = [-1.0e-3, 1.0e-3, 0.8e-3]
    payload_truth = truth_rows(60.0, masses=((0.0, MASS), (20.0, 1.5 * MASS), (40.0, MASS)))
    results = {
        "case1": synthetic_result("case1", synthetic_telemetry()),
        "case1-gamma10": synthetic_result("case1", synthetic_telemetry(),
                                          params={"ARC_K": 1.0, "ARC_GAMMA": 10.0}),
        "case2": synthetic_result("case2", synthetic_telemetry()),
        "case3": synthetic_result("case3", synthetic_telemetry(noise=0.02)),
        "hover": synthetic_result("hover", synthetic_telemetry(), mass_true=MASS, mass_estimate=MASS * 1.001,
                                  mass_error_pct=0.1, mass_time_to_1pct_s=0.3, mass_learning_start_s=1.0),
        "bursting-mod0": synthetic_result("bursting", synthetic_telemetry(burst_at=20.0),
                                          params={"ARC_K": 0.1, "ARC_GAMMA": 0.1, "ARC_MOD": 0}),
        "bursting-mod1": synthetic_result("bursting", synthetic_telemetry(),
                                          params={"ARC_K": 0.1, "ARC_GAMMA": 0.1, "ARC_MOD": 1, "ARC_DZ": 0.05}),
        "composite": synthetic_result("composite", synthetic_telemetry(), tracking_rms_ratio=0.42,
                                      tracking_rms_mrac=[0.02, 0.02, 0.03], tracking_rms_composite=[0.008, 0.008, 0.012],
                                      _telemetry_mrac=synthetic_telemetry(noise=0.01)),
        "products": synthetic_result("products", synthetic_telemetry(truth=TRUTH + products, n=6),
                                     inertia_true=TRUTH + products),
        "mass-hover": synthetic_result("mass-hover", synthetic_telemetry(), mass_true=MASS,
                                       mass_estimate=MASS, mass_error_pct=0.01, mass_time_to_1pct_s=0.2,
                                       mass_learning_start_s=1.0),
        "mass-kn-wrong": synthetic_result("mass-kn-wrong", synthetic_telemetry(mass=0.01), mass_flagged=True,
                                          mass_fallback_used=True, mass_finite=True),
        "payload": synthetic_result("payload", synthetic_telemetry(duration=60.0), mass_true=MASS,
                                    payload_reconverge_s=[1.5, 2.0], payload_altitude_error_m=[0.1, 0.12],
                                    _truth_rows=payload_truth),
    }
    results["bursting-mod0"]["diverged"] = True
    return results


# ---- fast: the whole catalogue from synthetic results ----------------------------------------------

def test_every_catalogue_figure_is_drawn_and_every_row_filled_from_results(catalogue_report):
    _results, report = catalogue_report
    assert not report.failed, report.failed
    drawn = {p.name for p, _ in report.figures}
    assert drawn == {f"{spec.slug}.png" for spec in C.CATALOGUE}
    for path, _ in report.figures:
        assert_png(path)
    rows = table_rows(report.summary_path.read_text())
    assert {r["figure"] for r in rows} == {spec.id for spec in C.CATALOGUE}
    for row in rows:
        assert row["ours"] and row["verdict"], row
        assert not row["ours"].startswith(("could not evaluate", "not in the scenario JSON", C.NOT_AVAILABLE)), row


def test_table_numbers_are_the_results_json_numbers(catalogue_report):
    results, report = catalogue_report
    rows = table_rows(report.summary_path.read_text())
    by = {(r["figure"], r["quantity"]): r for r in rows}
    saved = {key: json.loads((report.out / "runs" / f"{key}.json").read_text()) for key in results}
    ratio = by[("5.12", "tracking error, composite over MRAC (worst axis)")]["ours"]
    assert agrees(numbers_after(ratio, "tracking_rms_ratio")[0], saved["composite"]["tracking_rms_ratio"])
    payload = by[("7.3", "mass re-converged within 1 % of the new mass after each event")]["ours"]
    assert numbers_after(payload, "payload_reconverge_s") == saved["payload"]["payload_reconverge_s"]
    assert by[("5.9", "bursting without a modification")]["verdict"] == "n/a, failure case: reproduced"
    assert by[("5.12", "tracking error, composite over MRAC (worst axis)")]["verdict"].startswith("yes")


def test_a_transient_past_1_rad_s_that_does_not_diverge_is_no_burst(tmp_path, every_scenario):
    # the error passes 1 rad/s (a learning transient) but the scenario did not diverge: not a burst
    results = synthetic_results()
    results["bursting-mod0"]["diverged"] = False
    report = build_report(["5.9"], out=tmp_path, results=results, log=lambda *_: None)
    by = {(r["figure"], r["quantity"]): r for r in table_rows(report.summary_path.read_text())}
    row = by[("5.9", "bursting without a modification")]
    assert row["verdict"] == "n/a, failure case: not reproduced"
    assert row["ours"].startswith("no burst")


def test_a_figure_whose_scenario_is_missing_is_skipped_and_its_rows_say_so(tmp_path, monkeypatch):
    monkeypatch.delitem(SCENARIOS, "payload", raising=False)
    messages = []
    report = build_report(["payload"], out=tmp_path, log=messages.append)
    assert report.figures == []
    assert any("fig. 7.3" in m and "payload not available" in m for m in report.skipped)
    assert any("not available" in m for m in messages)
    rows = table_rows(report.summary_path.read_text())
    assert rows and all(r["ours"].startswith(C.NOT_AVAILABLE) for r in rows)


def test_a_number_missing_from_the_json_is_named_in_its_row(tmp_path, every_scenario):
    results = synthetic_results()
    del results["composite"]["tracking_rms_ratio"]
    report = build_report(["composite"], out=tmp_path, results=results, log=lambda *_: None)
    (row,) = table_rows(report.summary_path.read_text())
    assert "`tracking_rms_ratio`" in row["ours"] and row["verdict"] == "—"


def test_selection_by_scenario_or_figure_number_and_unknown_names():
    assert [s.id for s in select(["case1"])] == ["5.3", "5.4"]
    assert [s.id for s in select(["fig5.14", "6.4"])] == ["5.14", "6.4"]
    assert {s.id for s in select(["hover"])} == {"5.14", "6.4"}
    with pytest.raises(SelectionError):
        select(["no-such-scenario"])


def test_cli_rejects_unknown_names_and_needs_an_output_directory(tmp_path, capsys):
    assert main(["no-such-scenario", "--out", str(tmp_path)]) == 2
    assert main(["case1"]) == 2
    assert main(["--list"]) == 0
    assert "fig5_3_case1" in capsys.readouterr().out


def _write_tlog(path, with_dialect=True, error=0.01):
    """A tiny flight written by hand: inertia ramps to TRUTH, mass to MASS, both also in the mirror."""
    from protocol.dialect import new_mav
    from protocol.tlog import TlogWriter

    mav = new_mav(1, 1)
    with TlogWriter(path) as log:
        for k in range(200):
            t_ms = k * 100
            frac = 1.0 - math.exp(-k / 20.0)
            est = [x * frac for x in TRUTH]
            m = MASS + (1.0 - MASS) * math.exp(-k / 5.0)
            msgs = [mav.named_value_float_encode(t_ms, n.encode(), v) for n, v in zip(("ARC_JXX", "ARC_JYY", "ARC_JZZ"), est)]
            msgs.append(mav.named_value_float_encode(t_ms, b"ARC_MASS", m))
            if with_dialect:
                msgs.append(mav.arc_inertia_encode(t_ms, est, [0.0] * 3, [0.0] * 3, 0, 7, 1, 0, 3))
                msgs.append(mav.arc_mass_encode(t_ms, m, 1e-3 * math.exp(-k / 10.0), 8.39e-6, MASS * 9.81, 1, 1))
                for j in range(4):
                    tt = t_ms + 25 * j
                    des = [math.sin(tt * 1e-3), 0.0, 0.0]
                    msgs.append(mav.arc_rate_loop_encode(tt, des, des, [des[0] + error, 0.0, 0.0], [0.0] * 3, 2.9))
            for msg in msgs:
                log.write(msg.pack(mav), t_us=1_700_000_000_000_000 + t_ms * 1000)


def test_tlog_reader_takes_the_dialect_messages_and_falls_back_to_the_mirror(tmp_path):
    full, mirror = tmp_path / "full.tlog", tmp_path / "mirror.tlog"
    _write_tlog(full)
    _write_tlog(mirror, with_dialect=False)
    a, b = read_tlog(full), read_tlog(mirror)
    assert len(a.inertia) == 200 and len(a.rate_rows) == 800 and not a.notes
    assert a.inertia[-1][:3] == pytest.approx(TRUTH, rel=1e-4)
    assert a.rate_errors[0] == pytest.approx((0.01, 0.0, 0.0), abs=1e-6)
    assert len(b.inertia) == 200 and b.inertia[-1][:3] == pytest.approx(TRUTH, rel=1e-4)
    assert b.mass[-1][0] == pytest.approx(MASS, rel=1e-4) and len(b.notes) == 2
    assert b.inertia_t == pytest.approx([k * 0.1 for k in range(200)])  # vehicle time, not the tlog's stamps


def test_report_of_a_mirror_only_tlog_still_plots_estimates(tmp_path):
    path = tmp_path / "other_vehicle.tlog"
    _write_tlog(path, with_dialect=False)
    report = build_report([], tlogs=[path], out=tmp_path / "out", log=lambda *_: None)
    names = {p.name for p, _ in report.figures}
    assert names == {"tlog_other_vehicle_in_flight.png", "tlog_other_vehicle_mass.png"}
    for p, _ in report.figures:
        assert_png(p)
    rows = table_rows(report.summary_path.read_text())
    final = next(r for r in rows if r["quantity"].startswith("final inertia"))
    assert [float(x) for x in final["ours"].split()[0].split("/")] == pytest.approx(TRUTH, rel=2e-3)


def test_an_unstable_recorded_flight_is_not_called_converged(tmp_path):
    calm, wild = tmp_path / "calm.tlog", tmp_path / "wild.tlog"
    _write_tlog(calm)
    _write_tlog(wild, error=5.0)
    report = build_report([], tlogs=[calm, wild], out=tmp_path / "out", log=lambda *_: None)
    rows = table_rows(report.summary_path.read_text())
    verdicts = {(r["run"], r["quantity"].split()[0]): r["verdict"] for r in rows}
    assert verdicts[("calm.tlog", "worst")].startswith("yes") and verdicts[("calm.tlog", "inertia")].startswith("yes")
    assert verdicts[("wild.tlog", "worst")].startswith("no") and verdicts[("wild.tlog", "inertia")].startswith("no")


def test_an_unreadable_tlog_becomes_a_row_not_a_crash(tmp_path):
    report = build_report([], tlogs=[tmp_path / "missing.tlog"], out=tmp_path, log=lambda *_: None)
    assert report.failed and "cannot read" in table_rows(report.summary_path.read_text())[0]["ours"]


# ---- slow: real scenarios and a real recorded flight ---------------------------------------------

@pytest.mark.slow
def test_table_regenerated_from_a_real_case1_run_agrees_with_its_json(tmp_path):
    report = build_report(["case1"], out=tmp_path, duration=20.0, log=lambda *_: None)
    assert not report.failed, report.failed
    rows = table_rows(report.summary_path.read_text())
    by = {(r["run"], r["quantity"]): r for r in rows}
    for key in ("case1", "case1-gamma10"):
        data = json.loads((tmp_path / "runs" / f"{key}.json").read_text())
        assert data == report.runs[key] and data["sim_time_s"] == pytest.approx(20.0, abs=0.1)
        final = by[(key, "final inertia error, worst axis")]["ours"]
        printed = numbers_after(final, "inertia_error_pct")
        assert all(agrees(p, v) for p, v in zip(printed, data["inertia_error_pct"])), (printed, data)
        assert agrees(float(final.split()[0]), max(abs(v) for v in data["inertia_error_pct"]))
        conv = by[(key, "inertia within 5 % of truth, s after the axis is first excited (worst axis)")]["ours"]
        assert all(agrees(p, v) for p, v in zip(numbers_after(conv, "time_to_5pct_s"), data["time_to_5pct_s"]))
    assert {p.name for p, _ in report.figures} == {"fig5_3_case1.png", "fig5_4_case1_gamma10.png"}
    for p, _ in report.figures:
        assert_png(p)


def record_tlog(scenario_name: str, tlog: str, duration: float, work) -> str:
    """Run the simulator and the onboard (with --tlog) as run_scenario does; nobody reads the GCS link.
    Their logs (sim.log, onboard.log, truth.jsonl) go to the directory ``work`` (made if missing),
    which is returned."""
    from sim.cli import resolve_vehicle
    from harness.scenarios.run import free_port, onboard_command, sim_command

    base = SCENARIOS[scenario_name]
    scenario = Scenario(**{**base.__dict__, "duration": duration})
    vehicle = resolve_vehicle(scenario.vehicle)
    work = str(work)
    os.makedirs(work, exist_ok=True)
    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        with open(os.path.join(work, "sim.log"), "w") as sim_log, open(os.path.join(work, "onboard.log"), "w") as ob_log:
            sim = subprocess.Popen(sim_command(scenario, vehicle, port, os.path.join(work, "truth.jsonl")),
                                   stdout=sim_log, stderr=subprocess.STDOUT)
            onboard = subprocess.Popen(onboard_command(scenario, vehicle, port, sink.getsockname()[1],
                                                       os.path.join(work, "state"), dict(scenario.params))
                                       + ["--tlog", tlog], stdout=ob_log, stderr=subprocess.STDOUT)
            try:
                assert sim.wait(timeout=120) == 0
            finally:
                for proc in (onboard, sim):
                    if proc.poll() is None:
                        proc.send_signal(signal.SIGTERM)
                    proc.wait(timeout=10)
    return work


@pytest.mark.slow
def test_a_tlog_recorded_from_a_real_flight_gives_the_estimate_and_rate_plots(tmp_path):
    tlog = str(tmp_path / "hover.tlog")
    record_tlog("hover", tlog, duration=25.0, work=tmp_path / "run")
    tel = read_tlog(tlog)
    assert tel.inertia and tel.rate_rows and tel.mass and not tel.notes
    out = tmp_path / "out"
    assert main(["--tlog", tlog, "--out", str(out)]) == 0
    for name in ("tlog_hover_rates.png", "tlog_hover_in_flight.png", "tlog_hover_mass.png"):
        assert_png(out / name)
    rows = table_rows((out / "summary.md").read_text())
    final = next(r for r in rows if r["quantity"].startswith("final inertia"))
    printed = [float(x) for x in final["ours"].split()[0].split("/")]
    assert all(agrees(p, v) for p, v in zip(printed, tel.inertia[-1][:3]))
    # the hover calibration learns the Hummingbird's inertia: the recorded estimate is near the truth
    assert printed == pytest.approx(TRUTH, rel=0.05)


def test_long_series_are_thinned_to_their_envelope_keeping_the_peaks():
    from harness.report.figures import MAX_POINTS, thin
    t = [k * 1e-3 for k in range(100_000)]
    y = [math.sin(k * 0.01) + (5.0 if k == 54_321 else 0.0) - (7.0 if k == 99_998 else 0.0) for k in range(100_000)]
    tt, yy = thin(t, y)
    assert len(tt) <= MAX_POINTS and tt == sorted(tt)
    assert max(yy) == max(y) and min(yy) == min(y)
    assert thin(t[:10], y[:10]) == (t[:10], y[:10])
