"""What the screens and ``arc-gcs watch`` show, computed from the model: plain data, no Textual.

The TUI's widgets and the CLI take these functions' results and only lay them out, so the
numbers a user sees are tested here without a screen.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from groundstation.model import AXES, LinkStats, MASS_MODE_NAMES, VehicleState
from protocol.dialect import mavlink

__all__ = ["Line", "OverviewView", "fmt", "fmt_si", "inertia_status", "overview", "summary"]

AXIS_NAMES = ("roll", "pitch", "yaw")
INERTIA_LABELS = ("Jxx", "Jyy", "Jzz")
PRODUCT_LABELS = ("Jyz", "Jxz", "Jxy")
DASH = "—"


def fmt(value: float | None, spec: str = ".3g", unit: str = "", none: str = DASH) -> str:
    """``value`` formatted with ``spec`` and ``unit``, or ``none`` when unknown or not finite."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return none
    text = format(value, spec)
    return f"{text} {unit}" if unit else text


def fmt_si(value: float | None, unit: str = "", none: str = DASH) -> str:
    """3 significant digits with a k/M prefix: 5.1 kB/s, 312 msg/s."""
    if value is None or not math.isfinite(value):
        return none
    for scale, prefix in ((1e6, "M"), (1e3, "k")):
        if abs(value) >= scale:
            return f"{value / scale:.3g} {prefix}{unit}"
    return f"{value:.3g} {unit}".rstrip()


def fmt_sci(value: float | None, none: str = DASH) -> str:
    """Engineering-style scientific notation that fits 9 columns: 5.620e-3."""
    if value is None or not math.isfinite(value):
        return none
    if value == 0.0:
        return "0"
    exp = int(math.floor(math.log10(abs(value))))
    if -2 <= exp <= 3:
        return f"{value:.4g}"
    return f"{value / 10 ** exp:.3f}e{exp}"


@dataclass(frozen=True)
class Line:
    """One row of a panel: label, value text, and a level (``ok``, ``warn``, ``alert``, ``bad``,
    ``info``, ``dim``, ``""``: widgets.LEVEL_STYLES)."""

    label: str
    value: str
    level: str = ""
    note: str = ""
    note_level: str = ""


@dataclass
class OverviewView:
    title: str = "no vehicle"
    estimates: list[Line] = field(default_factory=list)
    vehicle: list[Line] = field(default_factory=list)
    link: list[Line] = field(default_factory=list)
    inertia_status: Line | None = None  # one full-width row about the estimate (frozen, zero, ...), or None
    cpu_trend: list[float] = field(default_factory=list)
    battery_trend: list[float] = field(default_factory=list)


# axis state (VehicleState.axis_state) -> (word in the Estimates panel, level)
AXIS_STATE_NOTES = {
    "converged": ("converged", "ok"),
    "steady": ("steady", "ok"),
    "learning": ("learning", "warn"),
    "frozen": ("frozen", "alert"),
    "zero": ("feedback only", "info"),
    "implausible": ("implausible", "bad"),
    "stopped": ("stopped", "dim"),
}


def _state_note(state: str) -> tuple[str, str]:
    return AXIS_STATE_NOTES.get(state, (state, "dim"))


def inertia_status(v: VehicleState) -> Line | None:
    """The row under the panels that says what a flagged estimate means for the flight, or None."""
    states = {v.inertia_state(k) for k in range(3)}
    implausible = "implausible" in states or v.inertia_flags & mavlink.ARC_INERTIA_FLAG_IMPLAUSIBLE
    if "stopped" in states:
        return Line("", "adaptation stopped by the user: P baseline", "dim")
    if "zero" in states:
        return Line("", "feedback only (no estimate): calibrate to learn it", "info")
    if v.frozen and implausible:
        return Line("", "frozen on an implausible estimate: calibrate / reset", "bad")
    if v.frozen:
        return Line("", "frozen by monitor: resumes on the next excitation (or calibrate / reset)", "alert")
    if implausible:
        return Line("", "implausible (not physical): calibrate / reset", "bad")
    return None


def _estimates(v: VehicleState, axis: int) -> list[Line]:
    lines = []
    j = v.inertia_estimate()
    for k, label in enumerate(INERTIA_LABELS):
        value = fmt_sci(j[k]) if j is not None else DASH
        word, level = _state_note(v.axis_state(k))
        exc = v.excitation[k]
        note = f"exc {exc:.2f}  {word}" if exc else word
        lines.append(Line(label, f"{value} kg·m²" if j is not None else DASH, "", note, level))
    if v.param_count_inertia == 6:
        lines.append(Line("J×", "  ".join(f"{lbl} {fmt_sci(p)}" for lbl, p in zip(PRODUCT_LABELS, v.products))))
    if v.damping is not None and v.bias is not None:  # from an onboard that sends ARC_ACTUATOR
        lines.append(Line("D", "  ".join(f"{a} {fmt_sci(x)}" for a, x in zip(AXES, v.damping)), "", "N·m·s", "dim"))
        lines.append(Line("b", "  ".join(f"{a} {fmt_sci(x)}" for a, x in zip(AXES, v.bias)), "", "N·m", "dim"))
    mass = v.mass_estimate()
    if mass is not None and v.mass_variance is not None and v.mass_variance >= 0:
        sigma2 = 2.0 * math.sqrt(v.mass_variance)
        mass_text = f"{mass:.4f} ± {sigma2:.4f} kg"
    else:
        mass_text = fmt(mass, ".4f", "kg")
    mass_note = MASS_MODE_NAMES.get(v.mass_mode, "") if v.mass_mode is not None else ""
    lines.append(Line("mass", mass_text, "", mass_note, "dim"))
    lines.append(Line("kn", fmt(v.kn_estimate, ".4g", "N/(rad/s)²")))
    if v.motor_tau is not None:
        lines.append(motor_tau_line(v))
    err = v.tracking_error_rms(axis)
    lines.append(Line(f"e_{AXES[axis]}", fmt(err, ".3f", "rad/s rms"), "", AXIS_NAMES[axis], "dim"))
    return lines


def motor_tau_line(v: VehicleState) -> Line:
    """"motor T 31 ms (ESC, identified)": the actuator model's T, where it comes from, and whether
    the latest fit identified it (ARC_ACTUATOR)."""
    note = v.motor_tau_source_name or ""
    if v.motor_tau_identified:
        note += ", identified"
    elif v.motor_tau_estimate is not None and v.motor_tau_source != mavlink.ARC_MOTOR_TAU_SOURCE_PARAMETER:
        note += ", held"
    return Line("motor", f"T {1000.0 * v.motor_tau:.0f} ms", "", note, "ok" if v.motor_tau_identified else "dim")


def _vehicle(v: VehicleState, now: float) -> list[Line]:
    alive = v.alive(now)
    armed = "ARMED" if v.armed else "disarmed"
    adapt = "adapt on" if v.adapting else "adapt off"
    state = f"{v.mode_name} · {armed}"
    ctrl = f"{v.controller_name} · {adapt} · mod {v.modification_name}"
    cpu = v.cpu_load_pct
    cpu_level = "" if cpu is None else ("bad" if cpu > 90 else "warn" if cpu > 70 else "")
    bat = " ".join(
        (fmt(v.battery_voltage_v, ".2f", "V"), fmt(v.battery_current_a, ".1f", "A"), fmt(v.battery_remaining_pct, "d", "%"))
    )
    rem = v.battery_remaining_pct
    bat_level = "" if rem is None else ("bad" if rem < 15 else "warn" if rem < 30 else "")
    warnings = v.warnings()
    return [
        Line("state", state, ("warn" if v.armed else "") if alive else "bad", "" if alive else "no heartbeat", "bad"),
        Line("ctrl", ctrl, ""),
        Line("CPU", fmt(cpu, ".1f", "%"), cpu_level),
        Line("battery", bat, bat_level),
        Line("warn", ", ".join(warnings) if warnings else "none", "bad" if warnings else "dim"),
    ]


def _link(v: VehicleState | None, link: LinkStats, now: float, signing: bool) -> list[Line]:
    age = v.heartbeat_age(now) if v is not None else None
    age_level = "" if age is not None and age < 1.5 else ("warn" if age is not None and age < 3.0 else "bad")
    loss = link.loss_pct(now)
    loss_level = "bad" if loss > 10 else "warn" if loss > 1 else ""
    load = link.load_pct(now)
    capacity = f" of {fmt_si(link.capacity_bps, 'B/s')} ({load:.0f} %)" if load is not None else ""
    rejected = v.signing_rejected if v is not None else 0
    if link.signed:  # frames that arrived with a valid signature
        sign = f"signed {100.0 * link.signed / max(1, link.received):.0f} %"
    else:
        sign = "signing on" if signing else "unsigned"
    if rejected:
        sign += f", {rejected} rejected"
    return [
        Line("hb", f"{fmt(age, '.1f', 's')}  {fmt_si(link.msgs_per_s(now), 'msg/s')}", age_level,
             f"loss {loss:.1f} %", loss_level),
        Line("rate", f"{fmt_si(link.bytes_per_s(now), 'B/s')}{capacity}",
             "bad" if load is not None and load > 90 else "", sign, "warn" if rejected else "dim"),
    ]


def overview(v: VehicleState | None, link: LinkStats, now: float, *, axis: int = 0, signing: bool = False,
             n_vehicles: int = 1) -> OverviewView:
    """Everything the overview screen shows for vehicle ``v`` (None before any vehicle is seen)."""
    view = OverviewView()
    view.link = _link(v, link, now, signing)
    if v is None:
        view.title = "waiting for a vehicle heartbeat"
        return view
    which = f" ({n_vehicles} vehicles: v for next)" if n_vehicles > 1 else ""
    view.title = f"vehicle {v.sysid} {v.type_name}{which}"
    view.estimates = _estimates(v, axis)
    view.inertia_status = inertia_status(v)
    view.vehicle = _vehicle(v, now)
    view.cpu_trend = [s[1] for s in list(v.cpu_history.data)[-30:]]
    view.battery_trend = [s[1] for s in list(v.battery_history.data)[-30:] if math.isfinite(s[1])]
    return view


def summary(v: VehicleState | None, link: LinkStats, now: float) -> dict:
    """The ``arc-gcs watch --json`` object (one per second); unknown values are null."""
    j = v.inertia_estimate() if v is not None else None
    age = v.heartbeat_age(now) if v is not None else None
    out = {
        "sysid": v.sysid if v is not None else None,
        "mode": v.mode_name if v is not None and v.custom_mode is not None else None,
        "armed": v.armed if v is not None and v.heartbeats else None,
        "inertia_estimate": list(j) if j is not None else None,
        "inertia_products": list(v.products) if v is not None and v.param_count_inertia == 6 else None,
        "converged": [v.converged(k) for k in range(3)] if v is not None else None,
        "inertia_state": [v.inertia_state(k) for k in range(3)] if v is not None and v.inertia is not None else None,
        "inertia_flags": v.inertia_flag_names if v is not None and v.inertia is not None else None,
        "mass_estimate": v.mass_estimate() if v is not None else None,
        "mass_variance": v.mass_variance if v is not None else None,
        "kn_estimate": v.kn_estimate if v is not None else None,
        "motor_tau": v.motor_tau if v is not None else None,
        "motor_tau_source": v.motor_tau_source_name if v is not None else None,
        "motor_tau_identified": v.motor_tau_identified if v is not None and v.motor_tau is not None else None,
        "damping_estimate": list(v.damping) if v is not None and v.damping is not None else None,
        "bias_estimate": list(v.bias) if v is not None and v.bias is not None else None,
        "controller": v.controller_name if v is not None and v.controller is not None else None,
        "adapting": v.adapting if v is not None and v.inertia is not None else None,
        "cpu_load_pct": v.cpu_load_pct if v is not None else None,
        "battery_voltage_v": v.battery_voltage_v if v is not None else None,
        "battery_current_a": v.battery_current_a if v is not None else None,
        "battery_remaining_pct": v.battery_remaining_pct if v is not None else None,
        "warnings": v.warnings() if v is not None else [],
        "link": {
            "heartbeat_age_s": round(age, 3) if age is not None else None,
            "msgs_per_s": round(link.msgs_per_s(now), 1),
            "bytes_per_s": round(link.bytes_per_s(now), 1),
            "packet_loss_pct": round(link.loss_pct(now), 2),
            "received": link.received,
            "lost": link.lost,
        },
    }
    return out
