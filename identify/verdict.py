"""Verdicts: which quantities a log identifies, why the others are not, and what to log next time.

Rules (docs/identify.md):

* effectiveness (b = 1 / J of the rates estimator): identified when the airborne time is at least
  ``MIN_AIRBORNE_S``, J > 0, the held-out R^2 (both ways, the worse) is at least ``R2_MIN`` and the
  95 % interval's half-width is at most ``CI_REL_MAX`` of the value;
* lag (time constant, with any loop delay absorbed): identified when the effectiveness is, the
  estimator identifies T (its own rel. std and grid tests) in both halves of the airborne time,
  the halves agree (identify.fit), and T is at least ``LAG_MIN_PERIODS`` sample periods: a log's
  command is a snapshot held over the period, corrected by the share of the next snapshot the loop
  rate gives (identify.fit.hold_fraction); without the loop rate in the log that share is known to
  a quarter of a period, which must stay below an eighth of T;
* damping D / J: identified with the effectiveness when it is positive and its interval excludes
  zero (half-width below the value), else reported with "not determined" or, negative, "not a
  physical damping" (the gain designs then assume none);
* hover thrust: at least ``MIN_AIRBORNE_S`` of level flight and an interval (the halves' spread
  or 1.96 sigma, the larger) at most ``HOVER_CI_MAX`` wide each side.
"""

from __future__ import annotations

import math

from identify.fit import HoverFit, RatesFit
from identify.model import AXES, AxisModel

__all__ = ["CI_REL_MAX", "HOVER_CI_MAX", "LAG_MIN_PERIODS", "MIN_AIRBORNE_S", "R2_MIN", "axis_models",
           "hover_verdict", "suggestions"]

MIN_AIRBORNE_S = 4.0
R2_MIN = 0.6
CI_REL_MAX = 0.2
LAG_MIN_PERIODS = 2.0
HOVER_CI_MAX = 0.02


def _inverse_interval(lo: float, hi: float) -> tuple[float, float]:
    if not (lo > 0.0 and math.isfinite(hi)):
        return (0.0, math.inf) if hi > 0 else (math.nan, math.nan)
    return (1.0 / hi, 1.0 / lo)


def axis_models(fit: RatesFit | None, airborne_s: float, rate_hz: float, *, absolute: bool = False) -> list[AxisModel]:
    """One AxisModel per axis from the rates fit (``absolute``: the command was a torque in N m, so
    J is the inertia in kg m^2)."""
    out = []
    period = 1.0 / rate_hz if rate_hz > 0 else math.inf
    for a, name in enumerate(AXES):
        ident = {"effectiveness": False, "lag": False, "damping": False, "bias": False, "inertia": False}
        reasons = {}
        if fit is None or airborne_s < MIN_AIRBORNE_S:
            why = ("not airborne" if airborne_s <= 0.0 else
                   f"too little airborne time ({airborne_s:.1f} s of {MIN_AIRBORNE_S:.0f} s needed)")
            reasons = {k: why for k in ident}
            out.append(AxisModel(name, None, None, None, None, None, None, ident, reasons, None, {}))
            continue
        f = fit.full[a]
        r2 = min(fit.r2_heldout[a]) if all(map(math.isfinite, fit.r2_heldout[a])) else math.nan
        j_lo, j_hi = fit.ci_inertia[a]
        eff = 1.0 / f.inertia if math.isfinite(f.inertia) and f.inertia > 0.0 else None
        eff_ci = _inverse_interval(j_lo, j_hi)
        rel = (j_hi - j_lo) / 2.0 / f.inertia if eff is not None else math.inf
        if eff is None:
            reasons["effectiveness"] = "the axis was not excited (the fit gives no positive effectiveness)"
        elif not math.isfinite(r2) or r2 < R2_MIN:
            reasons["effectiveness"] = (f"the held-out fit fails (R2 {r2:.2f} < {R2_MIN}): the log records the "
                                        "controller answering noise, not a manoeuvre that excites the axis")
        elif rel > CI_REL_MAX:
            reasons["effectiveness"] = f"the interval is too wide (+-{100 * rel:.0f} % > {100 * CI_REL_MAX:.0f} %)"
        else:
            ident["effectiveness"] = True
        # lag
        t_fit = f.time_constant_s
        if not ident["effectiveness"]:
            reasons["lag"] = "the effectiveness is not identified"
        elif math.isfinite(t_fit) and t_fit < LAG_MIN_PERIODS * period:
            reasons["lag"] = (f"the log's rate ({rate_hz:.0f} Hz) is too low for the lag: a time constant below "
                              f"{LAG_MIN_PERIODS:.0f} sample periods ({1000 * LAG_MIN_PERIODS * period:.0f} ms) "
                              f"cannot be told from the log's sampling (fit: {1000 * t_fit:.0f} ms)")
        elif not f.lag_identified:
            reasons["lag"] = f.lag_reason or "not determined"
        else:
            ident["lag"] = True
        # damping and bias
        d_lo, d_hi = fit.ci_damping[a]
        if eff is not None:
            damping = f.damping / f.inertia
            half = (d_hi - d_lo) / 2.0 / f.inertia
            bias = f.bias / f.inertia
        else:
            damping = bias = half = math.nan
        if not ident["effectiveness"]:
            reasons["damping"] = reasons["bias"] = "the effectiveness is not identified"
        else:
            ident["bias"] = True
            if half < abs(damping) and damping > 0.0:
                ident["damping"] = True
            elif half < abs(damping):
                # rotor drag and the body's air resistance only ever damp the rates: a negative
                # D is a misfit (closed-loop correlation, an unmodelled torque), never a plant
                reasons["damping"] = (f"negative (D/J {damping:.2f} +- {half:.2f} 1/s): not a physical damping, "
                                      "taken as none")
            else:
                reasons["damping"] = f"not determined (D/J {damping:.2f} +- {half:.2f} 1/s)"
        if absolute:
            ident["inertia"] = ident["effectiveness"]
            if not ident["inertia"]:
                reasons["inertia"] = reasons["effectiveness"]
        else:
            reasons["inertia"] = "needs the rotor geometry (--airframe or the log's) and the mass (--mass)"
        for k in ident:
            reasons.setdefault(k, "")
        ci = {}
        if eff is not None:
            ci["effectiveness"] = eff_ci
            ci["damping"] = (damping - half, damping + half)
            if absolute:
                ci["inertia"] = (j_lo, j_hi)
        if math.isfinite(t_fit) and f.lag_rel_std < math.inf:
            ci["lag"] = (t_fit * (1 - 1.96 * f.lag_rel_std), t_fit * (1 + 1.96 * f.lag_rel_std))
        # a lag the log does not identify is not none: a design assumes the longer of the fit and
        # the shortest lag the log could have told (LAG_MIN_PERIODS periods)
        assumed = None
        if ident["effectiveness"] and not ident["lag"]:
            assumed = max(t_fit if math.isfinite(t_fit) else 0.0, LAG_MIN_PERIODS * period if math.isfinite(period)
                          else 0.0) or None
        r2_all = (min(fit.r2_heldout_all[a]) if fit.r2_heldout_all and all(map(math.isfinite, fit.r2_heldout_all[a]))
                  else None)
        out.append(AxisModel(name, eff, t_fit if ident["lag"] else None, None,
                             damping if eff is not None else None, bias if eff is not None else None,
                             f.inertia if absolute and ident["inertia"] else None, ident, reasons,
                             r2 if math.isfinite(r2) else None, ci, r2_all,
                             fit.excited_s[a] if fit.excited_s else None, assumed))
    return out


def hover_verdict(hover: HoverFit | None, airborne_s: float) -> dict:
    """{value, ci, identified, reason} of the hover thrust."""
    if hover is None:
        why = "not airborne" if airborne_s <= 0.0 else "no level flight with thrust and accelerometer samples"
        return {"value": None, "ci": None, "identified": False, "reason": why}
    half = (hover.ci[1] - hover.ci[0]) / 2.0
    if airborne_s < MIN_AIRBORNE_S:
        reason = f"too little airborne time ({airborne_s:.1f} s of {MIN_AIRBORNE_S:.0f} s needed)"
    elif not math.isfinite(hover.value) or not half <= HOVER_CI_MAX:
        reason = f"the interval is too wide (+-{half:.3f} > {HOVER_CI_MAX})"
    else:
        reason = ""
    return {"value": hover.value, "ci": list(hover.ci), "identified": not reason, "reason": reason}


def suggestions(autopilot: str, models: list[AxisModel], hover: dict, rate_hz: float) -> list[str]:
    """What to log or fly next time so the missing quantities become identifiable."""
    out = []
    missing_eff = [m.axis for m in models if not m.identified["effectiveness"]]
    missing_lag = [m.axis for m in models if m.identified["effectiveness"] and not m.identified["lag"]]
    low_rate = any("too low for the lag" in m.reasons.get("lag", "") for m in models)
    not_air = any(m.reasons.get("effectiveness", "").startswith(("not airborne", "too little")) for m in models)
    if not_air:
        out.append("fly: the log must hold at least "
                   f"{MIN_AIRBORNE_S:.0f} s airborne (more is better: 30 s of hover with manoeuvres)")
    if autopilot == "px4":
        if missing_eff and not not_air:
            out.append(f"excite {', '.join(missing_eff)}: fly a doublet per axis or PX4's autotune manoeuvre "
                       "(MC_AT_EN=1), the rate loop's answer to noise does not identify the effectiveness")
        if low_rate or rate_hz < 200 or missing_lag:
            out.append("log faster: set SDLOG_PROFILE with the system-identification bit (bit 3, value 8) and "
                       "the high-rate bit (bit 4, value 16) so the torque setpoint and angular velocity are "
                       "logged at the rate loop's rate")
    elif autopilot == "ardupilot":
        if missing_eff and not not_air:
            out.append(f"excite {', '.join(missing_eff)}: fly AutoTune's twitches or ArduPilot's System ID mode "
                       "(SID_AXIS) on each axis")
        if low_rate or rate_hz < 200 or missing_lag:
            out.append("log faster: LOG_BITMASK with ATTITUDE_FAST and IMU_FAST (and the INS_LOG_BAT_* batch "
                       "sampler for the raw gyro)")
    else:
        if missing_eff and not not_air:
            out.append(f"excite {', '.join(missing_eff)}: fly the calibration manoeuvre (a doublet per axis)")
        if low_rate or missing_lag:
            out.append("log faster: the lag needs the rates and the command at several times its inverse "
                       "(250 Hz for 20-50 ms motors)")
    if not hover.get("identified") and not not_air:
        out.append("hover: a level hover of a few seconds with the accelerometer logged gives the hover thrust")
    return out
