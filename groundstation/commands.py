"""The ground station's command registry and the tracker of sent commands.

:data:`ACTIONS` is the one list of things a user can ask the vehicle to do. The TUI makes
its key bindings, help screen and command palette from it, and the CLI its ``cmd``
sub-commands, so adding a command is one line here. An action is either a MAVLink command
(COMMAND_LONG with fixed parameters plus the user's arguments in their slots) or a parameter
change (PARAM_SET, e.g. switching the controller is ``ARC_CTRL``).

:class:`CommandTracker` sends COMMAND_LONG, resends it with ``confirmation`` raised by one when
no COMMAND_ACK arrives within ``timeout`` s (https://mavlink.io/en/services/command.html),
follows MAV_RESULT_IN_PROGRESS with its progress, and keeps the result of every command. Like
:class:`groundstation.params.ParamSync` it is pure: ``tick(now)`` returns what to send.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

from protocol.commands import command_name
from protocol.dialect import mavlink
from protocol.params import by_name

__all__ = ["ACTIONS", "Action", "Arg", "CommandEvent", "CommandState", "CommandTracker", "action", "result_name"]


@dataclass(frozen=True)
class Arg:
    """One user argument of an action: a number, or one of ``choices`` ((value, label) pairs)."""

    name: str
    default: float | None
    unit: str = ""
    min: float = float("-inf")
    max: float = float("inf")
    slot: int = 0  # COMMAND_LONG param index 0..6 (param1..param7)
    choices: tuple[tuple[int, str], ...] = ()

    def parse(self, text: str) -> float:
        """The value ``text`` names (a number, or a choice's label); ValueError saying why not."""
        text = text.strip()
        for value, label in self.choices:
            if text.lower() in (label.lower(), label.lower().split()[0]):
                return float(value)
        try:
            value = float(text)
        except ValueError:
            expected = ", ".join(label for _, label in self.choices) if self.choices else "a number"
            raise ValueError(f"{self.name}: {text!r} is not {expected}") from None
        if self.choices and int(value) not in [v for v, _ in self.choices]:
            raise ValueError(f"{self.name}: {text} is not one of " + ", ".join(f"{v} ({lbl})" for v, lbl in self.choices))
        if not self.min <= value <= self.max:
            raise ValueError(f"{self.name}: {value:g} outside [{self.min:g}, {self.max:g}] {self.unit}".rstrip())
        return value


@dataclass(frozen=True)
class Action:
    """Something the user can ask of the vehicle; see the module docstring."""

    id: str          # CLI name and TUI action id
    title: str       # what the UI calls it
    key: str         # the TUI key
    help: str        # one line for the help screen and the palette
    command: int | None = None          # MAV_CMD, for command actions
    params: tuple[float, ...] = ()      # fixed COMMAND_LONG param1..
    args: tuple[Arg, ...] = ()
    param: str | None = None            # parameter actions: PARAM_SET of this name to the first argument
    confirm: bool = False               # ask before doing it

    def build(self, values: tuple[float, ...] = ()) -> tuple:
        """``("command", MAV_CMD, (p1..p7))`` or ``("param", NAME, value)`` for the argument values."""
        if len(values) != len(self.args):
            raise ValueError(f"{self.id} takes {len(self.args)} argument(s), got {len(values)}")
        if self.param is not None:
            return ("param", self.param, values[0])
        p = list(self.params) + [0.0] * (7 - len(self.params))
        for arg, value in zip(self.args, values):
            p[arg.slot] = float(value)
        return ("command", self.command, tuple(float(x) for x in p))


_CTRL = by_name("ARC_CTRL")

# The registry: one line per command.
ACTIONS: tuple[Action, ...] = (
    Action("arm", "Arm", "a", "Arm the motors", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
    Action("disarm", "Disarm", "d", "Disarm the motors (asks first)", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,),
           confirm=True),
    Action("takeoff", "Take off", "t", "Take off to an altitude", mavlink.MAV_CMD_NAV_TAKEOFF,
           args=(Arg("altitude", 1.5, "m", 0.2, 100.0, slot=6),)),
    Action("land", "Land", "l", "Land where the vehicle is", mavlink.MAV_CMD_NAV_LAND),
    Action("calibrate", "Calibrate", "c", "Start the calibration manoeuvre (excites each axis, reports progress)",
           mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, (1,)),
    Action("stop-calibration", "Stop calibration", "C", "Stop the calibration manoeuvre",
           mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, (0,)),
    Action("reset", "Reset estimates", "r", "Forget the inertia, mass and motor-gain estimates (asks first)",
           mavlink.MAV_CMD_ARC_RESET_ESTIMATES, (0,), confirm=True),
    Action("controller", "Switch controller", "s", "Choose the rate controller (P baseline, MRAC, composite)",
           mavlink.MAV_CMD_ARC_SET_CONTROLLER,
           args=(Arg("controller", None, min=_CTRL.min, max=_CTRL.max, slot=0, choices=_CTRL.choices),)),
    Action("kn-calibrate", "Calibrate kn", "k", "Calibrate the thrust constant in hover with the weighed mass (eq. 6.13)",
           mavlink.MAV_CMD_ARC_KN_CALIBRATE, (0.0, 0.0, 1.0), args=(Arg("mass", None, "kg", 0.01, 100.0, slot=0),)),
)
_BY_ID = {a.id: a for a in ACTIONS}


def action(action_id: str) -> Action:
    """The registered action ``action_id``; KeyError if none."""
    return _BY_ID[action_id]


def result_name(result: int | None) -> str:
    """``accepted``, ``denied``, ``in progress``, ... for a MAV_RESULT."""
    if result is None:
        return "sent"
    entry = mavlink.enums["MAV_RESULT"].get(result)
    if entry is None:
        return f"result {result}"
    return entry.name.removeprefix("MAV_RESULT_").replace("_", " ").lower()


SENT, TIMEOUT = "sent", "timeout"


@dataclass(frozen=True)
class CommandState:
    action: str
    command: int
    params: tuple[float, ...]
    status: str            # sent | in progress | accepted | denied | failed | unsupported | ... | timeout
    sent_t: float
    updated_t: float
    progress: int | None = None
    result: int | None = None
    tries: int = 1

    @property
    def name(self) -> str:
        return command_name(self.command).removeprefix("MAV_CMD_")

    @property
    def done(self) -> bool:
        return self.status not in (SENT, "in progress")

    @property
    def ok(self) -> bool:
        return self.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS)


@dataclass(frozen=True)
class CommandEvent:
    sysid: int
    state: CommandState


class CommandTracker:
    """Commands sent to one vehicle and their acknowledgements; see the module docstring."""

    def __init__(self, sysid: int, compid: int = 1, *, gcs_sysid: int = 255, gcs_compid: int = 190,
                 timeout: float = 1.0, retries: int = 3) -> None:
        self.sysid = sysid
        self.target_component = compid
        self.gcs_sysid = gcs_sysid
        self.gcs_compid = gcs_compid
        self.timeout = timeout
        self.retries = retries
        self.states: dict[int, CommandState] = {}   # MAV_CMD -> latest
        self.log: deque[CommandState] = deque(maxlen=200)  # every finished command, oldest first
        self._out: list = []
        self._events: list = []

    def _message(self, command: int, params, confirmation: int):
        return mavlink.MAVLink_command_long_message(self.sysid, self.target_component, command, confirmation, *params)

    def _update(self, state: CommandState) -> None:
        self.states[state.command] = state
        if state.done:
            self.log.append(state)
        self._events.append(CommandEvent(self.sysid, state))

    def send(self, action_id: str, command: int, params, now: float) -> CommandState:
        """Send COMMAND_LONG ``command`` (7 params) to the vehicle."""
        params = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        self._out.append(self._message(command, params, 0))
        state = CommandState(action_id, command, params, SENT, now, now)
        self._update(state)
        return state

    def handle(self, msg, now: float) -> list:
        if msg.get_type() != "COMMAND_ACK":
            return []
        state = self.states.get(msg.command)
        target = getattr(msg, "target_system", 0)
        if state is None or state.done or target not in (0, self.gcs_sysid):
            return []
        progress = msg.progress if msg.result == mavlink.MAV_RESULT_IN_PROGRESS else state.progress
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS and progress is not None and progress > 100:
            progress = None  # 255: progress unknown
        self._update(replace(state, status=result_name(msg.result), result=msg.result, progress=progress,
                             updated_t=now))
        return self.take_events()

    def tick(self, now: float) -> list:
        for state in list(self.states.values()):
            if state.status != SENT or now - state.updated_t < self.timeout:
                continue
            if state.tries > self.retries:
                self._update(replace(state, status=TIMEOUT, updated_t=now))
            else:
                self._out.append(self._message(state.command, state.params, state.tries))
                self.states[state.command] = replace(state, tries=state.tries + 1, updated_t=now)
        out, self._out[:] = list(self._out), []
        return out

    def take_events(self) -> list:
        events, self._events[:] = list(self._events), []
        return events

    def latest(self) -> CommandState | None:
        """The most recently sent or answered command."""
        return max(self.states.values(), key=lambda s: s.updated_t, default=None)
