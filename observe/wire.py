"""The stream's hot messages straight from their frames (no pymavlink objects), the rest through the dialect.

pymavlink takes about 140 us to parse one message on a loaded 2-core machine; a 250 Hz stream of six
messages would cost a fifth of a core in parsing alone. Frames are split and CRC-checked by
protocol.hil_codec.FrameReader (fastcrc); the kinds the mapping keeps (identify.logs.mavlink_messages
FIELDS) are unpacked with the dialect's own struct and read through a light view with the message's
field names; every other message (HEARTBEAT, COMMAND_ACK, PARAM_VALUE, ...) is decoded into a
pymavlink object by protocol.hil_codec.parse_slow.
"""

from __future__ import annotations

from identify.logs.mavlink_messages import FIELDS
from protocol.dialect import mavlink

__all__ = ["HOT", "View", "view"]


class View:
    """A message's fields by name over its unpacked payload (what FIELDS' extractors read)."""

    __slots__ = ("_t", "_layout", "_kind")

    def __init__(self, kind: str, layout: dict, values: tuple) -> None:
        self._kind, self._layout, self._t = kind, layout, values

    def __getattr__(self, name):
        try:
            i, n = self._layout[name]
        except KeyError:
            raise AttributeError(name) from None
        return list(self._t[i:i + n]) if n else self._t[i]

    def get_type(self) -> str:
        return self._kind


def _hot() -> dict[int, tuple[str, object, int, dict]]:
    table = {}
    for kind in FIELDS:
        msgid = getattr(mavlink, f"MAVLINK_MSG_ID_{kind}", None)
        if msgid is None:
            continue
        cls = mavlink.mavlink_map[msgid]
        # wire order of the fields, with array lengths (pymavlink: ordered_fieldnames + lengths in that order)
        layout, index = {}, 0
        for name, length in zip(cls.ordered_fieldnames, cls.lengths):
            ftype = cls.fieldtypes[cls.fieldnames.index(name)]
            is_array = length > 1 and ftype != "char"
            layout[name] = (index, length if is_array else 0)
            index += length if is_array else 1
        table[msgid] = (kind, cls.unpacker, cls.unpacker.size, layout)
    return table


HOT = _hot()


def view(msgid: int, payload: bytes) -> View | None:
    """A View of a hot message's (zero-padded) payload, or None for another kind."""
    spec = HOT.get(msgid)
    if spec is None:
        return None
    kind, unpacker, size, layout = spec
    return View(kind, layout, unpacker.unpack_from(payload))
