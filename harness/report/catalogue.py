"""The thesis's figures we reproduce: which scenario runs each needs, how it is drawn, and the
summary-table rows (quantity, the thesis's value with its source, ours, verdict).

A figure names its runs by scenario and parameter overrides; the report runs each distinct run
once.  A figure whose scenario does not exist yet (``harness.scenarios.definitions.SCENARIOS``) is skipped and
its rows say "scenario not available"; a row whose number is not yet in the scenario JSON says
which key it waits for.  The thesis's values come from its text and figures (sec. 5.3-6.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from harness.report import figures as F
from harness.report import metrics as M

NOT_AVAILABLE = "scenario not available"
DIVERGED_RATE = 2.0  # rad/s: tracking error beyond this counts as diverged (as harness.scenarios.definitions.inertia_summary)
DRIFT_SETTLE = 5.0   # s after the last excitation before drift is measured (the transient dies out)


@dataclass(frozen=True)
class Run:
    """One scenario run: a scenario name and parameter overrides; ``key`` names its result."""

    key: str
    scenario: str
    params: tuple = ()

    @property
    def param_dict(self) -> dict:
        return dict(self.params)


@dataclass(frozen=True)
class Row:
    """A summary-table row definition; ``evaluate(results) -> (ours, verdict)``."""

    quantity: str
    thesis: str
    evaluate: Callable
    runs: tuple = ()          # run keys this row needs (default: the figure's required runs)


@dataclass(frozen=True)
class FigureSpec:
    id: str                   # "5.3"
    slug: str                 # PNG file name without extension
    caption: str              # what it shows (ours)
    runs: tuple               # required Runs (first: the primary scenario)
    draw: Callable            # draw(results) -> Figure
    rows: tuple               # Rows
    optional_runs: tuple = () # drawn in when their scenario exists (e.g. kn wrong in fig. 6.2)

    @property
    def label(self) -> str:
        return f"fig. {self.id}" if self.id[:1].isdigit() else self.id

    @property
    def scenarios(self) -> set:
        return {r.scenario for r in self.runs + self.optional_runs}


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

def _convergence_row(key: str, limit: float):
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


def _final_error_row(key: str, limit: float, n: int = 3):
    def evaluate(results):
        r = results[key]
        if (d := diverged_guard(r)) is not None:
            return d
        err = get(r, "inertia_error_pct")[:n]
        w = worst_abs(err)
        ours = f"{num(w)} % worst (`inertia_error_pct` {nums(err)} %)"
        return ours, verdict(w <= limit, f"<= {num(limit)} %")
    return evaluate


def _tracking_peak_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        peak = get(r, "tracking_max")
        rms = get(r, "tracking_rms")
        ours = f"{num(peak)} rad/s peak (`tracking_max` {num(peak)}; `tracking_rms` {nums(rms)} rad/s)"
        return ours, verdict(peak <= limit, f"<= {num(limit)} rad/s")
    return evaluate


def _drift_row(key: str, limit: float):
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


def _bursting_row(key: str):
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


def _dead_zone_row(key: str, limit: float):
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


def _composite_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        ratio = get(r, "tracking_rms_ratio")
        ours = (f"{num(ratio)} (`tracking_rms_ratio` {num(ratio)}; `tracking_rms_mrac` "
                f"{nums(get(r, 'tracking_rms_mrac'))}, `tracking_rms_composite` "
                f"{nums(get(r, 'tracking_rms_composite'))} rad/s)")
        return ours, verdict(ratio <= limit, f"<= {num(limit)}")
    return evaluate


def _in_flight_row(key: str, limit: float):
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


def _mass_time_row(key: str, limit: float, from_json: bool):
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
            after = M.settle_time(tel.mass_t, [m[0] for m in tel.mass], _truth_mass(r), 1.0, start=start)
            ours = f"{seconds(after, tel.mass_t)} after learning starts at t = {num(start)} s (from telemetry)"
        return ours, verdict(after is not None and after <= limit, f"<= {num(limit)} s")
    return evaluate


def _mass_final_row(key: str, limit: float, from_json: bool):
    def evaluate(results):
        r = results[key]
        if from_json or "mass_error_pct" in r:
            err, est, truth = get(r, "mass_error_pct"), get(r, "mass_estimate"), get(r, "mass_true")
            src = f"`mass_error_pct` {num(err)} %"
        else:
            tel = r["_telemetry"]
            if not tel.mass:
                raise MissingKey("ARC_MASS telemetry")
            truth, est = _truth_mass(r), tel.mass[-1][0]
            err, src = 100.0 * (est - truth) / truth, "from telemetry"
        ours = f"{num(est, 4)} kg for {num(truth, 4)} kg: {num(err)} % ({src})"
        return ours, verdict(abs(err) <= limit, f"|error| <= {num(limit)} %")
    return evaluate


def _kn_wrong_row(key: str):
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


def _payload_row(key: str, limit: float):
    def evaluate(results):
        r = results[key]
        times = get(r, "payload_reconverge_s")
        ok = bool(times) and all(t is not None and t <= limit for t in times)
        ours = f"{nums(times)} s per event (`payload_reconverge_s` {nums(times)} s)"
        return ours, verdict(ok, f"every event re-converged within {num(limit)} s")
    return evaluate


def _payload_altitude_row(key: str):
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


def _products_row(key: str, limit: float):
    return _final_error_row(key, limit, n=6)


def _truth_mass(result):
    rows = result.get("_truth_rows") or []
    if "mass_true" in result:
        return result["mass_true"]
    if rows:
        return rows[-1]["mass"]
    raise MissingKey("mass_true")


def payload_events(truth_rows):
    """Times at which the simulator's mass changes (pick-up, drop)."""
    return [b["t"] for a, b in zip(truth_rows, truth_rows[1:]) if abs(b["mass"] - a["mass"]) > 1e-9]


# ---- drawing --------------------------------------------------------------------------------------

def _gains(result) -> str:
    p = result.get("params", {})
    return f"K = {num(p.get('ARC_K', 1.0))}, Γ = {num(p.get('ARC_GAMMA', 1.0))}"


def _draw_rates(key: str, title: str, n: int = 3, dead_zone: bool = False, des_window=None, note=None):
    def draw(results):
        r = results[key]
        dz = None
        if dead_zone:
            from protocol.params import PARAMS
            dz = r.get("params", {}).get("ARC_DZ", next(p.default for p in PARAMS if p.name == "ARC_DZ"))
        return F.fig_rates_estimate(r["_telemetry"], f"{title}, {_gains(r)}", truth=r.get("inertia_true"),
                                    truth_rows=r.get("_truth_rows"), n=n, dead_zone=dz, des_window=des_window,
                                    note=note)
    return draw


def roll_window(tel, length: float = 18.0):
    """The thesis's fig. 5.14 shows 18 s of roll rate in flight; ours starts 1 s before roll is first
    excited and ends 2 s after its last excitation (at most 18 s)."""
    if not tel.rate_t:
        return (0.0, length)
    p_des = [(row[0][0], 0.0, 0.0) for row in tel.rate_rows]
    onset = M.excitation_onsets(tel.rate_t, p_des)[0]
    last = M.excitation_end(tel.rate_t, p_des)
    t0 = max(tel.rate_t[0], (onset if onset is not None else tel.rate_t[0]) - 1.0)
    t1 = t0 + length if last is None else min(t0 + length, last + 2.0)
    return (t0, min(t1, tel.rate_t[-1]))


def _draw_in_flight(key: str):
    def draw(results):
        r = results[key]
        tel = r["_telemetry"]
        return F.fig_in_flight(tel, f"Fig. 5.14 (ours): inertia in flight, {r.get('vehicle', '')}, {_gains(r)}",
                               roll_window(tel), truth=r.get("inertia_true"),
                               note="The thesis had no truth in flight; ours is dashed.")
    return draw


def _draw_composite(key: str):
    def draw(results):
        r = results[key]
        mrac = r.get("_telemetry_mrac")
        composite = r.get("_telemetry_composite", r["_telemetry"])
        note = None if mrac is not None else "The composite result carries no _telemetry_mrac: MRAC panel empty."
        return F.fig_mrac_vs_composite(mrac, composite, "Fig. 5.12 (ours): MRAC against composite adaptation",
                                       note=note)
    return draw


def _draw_mass_sim(key: str, wrong_key: str):
    def draw(results):
        r = results[key]
        wrong = results.get(wrong_key)
        return F.fig_mass_simulation(r["_telemetry"], "Fig. 6.2 (ours): mass RLS in hover, "
                                     + ("kn right and kn wrong" if wrong else "kn right"),
                                     _truth_mass(r), tel_wrong=wrong["_telemetry"] if wrong else None,
                                     note="The thesis plots the four motor speeds where we plot their total thrust.")
    return draw


def _draw_mass_flight(key: str):
    def draw(results):
        r = results[key]
        return F.fig_mass_flight(r["_telemetry"], f"Fig. 6.4 (ours): mass estimate in a hover flight, "
                                 f"{r.get('vehicle', '')}", truth=_truth_mass(r), zoom=0.15,
                                 note="The thesis plots rotor speeds and thrust; ours shows the thrust. "
                                      "Mass axis zoomed to ±15 % of truth, as the thesis's (initial 1 kg off-scale).")
    return draw


def _draw_payload(key: str):
    def draw(results):
        r = results[key]
        lam = r.get("params", {}).get("MASS_LAMBDA")
        return F.fig_payload(r["_telemetry"], "Fig. 7.3 (ours): payload pick-up and drop, mass RLS with forgetting"
                             + (f" λ = {num(lam)}" if lam else ""), r["_truth_rows"],
                             truth_inertia=r.get("inertia_true"))
    return draw


# ---- the catalogue --------------------------------------------------------------------------------

CASE1 = Run("case1", "case1")
CASE1_G10 = Run("case1-gamma10", "case1", (("ARC_GAMMA", 10.0),))
CASE2 = Run("case2", "case2")
CASE3 = Run("case3", "case3")
HOVER = Run("hover", "hover")
BURST0 = Run("bursting-mod0", "bursting", (("ARC_MOD", 0),))
BURST1 = Run("bursting-mod1", "bursting", (("ARC_MOD", 1),))
COMPOSITE = Run("composite", "composite")
PRODUCTS = Run("products", "products")
MASS_HOVER = Run("mass-hover", "mass-hover")
MASS_KN_WRONG = Run("mass-kn-wrong", "mass-kn-wrong")
PAYLOAD = Run("payload", "payload")

_CONVERGED = "on the true values 5.6e-3/5.6e-3/8.9e-3 kg m², no drift (fig. {fig}; read as <= 1 %)"

CATALOGUE = (
    FigureSpec(
        "5.3", "fig5_3_case1", "case I (rotational dynamics only), K = 1, Γ = 1", (CASE1,),
        _draw_rates("case1", "Fig. 5.3 (ours): case I, parametric uncertainty"),
        (Row("inertia within 5 % of truth, s after the axis is first excited (worst axis)",
             "≈ 5 s (sec. 5.3.1: tracking error and estimate converge after about five seconds)",
             _convergence_row("case1", 5.0)),
         Row("final inertia error, worst axis", _CONVERGED.format(fig="5.3"), _final_error_row("case1", 1.0)))),
    FigureSpec(
        "5.4", "fig5_4_case1_gamma10", "case I with the high adaptation gain Γ = 10", (CASE1_G10,),
        _draw_rates("case1-gamma10", "Fig. 5.4 (ours): case I, high adaptation gain"),
        (Row("inertia within 5 % of truth, s after the axis is first excited (worst axis)",
             "< 1 s (sec. 5.3.1: the estimate 'jumps instantaneously', tracking error converges in less than a second)",
             _convergence_row("case1-gamma10", 1.0)),
         Row("final inertia error, worst axis", _CONVERGED.format(fig="5.4"),
             _final_error_row("case1-gamma10", 1.0)))),
    FigureSpec(
        "5.6", "fig5_6_case2", "case II: plus actuator dynamics (PT1, T = 0.05 s, gain 0.9)", (CASE2,),
        _draw_rates("case2", "Fig. 5.6 (ours): case II, actuator dynamics"),
        (Row("final inertia error, worst axis", "converge to the true values, do not drift (fig. 5.6; read as <= 1 %)",
             _final_error_row("case2", 1.0)),
         Row("peak tracking error", "≈ 0.2 rad/s (fig. 5.6, tracking-error axis ±0.2 rad/s)",
             _tracking_peak_row("case2", 0.2)))),
    FigureSpec(
        "5.8", "fig5_8_case3", "case III: plus gyro noise", (CASE3,),
        _draw_rates("case3", "Fig. 5.8 (ours): case III, actuator dynamics and gyro noise"),
        (Row("final inertia error, worst axis", "close to the truth at 70 s, drifting slightly (fig. 5.8; read as <= 5 %)",
             _final_error_row("case3", 5.0)),
         Row("drift of the estimate once no axis is excited", "slight but visible drift at the end (sec. 5.3.3)",
             _drift_row("case3", 1.0)))),
    FigureSpec(
        "5.9", "fig5_9_bursting", "bursting: quantised gyro, only yaw excited, K = Γ = 0.1, no modification",
        (BURST0,),
        _draw_rates("bursting-mod0", "Fig. 5.9 (ours): bursting without modification", des_window=(0.0, 9.0)),
        (Row("bursting without a modification", "parameters drift, bursting after ≈ 600 s, tracking error up to "
             "≈ 80 rad/s (fig. 5.9)", _bursting_row("bursting-mod0")),)),
    FigureSpec(
        "5.10", "fig5_10_dead_zone", "the same with the dead-zone modification", (BURST1,),
        _draw_rates("bursting-mod1", "Fig. 5.10 (ours): dead-zone modification", dead_zone=True,
                    des_window=(0.0, 9.0)),
        (Row("Jzz with the dead-zone at the end of the run", "≈ the true value, no drift; Jxx, Jyy stay at their "
             "initial values (fig. 5.10)", _dead_zone_row("bursting-mod1", 10.0)),)),
    FigureSpec(
        "5.12", "fig5_12_composite", "MRAC against composite adaptation on the same inputs and noise",
        (COMPOSITE,), _draw_composite("composite"),
        (Row("tracking error, composite over MRAC (worst axis)", "≈ 0.5 (fig. 5.12: peak error 0.4 -> 0.2 rad/s)",
             _composite_row("composite", 0.5)),)),
    FigureSpec(
        "5.14", "fig5_14_in_flight", "a whole flight: take off, calibrate each axis, hover", (HOVER,),
        _draw_in_flight("hover"),
        (Row("in-flight inertia convergence (within 5 % of truth, worst axis)",
             "≈ 40 s after take-off (sec. 5.4, fig. 5.14)", _in_flight_row("hover", 40.0)),
         Row("final in-flight inertia error, worst axis", "not known (no truth in flight)",
             lambda res: (_final_error_row("hover", 5.0)(res)[0], "n/a (the thesis had no truth)")))),
    FigureSpec(
        "6.2", "fig6_2_mass_hover", "mass RLS, hover equation, m = 0.298 kg, initial 1 kg, P0 = 1, R = 1e-3",
        (MASS_HOVER,), _draw_mass_sim("mass-hover", "mass-kn-wrong"),
        (Row("mass estimate within 1 %", "instantly (sec. 6.3, fig. 6.2; read as <= 1 s)",
             _mass_time_row("mass-hover", 1.0, from_json=True)),
         Row("final mass error", "the correct value, 0.298 kg (fig. 6.2; read as <= 1 %)",
             _mass_final_row("mass-hover", 1.0, from_json=True)),
         Row("kn wrong by six orders of magnitude", "the estimate drifts away, undetected (fig. 6.2, green)",
             _kn_wrong_row("mass-kn-wrong"), runs=("mass-kn-wrong",))),
        optional_runs=(MASS_KN_WRONG,)),
    FigureSpec(
        "6.4", "fig6_4_mass_flight", "the mass estimate in a hover flight", (HOVER,), _draw_mass_flight("hover"),
        (Row("in-flight mass estimate within 1 % of truth", "≈ 2 s (sec. 6.4)",
             _mass_time_row("hover", 2.0, from_json=False)),
         Row("final in-flight mass error", "0.295 kg for 0.294 kg weighed: +0.34 % (sec. 6.4)",
             _mass_final_row("hover", 0.34, from_json=False)))),
    FigureSpec(
        "7.3", "fig7_3_payload", "payload: pick up 50 % of the mass at 20 s, drop it at 40 s", (PAYLOAD,),
        _draw_payload("payload"),
        (Row("mass re-converged within 1 % of the new mass after each event",
             "not quantified (fig. 7.3: RLS with a forgetting factor follows payload changes, after Mellinger et al.)",
             _payload_row("payload", 3.0)),
         Row("altitude excursion after each event", "not quantified", _payload_altitude_row("payload")))),
    FigureSpec(
        "sec. 5.1", "fig_products", "the six-parameter law on a vehicle with products of inertia", (PRODUCTS,),
        _draw_rates("products", "Full inertia tensor (ours; thesis sec. 5.1, no figure)", n=6),
        (Row("all six inertia estimates (products relative to the largest diagonal)",
             "possible in principle (sec. 5.1, 7.1.1), not shown", _products_row("products", 10.0)),)),
)


def generic_spec(scenario: str) -> FigureSpec:
    """A scenario with no thesis figure: the rate/estimate layout and its final error."""
    run = Run(scenario, scenario)
    return FigureSpec(
        "-", f"scenario_{scenario.replace('-', '_')}", f"scenario {scenario} (no thesis figure)", (run,),
        _draw_rates(scenario, f"Scenario {scenario} (ours; no thesis figure)"),
        (Row("final inertia error, worst axis", "— (no thesis figure)",
             lambda res: (_final_error_row(scenario, 5.0)(res)[0], "n/a")),))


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
