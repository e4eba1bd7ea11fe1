"""The vehicle end of the MAVLink parameter protocol, as a pure state machine.

``handle(msg)`` takes one received message and returns the messages to send back;
``poll(n)`` returns the next PARAM_VALUEs of a PARAM_REQUEST_LIST stream, so the
node paces the stream to fit its link. No I/O, no clock.

Protocol (https://mavlink.io/en/services/parameter.html):

- PARAM_REQUEST_LIST: (re)starts streaming every parameter, in table order.
- PARAM_REQUEST_READ: one PARAM_VALUE, by ``param_index`` when it is >= 0, else by name;
  an unknown one is answered by PARAM_ERROR (DOES_NOT_EXIST).
- PARAM_SET: always answered by PARAM_VALUE with the value now in force. A refused
  set echoes the unchanged value and is followed by PARAM_ERROR with the reason
  (read-only, out of range, NaN/inf, non-integer for INT32); an unknown name has no
  value to echo and gets PARAM_ERROR alone. (PARAM_ERROR is in pymavlink's common.xml,
  so there is no STATUSTEXT fallback; ``explain=True`` adds a STATUSTEXT with the
  human-readable reason after every PARAM_ERROR, for GCSs that ignore PARAM_ERROR.)

INT32 values are sent C-cast to float (ArduPilot's convention, which MAVProxy reads
as plain numbers; advertise MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST in
AUTOPILOT_VERSION and do not claim to be PX4, whose GCSs expect bytewise encoding).
The PARAM_SET ``param_type`` is not checked: the value is the number itself.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping

from protocol.dialect import mavlink
from protocol.params import PARAM_ID_LEN, PARAMS, ParamDef, ParamErrorCode, coerce, validate

__all__ = ["ParamServer", "param_id_bytes"]


def param_id_bytes(name: str) -> bytes:
    """A parameter name as MAVLink's char[16] (NUL-padded, unterminated at 16 characters).

    Names are ASCII; a name that came off the wire with other bytes (pymavlink decoded them with
    replacement characters) is echoed as UTF-8, cut to 16 bytes, so a refusal can always be sent.
    """
    return name.encode("utf-8", "replace")[:PARAM_ID_LEN]


class ParamServer:
    """Parameter table, current values and the protocol around them.

    ``values`` overrides defaults (e.g. loaded from persistence; each must pass
    :func:`protocol.params.validate`, else ValueError). ``on_set(name, value)`` is
    called after a PARAM_SET has been accepted and stored, with the stored value.
    With ``system_id``/``component_id`` set, messages targeted at another system or
    component are ignored (0 is broadcast). With ``explain`` every PARAM_ERROR is
    followed by a STATUSTEXT warning that gives the reason in words.
    """

    def __init__(
        self,
        table: tuple[ParamDef, ...] = PARAMS,
        values: Mapping[str, float] | None = None,
        on_set: Callable[[str, float | int], None] | None = None,
        *,
        system_id: int | None = None,
        component_id: int | None = None,
        explain: bool = False,
    ) -> None:
        self.table = tuple(table)
        self.param_count = len(self.table)
        self._index = {p.name: i for i, p in enumerate(self.table)}
        self.values: dict[str, float | int] = {p.name: coerce(p, p.default) for p in self.table}
        for name, value in (values or {}).items():
            ok, _, reason = validate(name, value, self.table)
            if not ok:
                raise ValueError(f"initial value refused: {reason}")
            self.values[name] = coerce(self.table[self._index[name]], value)
        self.on_set = on_set
        self.system_id = system_id
        self.component_id = component_id
        self.explain = explain
        self._stream: list[int] = []

    # -------------------------------------------------------------- messages out

    def param_value(self, index: int) -> mavlink.MAVLink_param_value_message:
        """PARAM_VALUE for the parameter at ``index``, carrying its current value."""
        p = self.table[index]
        return mavlink.MAVLink_param_value_message(
            param_id_bytes(p.name), float(self.values[p.name]), p.mav_type, self.param_count, index
        )

    def _refusal(self, msg, name: str, index: int, code: ParamErrorCode, reason: str) -> list:
        out = [
            mavlink.MAVLink_param_error_message(
                msg.get_srcSystem(), msg.get_srcComponent(), param_id_bytes(name), index, int(code)
            )
        ]
        if self.explain:
            out.append(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, reason.encode()[:50]))
        return out

    # -------------------------------------------------------------- messages in

    def _for_us(self, msg) -> bool:
        ts, tc = msg.target_system, msg.target_component
        return (self.system_id is None or ts in (0, self.system_id)) and (
            self.component_id is None or tc in (0, self.component_id)
        )

    def handle(self, msg) -> list:
        """Messages to send in answer to ``msg`` (empty for anything not ours)."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET") or not self._for_us(msg):
            return []
        if kind == "PARAM_REQUEST_LIST":
            self._stream = list(range(self.param_count))
            return []
        if kind == "PARAM_REQUEST_READ":
            return self._read(msg)
        return self._set(msg)

    def _read(self, msg) -> list:
        missing = ParamErrorCode.DOES_NOT_EXIST
        if msg.param_index >= 0:
            if msg.param_index < self.param_count:
                return [self.param_value(msg.param_index)]
            return self._refusal(msg, "", msg.param_index, missing, f"no parameter at index {msg.param_index}")
        index = self._index.get(msg.param_id)
        if index is None:
            return self._refusal(msg, msg.param_id, -1, missing, f"no parameter named {msg.param_id!r}")
        return [self.param_value(index)]

    def _set(self, msg) -> list:
        name = msg.param_id
        ok, code, reason = validate(name, msg.param_value, self.table)
        index = self._index.get(name)
        if index is None:
            return self._refusal(msg, name, -1, code, reason)
        if not ok:
            return [self.param_value(index), *self._refusal(msg, name, index, code, reason)]
        value = coerce(self.table[index], msg.param_value)
        self.values[name] = value
        if self.on_set is not None:
            self.on_set(name, value)
        return [self.param_value(index)]

    # -------------------------------------------------------------- streaming

    @property
    def streaming(self) -> bool:
        """True while a PARAM_REQUEST_LIST stream has values left to send."""
        return bool(self._stream)

    def poll(self, max_messages: int = 1) -> list:
        """The next (at most ``max_messages``) PARAM_VALUEs of the current list stream."""
        batch, self._stream = self._stream[:max_messages], self._stream[max_messages:]
        return [self.param_value(i) for i in batch]
