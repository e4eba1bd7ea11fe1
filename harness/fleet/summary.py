"""The fleet's figures from its vehicles' results (pure: no processes, no files).

``vehicle_entry`` turns one hover's scenario result into the fleet's per-vehicle object;
``fleet_summary`` reduces the list to the summary; ``monitor_warnings`` names the ARC_MONITOR
flags raised in the last seconds of a flight.
"""

from __future__ import annotations

import math

# ARC_MONITOR_FLAG (protocol/dialect): the monitor's warnings, by bit
MONITOR_FLAGS = {1: "DRIFT", 2: "BURSTING", 4: "ADAPTATION_FROZEN", 8: "MASS_IMPLAUSIBLE", 16: "TORQUE_BOUND",
                 32: "SATURATED", 64: "GCS_LOST", 128: "VEHICLE_LINK_LOST"}
WARNING_WINDOW_S = 10.0

# the targets the fleet is held to (docs/fleet.md)
TARGET_ALL_WITHIN_PCT = 5.0
TARGET_MOST_WITHIN_PCT, TARGET_MOST_FRACTION = 2.0, 0.9
TARGET_MASS_PCT = 1.0
TARGET_TAU_PCT_ESC, TARGET_TAU_PCT_NO_ESC = 20.0, 30.0
TARGET_DAMPING_PCT = 30.0


def monitor_warnings(times, flags, end_s: float, window_s: float = WARNING_WINDOW_S) -> list[str]:
    """The monitor flags raised in the last ``window_s`` s before ``end_s`` (simulated time):
    one "NAME from T s" per flag, T the first sample in the window that had it."""
    first = {}
    for t, f in zip(times, flags):
        if t < end_s - window_s:
            continue
        for bit, name in MONITOR_FLAGS.items():
            if f & bit and name not in first:
                first[name] = t
    return [f"{name} from {t:.2f} s" for name, t in sorted(first.items(), key=lambda kv: kv[1])]


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def worst_abs(values) -> float | None:
    """max |v| over a list (None if any is missing or not finite, or the list is empty)."""
    if not values or not all(_finite(v) for v in values):
        return None
    return max(abs(v) for v in values)


def relative_error_pct(estimate, truth):
    """Per-element 100 (e - t) / |t| for lists, or for one number; None where either is missing."""
    if estimate is None or truth is None:
        return None
    if isinstance(truth, (list, tuple)):
        if not isinstance(estimate, (list, tuple)) or len(estimate) != len(truth):
            return None
        return [relative_error_pct(e, t) for e, t in zip(estimate, truth)]
    if not (_finite(estimate) and _finite(truth)) or truth == 0:
        return None
    return 100.0 * (estimate - truth) / abs(truth)


# Without measured rotor speeds the thrust is kn (g n_cmd)^2 with the motor gain g unknown: the
# accelerometer sees thrust / m, so hover and climb give kn g^2 / m and never m alone.
MASS_WITHOUT_ESC = ("no ESC telemetry: the motor gain and the mass are one quantity (m / gain^2); "
                    "weigh the vehicle and run the kn calibration")


def vehicle_entry(draw: dict, result: dict, *, damping_true, motor_tau_true, warnings,
                  commanded_inertia=None) -> dict:
    """One vehicle's object of the fleet JSON from its draw and its hover's scenario result.

    damping_true / motor_tau_true: the scenario result's where it has them, else the given ones.
    commanded_inertia: per axis, the inertia the commanded torque sees (harness.fleet.run's
    ``commanded_inertia``: J itself where the onboard divides the motors' gains out, i.e. with ESC
    telemetry), reported beside the physical one (``inertia_commanded_*``); None: J.
    Estimates the scenario result does not carry are None."""
    damping_true = result.get("damping_true", damping_true)
    motor_tau_true = result.get("motor_tau_true", motor_tau_true)
    damping_est = result.get("damping_estimate")
    tau_est = result.get("motor_tau_estimate")
    errors = result.get("inertia_error_pct")
    truth, estimate = result.get("inertia_true"), result.get("inertia_estimate")
    commanded = (list(commanded_inertia) if truth and commanded_inertia
                 else (list(truth[:3]) if truth else None))
    commanded_errors = relative_error_pct(estimate[:3] if estimate else None, commanded)
    return _json_safe({
        "index": draw["index"],
        "name": draw["name"],
        "draw": draw,
        "inertia_true": result.get("inertia_true"),
        "inertia_estimate": result.get("inertia_estimate"),
        "inertia_error_pct": errors,
        "worst_inertia_error_pct": worst_abs((errors or [])[:3]),
        "inertia_commanded_true": commanded,
        "inertia_commanded_error_pct": commanded_errors,
        "worst_inertia_commanded_error_pct": worst_abs(commanded_errors or []),
        "damping_true": damping_true,
        "damping_estimate": damping_est,
        "damping_error_pct": relative_error_pct(damping_est, damping_true),
        "motor_tau_true": motor_tau_true,
        "motor_tau_estimate": tau_est,
        "motor_tau_error_pct": relative_error_pct(tau_est, motor_tau_true),
        "mass_true": result.get("mass_true"),
        "mass_estimate": result.get("mass_estimate"),
        "mass_error_pct": result.get("mass_error_pct"),
        "mass_identifiable": bool(draw.get("esc")),
        "mass_reason": "" if draw.get("esc") else MASS_WITHOUT_ESC,
        "tracking_rms": result.get("tracking_rms"),
        "diverged": bool(result.get("diverged", True)),
        "warnings": list(warnings),
        "wall_time_s": result.get("wall_time_s"),
        "error": result.get("error"),
    })


def _json_safe(value):
    """NaN and infinities become None (null): the fleet JSON is strict JSON that any reader takes."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def failed_entry(draw: dict, error: str, *, damping_true, motor_tau_true) -> dict:
    """The object of a vehicle whose flight could not be run to the end (a process failed)."""
    entry = vehicle_entry(draw, {"diverged": True, "error": error}, damping_true=damping_true,
                          motor_tau_true=motor_tau_true, warnings=[])
    return entry


def _fraction(flags) -> float | None:
    flags = list(flags)
    return sum(1 for f in flags if f) / len(flags) if flags else None


def _all_within(pairs, limit) -> bool | None:
    """True if every (error list or number) is within ``limit`` %; None if there is nothing to check
    (no vehicle has both the estimate and the truth)."""
    values = []
    for err in pairs:
        if err is None:
            continue
        values += [abs(e) for e in (err if isinstance(err, list) else [err]) if e is not None]
    if not values:
        return None
    return all(v <= limit for v in values)


def warning_counts(vehicles) -> dict:
    """{flag name: how many vehicles raised it in their last seconds}."""
    counts = {}
    for v in vehicles:
        for name in {w.split(" ", 1)[0] for w in v["warnings"]}:
            counts[name] = counts.get(name, 0) + 1
    return dict(sorted(counts.items()))


def fleet_summary(vehicles: list[dict]) -> dict:
    """The fleet's summary: ``within_Xpct`` are the fractions of the vehicles whose worst diagonal
    inertia element is within X % (a failed or diverged vehicle counts as outside), the worst
    errors are absolute, ``diverged`` counts the diverged vehicles; ``targets`` checks each target
    of docs/fleet.md (None where no vehicle carries the figure)."""
    n = len(vehicles)
    worst = [v["worst_inertia_error_pct"] if not v["diverged"] else None for v in vehicles]

    def within(pct):
        return _fraction(w is not None and w <= pct for w in worst) if n else None

    mass = [abs(v["mass_error_pct"]) if _finite(v["mass_error_pct"]) else None for v in vehicles]
    known_worst = [w for w in worst if w is not None]
    known_mass = [m for m in mass if m is not None]
    identifiable = [v for v in vehicles if v.get("mass_identifiable", True)]
    mass_identifiable = [abs(v["mass_error_pct"]) for v in identifiable if _finite(v["mass_error_pct"])]
    esc = [v for v in vehicles if v["draw"].get("esc")]
    no_esc = [v for v in vehicles if not v["draw"].get("esc")]
    # damping is checked only on the axes where the truth has it (a true D of 0 has no relative error)
    damping_errors = [v["damping_error_pct"] for v in vehicles if v["damping_error_pct"] is not None]
    targets = {
        "all_within_5pct": n > 0 and within(TARGET_ALL_WITHIN_PCT) == 1.0,
        "most_within_2pct": n > 0 and within(TARGET_MOST_WITHIN_PCT) >= TARGET_MOST_FRACTION,
        "none_diverged": not any(v["diverged"] for v in vehicles),
        "mass_within_1pct": n > 0 and len(known_mass) == n and max(known_mass) <= TARGET_MASS_PCT,
        "mass_within_1pct_where_identifiable": (bool(identifiable) and len(mass_identifiable) == len(identifiable)
                                                and max(mass_identifiable) <= TARGET_MASS_PCT),
        "motor_tau_within_20pct_with_esc": _all_within((v["motor_tau_error_pct"] for v in esc), TARGET_TAU_PCT_ESC),
        "motor_tau_within_30pct_without_esc": _all_within((v["motor_tau_error_pct"] for v in no_esc),
                                                          TARGET_TAU_PCT_NO_ESC),
        "damping_within_30pct": _all_within(damping_errors, TARGET_DAMPING_PCT),
        "no_late_warnings": not any(v["warnings"] for v in vehicles),
    }
    commanded = [v.get("worst_inertia_commanded_error_pct") if not v["diverged"] else None for v in vehicles]
    return {
        "count": n,
        "within_2pct": within(2.0),
        "within_5pct": within(5.0),
        "within_10pct": within(10.0),
        # the inertia as the commanded torque sees it (docs/fleet.md): what the rates determine
        # where no ESC telemetry measures the motors' gains
        "within_2pct_commanded": _fraction(w is not None and w <= 2.0 for w in commanded) if n else None,
        "within_5pct_commanded": _fraction(w is not None and w <= 5.0 for w in commanded) if n else None,
        "worst_inertia_error_pct": max(known_worst) if known_worst else None,
        "worst_mass_error_pct": max(known_mass) if known_mass else None,
        "worst_mass_error_pct_where_identifiable": max(mass_identifiable) if mass_identifiable else None,
        "mass_not_identifiable": n - len(identifiable),
        "diverged": sum(1 for v in vehicles if v["diverged"]),
        "failed": sum(1 for v in vehicles if v.get("error")),
        "with_warnings": sum(1 for v in vehicles if v["warnings"]),
        "warning_counts": warning_counts(vehicles),
        "targets": targets,
    }
