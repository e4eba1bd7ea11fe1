"""The summary-table rows of the report: how each quantity is read from a scenario's result (its
JSON and telemetry) and judged against the thesis, the formatting they share, and the rows of a
recorded flight.  ``harness.report.catalogue`` puts the rows to the figures."""

from __future__ import annotations

import math

from harness.report import metrics as M

DIVERGED_RATE = 2.0  # rad/s: tracking error beyond this counts as diverged (as harness.scenarios.definitions.inertia_summary)
DRIFT_SETTLE = 5.0   # s after the last excitation before drift is measured (the transient dies out)


class MissingKey(KeyError):
    """A number the row needs is not in the scenario JSON (yet)."""


# ---- formatting -----------------------------------------------------------------------------------

def num(x, digits: int = 3) -> str:
    """A number as the table prints it (3 significant digits; None as 'never')."""
    if x is None:
        return "never"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}"


def nums(values, unit: str = "") -> str:
    return "/".join(num(v) for v in values) + (f" {unit}" if unit else "")


def get(result: dict, key: str):
    if key not in result:
        raise MissingKey(key)
    return result[key]


def worst_abs(values):
    finite = [abs(v) for v in values if v is not None and math.isfinite(v)]
    return max(finite) if len(finite) == len(values) else float("inf")


def seconds(value, times) -> str:
    """A settling time, honest about the telemetry's sampling: below one period it says so."""
    period = M.sample_period(times)
    if value is not None and period and value < period:
        return f"< {num(period)} s (within one telemetry period)"
    return f"{num(value)} s"


def worst(values):
    return None if any(v is None for v in values) else max(values)


def verdict(ok: bool, criterion: str) -> str:
    return f"{'yes' if ok else 'no'} ({criterion})"


def diverged_guard(result) -> tuple | None:
    if result.get("diverged"):
        return (f"diverged (|tracking error| max {num(result.get('tracking_max'))} rad/s)", "no (diverged)")
    return None


# ---- row evaluators -------------------------------------------------------------------------------

def convergence_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        if (d := diverged_guard(r)) is not None:
            return d
        tel = r["_telemetry"]
        t5 = get(r, "time_to_5pct_s")[:3]
        onsets = M.excitation_onsets(tel.rate_t, [row[0] for row in tel.rate_rows])
        after = M.convergence_after_onset(t5, onsets)
        w = worst(after)
        ours = (f"{num(w)} s (x/y/z {nums(after)} s after each axis's first excitation; "
                f"`time_to_5pct_s` {nums(t5)} s)")
        return ours, verdict(w is not None and w <= limit, f"<= {num(limit)} s")
    return evaluate


def final_error_row(key: str, limit: float, n: int = 3):
    def evaluate(results):
        r = results[key]
        if (d := diverged_guard(r)) is not None:
            return d
        err = get(r, "inertia_error_pct")[:n]
        w = worst_abs(err)
        ours = f"{num(w)} % worst (`inertia_error_pct` {nums(err)} %)"
        return ours, verdict(w <= limit, f"<= {num(limit)} %")
    return evaluate


def tracking_peak_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        peak = get(r, "tracking_max")
        rms = get(r, "tracking_rms")
        ours = f"{num(peak)} rad/s peak (`tracking_max` {num(peak)}; `tracking_rms` {nums(rms)} rad/s)"
        return ours, verdict(peak <= limit, f"<= {num(limit)} rad/s")
    return evaluate


def drift_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        if (d := diverged_guard(r)) is not None:
            return d
        tel = r["_telemetry"]
        end = M.excitation_end(tel.rate_t, [row[0] for row in tel.rate_rows])
        truth = get(r, "inertia_true")
        start = None if end is None else end + DRIFT_SETTLE
        drift = M.drift_pct(tel.inertia_t, tel.inertia, truth, start)
        if any(v is None for v in drift):
            return "no unexcited tail in the run (excitation until the end)", "n/a"
        w = max(drift)
        last = tel.inertia_t[-1] if tel.inertia_t else start
        ours = (f"{num(w)} % worst (x/y/z {nums(drift)} %: range of the estimate over the {num(last - start)} s "
                f"from {num(DRIFT_SETTLE)} s after the last excitation, in % of truth)")
        return ours, verdict(w <= limit, f"<= {num(limit)} %, the thesis's drift is visible on its plot")
    return evaluate


def bursting_row(key: str):
    def evaluate(results):
        # A burst is what the scenario calls diverged (tracking error above 2 rad/s, or a non-finite
        # estimate): a single |e| > 1 rad/s is no burst (a learning transient from a zero estimate
        # at K = 0.1 passes that on the first pulse).
        r = results[key]
        tel = r["_telemetry"]
        peak = r.get("tracking_max")
        k_gain = float((r.get("params") or {}).get("ARC_K", 0.1))  # the scenario's K (bursting: 0.1)
        if r.get("diverged"):
            burst = M.first_exceeding(tel.rate_t, tel.rate_errors, 2.0)
            ours = (f"bursts: |tracking error| > 2 rad/s at t = {num(burst)} s, peak {num(peak)} rad/s "
                    f"(`diverged` true)")
            return ours, "n/a, failure case: reproduced"
        split = (f"; Jxx - Jyy moved {num(tel.inertia[-1][0] - tel.inertia[-1][1] - tel.inertia[0][0] + tel.inertia[0][1])}"
                 f" kg m² (the roll-pitch loop goes unstable beyond 2K/|r| = {num(2.0 * k_gain)} kg m² at K = {num(k_gain)},"
                 " |r| = 1 rad/s)"
                 if tel.inertia else "")
        caught = [s for s in tel.statustext if "drift" in s.lower() or "burst" in s.lower()]
        flagged = f"; the monitor flagged \"{caught[0]}\"" if caught else ""
        return (f"no burst in {num(r.get('sim_time_s'))} s, peak {num(peak)} rad/s{split}{flagged}",
                "n/a, failure case: not reproduced")
    return evaluate


def dead_zone_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        if (d := diverged_guard(r)) is not None:
            return d
        err = get(r, "inertia_error_pct")
        tel = r["_telemetry"]
        moved = ([100.0 * (tel.inertia[-1][i] - tel.inertia[0][i]) / r["inertia_true"][i] for i in range(2)]
                 if tel.inertia else [float("nan")] * 2)
        ours = (f"Jzz {num(err[2])} % (`inertia_error_pct` {nums(err)} %); Jxx, Jyy moved {nums(moved)} % of truth "
                f"from their initial values; `diverged` {num(bool(r.get('diverged')))}")
        return ours, verdict(abs(err[2]) <= limit, f"Jzz within {num(limit)} %, no burst")
    return evaluate


def composite_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        ratio = get(r, "tracking_rms_ratio")
        ours = (f"{num(ratio)} (`tracking_rms_ratio` {num(ratio)}; `tracking_rms_mrac` "
                f"{nums(get(r, 'tracking_rms_mrac'))}, `tracking_rms_composite` "
                f"{nums(get(r, 'tracking_rms_composite'))} rad/s)")
        return ours, verdict(ratio <= limit, f"<= {num(limit)}")
    return evaluate


def in_flight_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        if (d := diverged_guard(r)) is not None:
            return d
        tel = r["_telemetry"]
        t5 = get(r, "time_to_5pct_s")[:3]
        start = M.departure_time(tel.inertia_t, [h[:3] for h in tel.inertia])
        w = worst(t5)
        after = None if (w is None or start is None) else w - start
        ours = (f"{num(after)} s after the adaptation switched on at t = {num(start)} s "
                f"(`time_to_5pct_s` {nums(t5)} s)")
        return ours, verdict(after is not None and after <= limit, f"<= {num(limit)} s")
    return evaluate


def mass_time_row(key: str, limit: float, from_json: bool):
    """Seconds from the start of learning (lift-off) until the mass estimate stays within 1 %."""
    def evaluate(results):
        r = results[key]
        tel = r["_telemetry"]
        if from_json or "mass_time_to_1pct_s" in r:
            after = get(r, "mass_time_to_1pct_s")   # already counted from the start of learning
            start = r.get("mass_learning_start_s", M.learning_start(tel.mass_t, tel.mass))
            ours = (f"{seconds(after, tel.mass_t)} after learning starts at t = {num(start)} s "
                    f"(`mass_time_to_1pct_s` {num(after)} s)")
        else:
            start = M.learning_start(tel.mass_t, tel.mass)
            after = M.settle_time(tel.mass_t, [m[0] for m in tel.mass], truth_mass(r), 1.0, start=start)
            ours = f"{seconds(after, tel.mass_t)} after learning starts at t = {num(start)} s (from telemetry)"
        return ours, verdict(after is not None and after <= limit, f"<= {num(limit)} s")
    return evaluate


def mass_final_row(key: str, limit: float, from_json: bool):
    def evaluate(results):
        r = results[key]
        if from_json or "mass_error_pct" in r:
            err, est, truth = get(r, "mass_error_pct"), get(r, "mass_estimate"), get(r, "mass_true")
            src = f"`mass_error_pct` {num(err)} %"
        else:
            tel = r["_telemetry"]
            if not tel.mass:
                raise MissingKey("ARC_MASS telemetry")
            truth, est = truth_mass(r), tel.mass[-1][0]
            err, src = 100.0 * (est - truth) / truth, "from telemetry"
        ours = f"{num(est, 4)} kg for {num(truth, 4)} kg: {num(err)} % ({src})"
        return ours, verdict(abs(err) <= limit, f"|error| <= {num(limit)} %")
    return evaluate


def kn_wrong_row(key: str):
    def evaluate(results):
        r = results[key]
        tel = r["_telemetry"]
        flagged_at = next((t for t, m in zip(tel.mass_t, tel.mass) if int(m[2]) & 2), None)
        flagged = get(r, "mass_flagged")
        fallback = get(r, "mass_fallback_used")
        finite = get(r, "mass_finite") and not r.get("diverged")
        ours = (f"`mass_flagged` {num(bool(flagged))} (first at t = {num(flagged_at)} s), `mass_fallback_used` "
                f"{num(bool(fallback))}, `mass_finite` {num(bool(r.get('mass_finite')))}, `diverged` "
                f"{num(bool(r.get('diverged')))}")
        return ours, verdict(bool(flagged) and bool(finite), "detected and kept flying, where the thesis's drifted")
    return evaluate


def payload_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        times = get(r, "payload_reconverge_s")
        ok = bool(times) and all(t is not None and t <= limit for t in times)
        ours = f"{nums(times)} s per event (`payload_reconverge_s` {nums(times)} s)"
        return ours, verdict(ok, f"every event re-converged within {num(limit)} s")
    return evaluate


def payload_altitude_row(key: str):
    def evaluate(results):
        r = results[key]
        if "payload_altitude_error_m" in r:
            alt = nums(r["payload_altitude_error_m"])
            return (f"{alt} m per event (`payload_altitude_error_m` {alt} m: max |h - h_sp| within 5 s)",
                    "n/a (no thesis number)")
        rows = r["_truth_rows"]
        events = payload_events(rows)
        if not events:
            return "no mass change in the truth log", "n/a"
        out = []
        for t_event in events:
            before = [-row["pos"][2] for row in rows if t_event - 1.0 <= row["t"] < t_event]
            after = [-row["pos"][2] for row in rows if t_event <= row["t"] <= t_event + 5.0]
            if before and after:
                ref = sum(before) / len(before)
                out.append(max(abs(h - ref) for h in after))
        return f"{nums(out)} m (max |h - h_before| within 5 s of each event, truth)", "n/a (no thesis number)"
    return evaluate


def products_row(key: str, limit: float):
    return final_error_row(key, limit, n=6)


def truth_mass(result):
    rows = result.get("_truth_rows") or []
    if "mass_true" in result:
        return result["mass_true"]
    if rows:
        return rows[-1]["mass"]
    raise MissingKey("mass_true")


def payload_events(truth_rows):
    """Times at which the simulator's mass changes (pick-up, drop)."""
    return [b["t"] for a, b in zip(truth_rows, truth_rows[1:]) if abs(b["mass"] - a["mass"]) > 1e-9]


# ---- recorded flights ----------------------------------------------------------------------------

def tlog_rows(name: str, tel) -> list[tuple[str, str, str, str]]:
    """(quantity, thesis, ours, verdict) rows for a recorded flight (no truth: against the final value)."""
    rows = []
    peak = max((max(abs(x) for x in e) for e in tel.rate_errors), default=None)
    unstable = peak is not None and not peak <= DIVERGED_RATE
    if peak is not None:
        rows.append(("worst rate tracking error |ω - ω_ref|", "small, a slight overshoot (fig. 5.14)",
                     f"{num(peak)} rad/s", verdict(not unstable, f"<= {num(DIVERGED_RATE)} rad/s, the scenarios' "
                                                                 "divergence threshold")))
    if tel.inertia:
        final = tel.inertia[-1][:3]
        start = M.departure_time(tel.inertia_t, [h[:3] for h in tel.inertia])
        settle = [M.settle_time(tel.inertia_t, [h[i] for h in tel.inertia], final[i], 5.0, start=start)
                  if final[i] else None for i in range(3)]
        w = worst(settle)
        rows.append(("inertia settles within 5 % of its final value (worst axis)", "≈ 40 s in flight (fig. 5.14)",
                     f"{num(w)} s after adaptation starts at t = {num(start)} s (x/y/z {nums(settle)} s)",
                     "no (the flight looks unstable: see the tracking error)" if unstable
                     else verdict(w is not None and w <= 40.0, "<= 40 s")))
        rows.append(("final inertia estimate Jxx/Jyy/Jzz", "5.6e-3/5.6e-3/8.9e-3 kg m² (Hummingbird, sec. 5.3.1)",
                     nums(final, "kg m²"), "n/a (another flight)"))
    else:
        rows.append(("inertia estimate", "fig. 5.14", "no ARC_INERTIA or ARC_JXX/JYY/JZZ in the log", "n/a"))
    if tel.mass:
        final = tel.mass[-1][0]
        start = M.learning_start(tel.mass_t, tel.mass)
        settle = M.settle_time(tel.mass_t, [m[0] for m in tel.mass], final, 1.0, start=start)
        rows.append(("mass settles within 1 % of its final value", "≈ 2 s (sec. 6.4)",
                     f"{seconds(settle, tel.mass_t)} after learning starts at t = {num(start)} s",
                     verdict(settle is not None and settle <= 2.0, "<= 2 s")))
        rows.append(("final mass estimate", "0.295 kg (0.294 kg weighed, sec. 6.4)", f"{num(final, 4)} kg",
                     "n/a (another flight)"))
    return rows
