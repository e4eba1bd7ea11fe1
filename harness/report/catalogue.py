"""The thesis's figures we reproduce: which scenario runs each needs, how it is drawn, and the
summary-table rows (quantity, the thesis's value with its source, ours, verdict).

A figure names its runs by scenario and parameter overrides; the report runs each distinct run
once.  A figure whose scenario does not exist yet (``harness.scenarios.definitions.SCENARIOS``) is skipped and
its rows say "scenario not available"; a row whose number is not yet in the scenario JSON says
which key it waits for.  The thesis's values come from its text and figures (sec. 5.3-6.4).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from harness.report import figures as F
from harness.report import metrics as M
# The rows and their formatting live in harness.report.rows; the names the report and the tests
# use are importable from here as well.
from harness.report.rows import (DIVERGED_RATE, MissingKey, bursting_row, composite_row,  # noqa: F401
                                 convergence_row, dead_zone_row, drift_row, final_error_row,
                                 in_flight_row, kn_wrong_row, mass_final_row, mass_time_row, num,
                                 payload_altitude_row, payload_row, products_row, tlog_rows,
                                 tracking_peak_row, truth_mass)

NOT_AVAILABLE = "scenario not available"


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
                                     truth_mass(r), tel_wrong=wrong["_telemetry"] if wrong else None,
                                     note="The thesis plots the four motor speeds where we plot their total thrust.")
    return draw


def _draw_mass_flight(key: str):
    def draw(results):
        r = results[key]
        return F.fig_mass_flight(r["_telemetry"], f"Fig. 6.4 (ours): mass estimate in a hover flight, "
                                 f"{r.get('vehicle', '')}", truth=truth_mass(r), zoom=0.15,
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
             convergence_row("case1", 5.0)),
         Row("final inertia error, worst axis", _CONVERGED.format(fig="5.3"), final_error_row("case1", 1.0)))),
    FigureSpec(
        "5.4", "fig5_4_case1_gamma10", "case I with the high adaptation gain Γ = 10", (CASE1_G10,),
        _draw_rates("case1-gamma10", "Fig. 5.4 (ours): case I, high adaptation gain"),
        (Row("inertia within 5 % of truth, s after the axis is first excited (worst axis)",
             "< 1 s (sec. 5.3.1: the estimate 'jumps instantaneously', tracking error converges in less than a second)",
             convergence_row("case1-gamma10", 1.0)),
         Row("final inertia error, worst axis", _CONVERGED.format(fig="5.4"),
             final_error_row("case1-gamma10", 1.0)))),
    FigureSpec(
        "5.6", "fig5_6_case2", "case II: plus actuator dynamics (PT1, T = 0.05 s, gain 0.9)", (CASE2,),
        _draw_rates("case2", "Fig. 5.6 (ours): case II, actuator dynamics"),
        (Row("final inertia error, worst axis", "converge to the true values, do not drift (fig. 5.6; read as <= 1 %)",
             final_error_row("case2", 1.0)),
         Row("peak tracking error", "≈ 0.2 rad/s (fig. 5.6, tracking-error axis ±0.2 rad/s)",
             tracking_peak_row("case2", 0.2)))),
    FigureSpec(
        "5.8", "fig5_8_case3", "case III: plus gyro noise", (CASE3,),
        _draw_rates("case3", "Fig. 5.8 (ours): case III, actuator dynamics and gyro noise"),
        (Row("final inertia error, worst axis", "close to the truth at 70 s, drifting slightly (fig. 5.8; read as <= 5 %)",
             final_error_row("case3", 5.0)),
         Row("drift of the estimate once no axis is excited", "slight but visible drift at the end (sec. 5.3.3)",
             drift_row("case3", 1.0)))),
    FigureSpec(
        "5.9", "fig5_9_bursting", "bursting: quantised gyro, only yaw excited, K = Γ = 0.1, no modification",
        (BURST0,),
        _draw_rates("bursting-mod0", "Fig. 5.9 (ours): bursting without modification", des_window=(0.0, 9.0)),
        (Row("bursting without a modification", "parameters drift, bursting after ≈ 600 s, tracking error up to "
             "≈ 80 rad/s (fig. 5.9)", bursting_row("bursting-mod0")),)),
    FigureSpec(
        "5.10", "fig5_10_dead_zone", "the same with the dead-zone modification", (BURST1,),
        _draw_rates("bursting-mod1", "Fig. 5.10 (ours): dead-zone modification", dead_zone=True,
                    des_window=(0.0, 9.0)),
        (Row("Jzz with the dead-zone at the end of the run", "≈ the true value, no drift; Jxx, Jyy stay at their "
             "initial values (fig. 5.10)", dead_zone_row("bursting-mod1", 10.0)),)),
    FigureSpec(
        "5.12", "fig5_12_composite", "MRAC against composite adaptation on the same inputs and noise",
        (COMPOSITE,), _draw_composite("composite"),
        (Row("tracking error, composite over MRAC (worst axis)", "≈ 0.5 (fig. 5.12: peak error 0.4 -> 0.2 rad/s)",
             composite_row("composite", 0.5)),)),
    FigureSpec(
        "5.14", "fig5_14_in_flight", "a whole flight: take off, calibrate each axis, hover", (HOVER,),
        _draw_in_flight("hover"),
        (Row("in-flight inertia convergence (within 5 % of truth, worst axis)",
             "≈ 40 s after take-off (sec. 5.4, fig. 5.14)", in_flight_row("hover", 40.0)),
         Row("final in-flight inertia error, worst axis", "not known (no truth in flight)",
             lambda res: (final_error_row("hover", 5.0)(res)[0], "n/a (the thesis had no truth)")))),
    FigureSpec(
        "6.2", "fig6_2_mass_hover", "mass RLS, hover equation, m = 0.298 kg, initial 1 kg, P0 = 1, R = 1e-3",
        (MASS_HOVER,), _draw_mass_sim("mass-hover", "mass-kn-wrong"),
        (Row("mass estimate within 1 %", "instantly (sec. 6.3, fig. 6.2; read as <= 1 s)",
             mass_time_row("mass-hover", 1.0, from_json=True)),
         Row("final mass error", "the correct value, 0.298 kg (fig. 6.2; read as <= 1 %)",
             mass_final_row("mass-hover", 1.0, from_json=True)),
         Row("kn wrong by six orders of magnitude", "the estimate drifts away, undetected (fig. 6.2, green)",
             kn_wrong_row("mass-kn-wrong"), runs=("mass-kn-wrong",))),
        optional_runs=(MASS_KN_WRONG,)),
    FigureSpec(
        "6.4", "fig6_4_mass_flight", "the mass estimate in a hover flight", (HOVER,), _draw_mass_flight("hover"),
        (Row("in-flight mass estimate within 1 % of truth", "≈ 2 s (sec. 6.4)",
             mass_time_row("hover", 2.0, from_json=False)),
         Row("final in-flight mass error", "0.295 kg for 0.294 kg weighed: +0.34 % (sec. 6.4)",
             mass_final_row("hover", 0.34, from_json=False)))),
    FigureSpec(
        "7.3", "fig7_3_payload", "payload: pick up 50 % of the mass at 20 s, drop it at 40 s", (PAYLOAD,),
        _draw_payload("payload"),
        (Row("mass re-converged within 1 % of the new mass after each event",
             "not quantified (fig. 7.3: RLS with a forgetting factor follows payload changes, after Mellinger et al.)",
             payload_row("payload", 3.0)),
         Row("altitude excursion after each event", "not quantified", payload_altitude_row("payload")))),
    FigureSpec(
        "sec. 5.1", "fig_products", "the six-parameter law on a vehicle with products of inertia", (PRODUCTS,),
        _draw_rates("products", "Full inertia tensor (ours; thesis sec. 5.1, no figure)", n=6),
        (Row("all six inertia estimates (products relative to the largest diagonal)",
             "possible in principle (sec. 5.1, 7.1.1), not shown", products_row("products", 10.0)),)),
)


def generic_spec(scenario: str) -> FigureSpec:
    """A scenario with no thesis figure: the rate/estimate layout and its final error."""
    run = Run(scenario, scenario)
    return FigureSpec(
        "-", f"scenario_{scenario.replace('-', '_')}", f"scenario {scenario} (no thesis figure)", (run,),
        _draw_rates(scenario, f"Scenario {scenario} (ours; no thesis figure)"),
        (Row("final inertia error, worst axis", "— (no thesis figure)",
             lambda res: (final_error_row(scenario, 5.0)(res)[0], "n/a")),))
