"""A stock autopilot's rate gains as ARC's observer reports them, and applying ARC's suggestion.

The observer (a companion-computer process beside a PX4 or ArduPilot autopilot) sends one
ARC_AUTOPILOT_GAIN per rate parameter (the autopilot's current value, ARC's suggestion, index
of count) and one ARC_AUTOPILOT_AXIS per body axis (what is identified, the predicted
closed-loop figures of the current gains and of the suggestion, or why there is none).
:class:`ObservedAutopilot` keeps them, one per observer, together with the autopilot's own
HEARTBEAT / EXTENDED_SYS_STATE (is it landed?) and its PARAM_VALUE / PARAM_ERROR answers.

:meth:`ObservedAutopilot.plan` says which PARAM_SETs applying the suggestion takes (to the
autopilot's system and component, only parameters with a suggestion that differs), or why it
refuses (the set incomplete, no suggestion, the vehicle not known to be landed unless
overridden). :meth:`ObservedAutopilot.apply` sends them with the retries of
:class:`~groundstation.params.ParamSync`; a set the autopilot echoes is then read back with
PARAM_REQUEST_READ, and a refused one (PARAM_ERROR, its old value echoed, no answer) keeps its
reason. Like the rest of the model this never blocks, reads no clock and draws nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from groundstation.params import CONFIRMED, FAILED, ParamEvent, ParamSync
from protocol.dialect import mavlink
from protocol.params import float32

__all__ = [
    "AXIS_NAMES", "ApplyEvent", "ApplyPlan", "AxisFigures", "GainRow", "ObservedAutopilot", "PlannedSet",
    "autopilot_name", "axis_table", "columns", "gain_table", "landed_name", "summary",
]

AXIS_NAMES = ("roll", "pitch", "yaw")
STALE_S = 3.0          # the autopilot's state is unknown when its last HEARTBEAT is older than this
READ_TIMEOUT_S = 1.0   # s per PARAM_REQUEST_READ of the read-back
READ_TRIES = 3
FIGURE_KEYS = ("rise_time", "overshoot", "phase_margin")
PENDING, READING, APPLIED, REFUSED = "pending", "reading back", "applied", "refused"

_LANDED = {
    mavlink.MAV_LANDED_STATE_ON_GROUND: "on ground",
    mavlink.MAV_LANDED_STATE_IN_AIR: "in air",
    mavlink.MAV_LANDED_STATE_TAKEOFF: "taking off",
    mavlink.MAV_LANDED_STATE_LANDING: "landing",
}
_AUTOPILOTS = {mavlink.MAV_AUTOPILOT_PX4: "PX4", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}


def autopilot_name(code: int | None) -> str:
    """PX4, ArduPilot, or the MAV_AUTOPILOT number."""
    if code is None:
        return "autopilot"
    return _AUTOPILOTS.get(code, f"autopilot type {code}")


def landed_name(state: int | None) -> str:
    return "unknown" if state is None else _LANDED.get(state, "undefined")


def _number(x: float) -> float | None:
    """NaN (and infinities) mean "none" in the observer's messages."""
    return float(x) if x is not None and math.isfinite(x) else None


@dataclass
class GainRow:
    """One rate parameter: the autopilot's value, ARC's suggestion, and what applying it did."""

    name: str
    axis: int | None
    index: int
    current: float | None = None
    suggested: float | None = None
    readback: float | None = None
    status: str = ""        # "", pending, reading back, applied, refused
    reason: str = ""

    @property
    def difference_pct(self) -> float | None:
        """(suggested - current) / |current| in %; None without both or with a zero current."""
        if self.current is None or self.suggested is None or self.current == 0.0:
            return None
        return 100.0 * (self.suggested - self.current) / abs(self.current)

    @property
    def differs(self) -> bool:
        return self.suggested is not None and (self.current is None or float32(self.suggested) != float32(self.current))

    @property
    def axis_name(self) -> str:
        return AXIS_NAMES[self.axis] if self.axis is not None and 0 <= self.axis < 3 else "-"


@dataclass
class AxisFigures:
    """One body axis: the identified model and the predicted rate-loop figures (None: not computed)."""

    axis: int
    flags: int = 0
    effectiveness: float | None = None
    time_constant: float | None = None
    damping: float | None = None
    r2_holdout: float | None = None
    current: tuple[float | None, float | None, float | None] = (None, None, None)    # rise s, overshoot %, PM deg
    suggested: tuple[float | None, float | None, float | None] = (None, None, None)
    reason: str = ""

    @property
    def has_suggestion(self) -> bool:
        return bool(self.flags & mavlink.ARC_AUTOPILOT_AXIS_FLAG_SUGGESTION)

    @property
    def current_checked(self) -> bool:
        return bool(self.flags & mavlink.ARC_AUTOPILOT_AXIS_FLAG_CURRENT_CHECKED)

    @property
    def name(self) -> str:
        return AXIS_NAMES[self.axis] if 0 <= self.axis < 3 else str(self.axis)


@dataclass(frozen=True)
class PlannedSet:
    name: str
    value: float
    current: float | None
    target_system: int
    target_component: int


@dataclass(frozen=True)
class ApplyPlan:
    """The PARAM_SETs applying the suggestion takes, or why not (``refused`` non-empty: send nothing)."""

    sets: tuple[PlannedSet, ...] = ()
    refused: str = ""
    unchanged: tuple[str, ...] = ()   # suggested values the autopilot already has
    landed: str = ""                  # how the landed state was judged

    @property
    def ok(self) -> bool:
        return not self.refused and bool(self.sets)


@dataclass(frozen=True)
class ApplyEvent:
    """One parameter of an apply changed state (pending, reading back, applied, refused)."""

    sysid: int
    name: str
    status: str
    value: float | None = None
    reason: str = ""


@dataclass
class ObservedAutopilot:
    """What one observer (``observer`` = its (system, component)) reports of the autopilot beside it."""

    observer: tuple[int, int]
    target_system: int | None = None
    target_component: int | None = None
    autopilot: int | None = None
    count: int | None = None
    gains: dict[str, GainRow] = field(default_factory=dict)
    axes: dict[int, AxisFigures] = field(default_factory=dict)
    landed_state: int | None = None       # EXTENDED_SYS_STATE.landed_state of the autopilot
    armed: bool | None = None             # from the autopilot's HEARTBEAT
    heartbeat_t: float | None = None      # the autopilot's last HEARTBEAT
    observer_t: float | None = None       # the observer's last message
    landed_t: float | None = None
    problem: str = ""                     # the last malformed report, for the user
    _by_index: dict[int, str] = field(default_factory=dict)
    _params: ParamSync | None = None
    _reads: dict[str, tuple[float, int, float]] = field(default_factory=dict)  # name: (sent_t, tries, expected)
    _events: list = field(default_factory=list)

    # ------------------------------------------------------------ reports in

    def handle(self, msg, now: float) -> list:
        """Take a message from the observer or from the autopilot; return ApplyEvents it caused."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == self.observer:
            self.observer_t = now
            if kind == "ARC_AUTOPILOT_GAIN":
                self._gain(msg)
            elif kind == "ARC_AUTOPILOT_AXIS":
                self._axis(msg)
        if self.target_system is not None and self.is_autopilot(*src):
            if kind == "HEARTBEAT" and msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                self.heartbeat_t = now
                self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "EXTENDED_SYS_STATE":
                self.landed_state, self.landed_t = msg.landed_state, now
            elif kind in ("PARAM_VALUE", "PARAM_ERROR") and self._params is not None:
                self._param_answer(msg, now)
        return self.take_events()

    def is_autopilot(self, sysid: int, compid: int) -> bool:
        return sysid == self.target_system and self.target_component in (0, compid)

    def _gain(self, msg) -> None:
        name = msg.param_id
        if not msg.target_system or not name or msg.count == 0 or msg.index >= msg.count:
            self.problem = (f"malformed ARC_AUTOPILOT_GAIN {name or '(no name)'}: system {msg.target_system}, "
                            f"index {msg.index} of {msg.count}")
            return
        if (msg.target_system, msg.target_component) != (self.target_system, self.target_component) \
                or msg.count != self.count:
            self._new_set(msg.target_system, msg.target_component, msg.count)
        self.autopilot = msg.autopilot
        old = self._by_index.get(msg.index)
        if old is not None and old != name:
            self.gains.pop(old, None)
        self._by_index[msg.index] = name
        row = self.gains.get(name)
        if row is None:
            row = self.gains[name] = GainRow(name, None, msg.index)
        row.axis = msg.axis if msg.axis < 3 else None
        row.index = msg.index
        row.current = _number(msg.current)
        row.suggested = _number(msg.suggested)

    def _new_set(self, system: int, component: int, count: int) -> None:
        if (system, component) != (self.target_system, self.target_component):
            self.gains.clear()
            self._by_index.clear()
            self.landed_state = self.armed = self.heartbeat_t = self.landed_t = None
            self._params = None
            self._reads.clear()
        else:  # a set of another size from the same autopilot: drop the rows past its end
            for index in [i for i in self._by_index if i >= count]:
                self.gains.pop(self._by_index.pop(index), None)
        self.target_system, self.target_component, self.count = system, component, count

    def _axis(self, msg) -> None:
        if msg.axis > 2:
            self.problem = f"malformed ARC_AUTOPILOT_AXIS: axis {msg.axis}"
            return
        self.axes[msg.axis] = AxisFigures(
            msg.axis, msg.flags, _number(msg.effectiveness), _number(msg.time_constant), _number(msg.damping),
            _number(msg.r2_holdout),
            (_number(msg.current_rise_time), _number(msg.current_overshoot), _number(msg.current_phase_margin)),
            (_number(msg.suggested_rise_time), _number(msg.suggested_overshoot),
             _number(msg.suggested_phase_margin)),
            msg.reason.strip(),
        )

    # ------------------------------------------------------------ what is known

    @property
    def complete(self) -> bool:
        """Every parameter of the set and every axis its parameters name have been reported."""
        if self.count is None or len(self._by_index) < self.count:
            return False
        return all(row.axis in self.axes for row in self.gains.values() if row.axis is not None)

    def rows(self) -> list[GainRow]:
        """The parameters in the observer's order."""
        return sorted(self.gains.values(), key=lambda r: r.index)

    @property
    def description(self) -> str:
        who = autopilot_name(self.autopilot)
        if self.target_system is None:
            return f"{who} (not named yet) seen by the observer {self.observer[0]}/{self.observer[1]}"
        return f"{who} {self.target_system}/{self.target_component}"

    def landed(self, now: float) -> tuple[bool, str]:
        """(known landed, how it was judged): EXTENDED_SYS_STATE while the autopilot sends it, else
        disarmed (a landed state older than STALE_S is not taken: the autopilot may have rebooted)."""
        if self.heartbeat_t is None and self.landed_t is None:
            return False, f"unknown: no HEARTBEAT or EXTENDED_SYS_STATE from {self.description}"
        last = max(t for t in (self.heartbeat_t, self.landed_t) if t is not None)
        if now - last > STALE_S:
            return False, f"unknown: nothing from {self.description} for {now - last:.0f} s"
        if self.landed_t is not None and now - self.landed_t <= STALE_S and self.landed_state in _LANDED:
            state = self.landed_state
            return state == mavlink.MAV_LANDED_STATE_ON_GROUND, landed_name(state)
        if self.armed is False:
            return True, "disarmed"
        if self.armed:
            return False, "unknown: armed, no landed state (EXTENDED_SYS_STATE)"
        return False, "unknown"

    @property
    def applying(self) -> bool:
        return any(row.status in (PENDING, READING) for row in self.gains.values())

    # ------------------------------------------------------------ apply

    def plan(self, now: float, *, in_flight: bool = False) -> ApplyPlan:
        """The PARAM_SETs that apply the suggestion, or why none are sent."""
        landed, how = self.landed(now)
        if self.target_system is None or not self.complete:
            have = len(self._by_index)
            return ApplyPlan(refused=f"the observer's set is not complete ({have} of {self.count or '?'} "
                                     f"parameters, {len(self.axes)} axes)", landed=how)
        if self.applying:
            return ApplyPlan(refused="an apply is still in progress", landed=how)
        suggested = [row for row in self.rows() if row.suggested is not None]
        if not suggested:
            reasons = "; ".join(f"{a.name}: {a.reason}" for a in sorted(self.axes.values(), key=lambda a: a.axis)
                                if a.reason)
            return ApplyPlan(refused="no suggestion offered" + (f" ({reasons})" if reasons else ""), landed=how)
        sets = tuple(PlannedSet(r.name, r.suggested, r.current, self.target_system, self.target_component)
                     for r in suggested if r.differs)
        unchanged = tuple(r.name for r in suggested if not r.differs)
        if not sets:
            return ApplyPlan(refused="the autopilot already has ARC's suggestion", unchanged=unchanged, landed=how)
        if not landed and not in_flight:
            return ApplyPlan(sets, refused=f"the vehicle is not known to be landed ({how})", unchanged=unchanged,
                             landed=how)
        return ApplyPlan(sets, unchanged=unchanged, landed=how)

    def apply(self, plan: ApplyPlan, now: float) -> list[str]:
        """Send the plan's PARAM_SETs (nothing for a refused plan); return the names sent."""
        if not plan.ok:
            return []
        if self._params is None or (self._params.sysid, self._params.target_component) != (
                self.target_system, self.target_component):
            self._params = ParamSync(self.target_system, self.target_component, table=())
        sent = []
        for s in plan.sets:
            row = self.gains.get(s.name)
            if row is None or (s.target_system, s.target_component) != (self.target_system, self.target_component):
                continue
            self._params.set(s.name, s.value, now, check=False)
            row.status, row.reason, row.readback = PENDING, "", None
            self._reads.pop(s.name, None)
            self._emit(row)
            sent.append(s.name)
        self._params.take_events()
        return sent

    def _emit(self, row: GainRow) -> None:
        self._events.append(ApplyEvent(self.target_system or 0, row.name, row.status, row.readback, row.reason))

    def _finish(self, row: GainRow, status: str, reason: str = "") -> None:
        row.status, row.reason = status, reason
        self._reads.pop(row.name, None)
        self._emit(row)

    def _param_answer(self, msg, now: float) -> None:
        name = msg.param_id
        read = self._reads.get(name)
        row = self.gains.get(name)
        if read is not None and row is not None and msg.get_type() == "PARAM_VALUE":
            row.readback = float(msg.param_value)
            if float32(row.readback) == float32(read[2]):
                self._finish(row, APPLIED)
            else:
                self._finish(row, REFUSED, f"read back {row.readback:g}, not {read[2]:g}")
            return
        for event in self._params.handle(msg, now):
            self._edit_event(event, now)

    def _edit_event(self, event: ParamEvent, now: float) -> None:
        row = self.gains.get(event.name)
        if row is None or row.status != PENDING:
            return
        if event.status == CONFIRMED:  # echoed: read it back
            row.status = READING
            edit = self._params.edits[event.name]
            self._reads[event.name] = (now, 1, edit.value)
            self._params.read(event.name)
            self._emit(row)
        elif event.status == FAILED:
            row.readback = _number(self._params.values.get(event.name, math.nan))
            self._finish(row, REFUSED, event.reason.replace("the vehicle", "the autopilot"))

    def tick(self, now: float) -> list:
        """Retries (PARAM_SET, read-back): the messages to send now."""
        if self._params is None:
            return []
        for name, (sent_t, tries, expected) in list(self._reads.items()):
            if now - sent_t < READ_TIMEOUT_S:
                continue
            row = self.gains[name]
            if tries >= READ_TRIES:
                self._finish(row, REFUSED, f"echoed, but no answer to PARAM_REQUEST_READ after {tries} tries")
            else:
                self._reads[name] = (now, tries + 1, expected)
                self._params.read(name)
        out = self._params.tick(now)
        for event in self._params.take_events():  # sets that ran out of retries
            self._edit_event(event, now)
        return out

    def take_events(self) -> list:
        events, self._events[:] = list(self._events), []
        return events


# ---------------------------------------------------------------- plain-text and JSON views


def _fmt(x: float | None, spec: str = ".4g", unit: str = "") -> str:
    return "-" if x is None else f"{x:{spec}}{unit}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x:+.1f}%"


def gain_table(ap: ObservedAutopilot) -> list[tuple[str, ...]]:
    """Rows of the gain table: name, axis, current, suggested, difference, read back, status."""
    rows = [("parameter", "axis", "current", "suggested", "diff", "read back", "status")]
    for r in ap.rows():
        status = r.status + (f": {r.reason}" if r.reason else "")
        rows.append((r.name, r.axis_name, _fmt(r.current), _fmt(r.suggested), _pct(r.difference_pct),
                     _fmt(r.readback), status))
    return rows


def axis_table(ap: ObservedAutopilot) -> list[tuple[str, ...]]:
    """Rows of the predicted closed-loop figures per axis, current -> suggested, or the reason for none."""
    rows = [("axis", "rise time s", "overshoot %", "phase margin deg", "note")]
    for a in sorted(ap.axes.values(), key=lambda a: a.axis):
        figs = []
        for k, spec in enumerate((".3f", ".1f", ".0f")):
            cur, sug = a.current[k], a.suggested[k]
            figs.append(f"{_fmt(cur, spec)} -> {_fmt(sug, spec)}" if a.has_suggestion else _fmt(cur, spec))
        note = a.reason or ("" if a.has_suggestion else "no suggestion")
        rows.append((a.name, *figs, note))
    return rows


def columns(rows: list[tuple[str, ...]]) -> list[str]:
    """Rows as left-aligned columns (the last one as is)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1] for r in rows]


def _g(x: float | None) -> float | None:
    """A float32 value as the autopilot holds it (7 significant digits), None kept."""
    return None if x is None else float(f"{x:.7g}")


def summary(ap: ObservedAutopilot, now: float) -> dict:
    """The observed autopilot as JSON-ready data (None for what is unknown)."""
    landed, how = ap.landed(now)
    return {
        "autopilot": autopilot_name(ap.autopilot), "target_system": ap.target_system,
        "target_component": ap.target_component, "observer": list(ap.observer), "complete": ap.complete,
        "landed": landed, "landed_reason": how,
        "gains": [{"name": r.name, "axis": r.axis_name if r.axis is not None else None, "current": _g(r.current),
                   "suggested": _g(r.suggested), "difference_pct": _g(r.difference_pct), "read_back": _g(r.readback),
                   "status": r.status or None, "reason": r.reason or None} for r in ap.rows()],
        "axes": [{"axis": a.name, "identified": {"effectiveness": _g(a.effectiveness),
                                                 "time_constant": _g(a.time_constant), "damping": _g(a.damping),
                                                 "r2_holdout": _g(a.r2_holdout)},
                  "suggestion": a.has_suggestion,
                  "current": dict(zip(FIGURE_KEYS, map(_g, a.current))),
                  "suggested": dict(zip(FIGURE_KEYS, map(_g, a.suggested))),
                  "reason": a.reason or None} for a in sorted(ap.axes.values(), key=lambda a: a.axis)],
    }
