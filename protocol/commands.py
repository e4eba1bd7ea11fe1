"""Both ends of the MAVLink command protocol (COMMAND_LONG / COMMAND_INT -> COMMAND_ACK).

:class:`CommandServer` is pure: ``register`` a handler per MAV_CMD, ``handle(msg)``
returns the messages to send (COMMAND_ACK, and a STATUSTEXT when the handler gives
a reason). :func:`send_command` is the blocking client over a pymavlink connection.

Retransmission (https://mavlink.io/en/services/command.html): the sender resends a
command that got no ACK with ``confirmation`` raised by one. A resent command
(confirmation > 0, same parameters as the last one executed for that sender) is
answered again with the ACK it already got, without running a non-idempotent
handler twice. A command still running answers MAV_RESULT_IN_PROGRESS (with
progress in %), and the node sends the final ACK later with :meth:`CommandServer.ack`.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from protocol.dialect import mavlink

__all__ = ["CommandError", "CommandServer", "CommandTimeout", "command_name", "send_command"]

log = logging.getLogger(__name__)

# handler(params (7 floats), msg) -> (MAV_RESULT, progress 0..100 or None, reason text or "")
Handler = Callable[[tuple[float, ...], object], tuple[int, int | None, str]]


def command_name(command: int) -> str:
    """MAV_CMD_... name of ``command`` (or its number)."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


def _params(msg) -> tuple[float, ...]:
    if msg.get_type() == "COMMAND_INT":
        return (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


@dataclass(frozen=True)
class _Registration:
    handler: Handler
    idempotent: bool


class CommandServer:
    """Dispatch of received commands to registered handlers.

    With ``system_id``/``component_id`` set, commands targeted elsewhere are ignored
    (0 is broadcast). A handler that raises is answered MAV_RESULT_FAILED with the
    exception as the reason: a bad command never takes the node down.
    """

    def __init__(self, *, system_id: int | None = None, component_id: int | None = None) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self._handlers: dict[int, _Registration] = {}
        # (sender sysid, compid, command) -> (params, last answer) for retransmissions
        self._last: dict[tuple[int, int, int], tuple[tuple[float, ...], list]] = {}

    def register(self, command: int, handler: Handler, *, idempotent: bool = False) -> None:
        """Run ``handler`` for ``command``; an idempotent one is run again on retransmissions."""
        self._handlers[command] = _Registration(handler, idempotent)

    def ack(
        self,
        command: int,
        result: int,
        target_system: int,
        target_component: int,
        progress: int | None = None,
        reason: str = "",
    ) -> list:
        """COMMAND_ACK (and STATUSTEXT with ``reason``) for ``command`` from the given sender.

        Use it for the final result of a command that answered IN_PROGRESS; it also
        becomes the answer to later retransmissions of that command.
        """
        out = [mavlink.MAVLink_command_ack_message(command, result, progress or 0, 0, target_system, target_component)]
        if reason:
            ok = result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS)
            severity = mavlink.MAV_SEVERITY_INFO if ok else mavlink.MAV_SEVERITY_WARNING
            out.append(mavlink.MAVLink_statustext_message(severity, reason.encode("utf-8")[:50]))
        key = (target_system, target_component, command)
        if key in self._last:
            self._last[key] = (self._last[key][0], out)
        return out

    def _for_us(self, msg) -> bool:
        return (self.system_id is None or msg.target_system in (0, self.system_id)) and (
            self.component_id is None or msg.target_component in (0, self.component_id)
        )

    def handle(self, msg) -> list:
        """Messages to send in answer to ``msg`` (empty for anything but a command for us)."""
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT") or not self._for_us(msg):
            return []
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        command, params = msg.command, _params(msg)
        registration = self._handlers.get(command)
        if registration is None:
            return self.ack(command, mavlink.MAV_RESULT_UNSUPPORTED, *sender, reason="")
        key = (*sender, command)
        resent = getattr(msg, "confirmation", 0) > 0
        if resent and not registration.idempotent and key in self._last and self._last[key][0] == params:
            return self._last[key][1]
        try:
            result, progress, reason = registration.handler(params, msg)
        except Exception as e:  # a handler bug must not stop the loop
            log.exception("handler for %s failed", command_name(command))
            result, progress, reason = mavlink.MAV_RESULT_FAILED, None, f"{command_name(command)}: {e}"
        self._last[key] = (params, [])
        return self.ack(command, result, *sender, progress=progress, reason=reason)


class CommandError(Exception):
    """A command could not be completed."""


class CommandTimeout(CommandError):
    """No (final) COMMAND_ACK arrived."""


def send_command(
    conn,
    target: tuple[int, int],
    command: int,
    params: Sequence[float] = (),
    timeout: float = 1.0,
    retries: int = 3,
    *,
    progress: Callable[[int], None] | None = None,
    progress_timeout: float = 5.0,
):
    """Send COMMAND_LONG to ``target`` (sysid, compid) and return its final COMMAND_ACK.

    Without an ACK within ``timeout`` s the command is resent, ``retries`` times, with
    ``confirmation`` raised each time. IN_PROGRESS ACKs stop the resending, go to
    ``progress(percent)``, and each gives the command ``progress_timeout`` s more.
    The ACK is returned whatever its result (check ``ack.result``); raises
    CommandTimeout when no final ACK arrives.
    """
    if len(params) > 7:
        raise ValueError(f"COMMAND_LONG has 7 parameters, got {len(params)}")
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    target_system, target_component = target
    name = command_name(command)

    def is_answer(ack) -> bool:
        return (
            ack.command == command
            and ack.get_srcSystem() == target_system
            and target_component in (0, ack.get_srcComponent())
            and ack.target_system in (0, conn.mav.srcSystem)
        )

    for confirmation in range(retries + 1):
        conn.mav.send(mavlink.MAVLink_command_long_message(target_system, target_component, command, confirmation, *p))
        deadline = time.monotonic() + timeout
        running = False
        while (left := deadline - time.monotonic()) > 0:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=min(left, 0.05))
            if ack is None or not is_answer(ack):
                continue
            if ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
                return ack
            running = True
            deadline = time.monotonic() + progress_timeout
            if progress is not None:
                progress(ack.progress)
        if running:
            raise CommandTimeout(f"{name}: no result within {progress_timeout} s of its last progress report")
    raise CommandTimeout(f"{name}: no COMMAND_ACK after {retries + 1} tries")
