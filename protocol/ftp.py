"""The smallest correct MAVLink FTP server: one that has no files.

GCSs try MAVFTP first for parameters (MAVProxy's ``param fetch`` asks for ``@PARAM/param.pck``)
and fall back to PARAM_REQUEST_LIST when the vehicle answers with a NAK. Without an answer they
wait for their FTP timeout first; so every request is answered at once: NAK FileNotFound for
opening a file, NAK UnknownCommand for anything else, ACK for TerminateSession/ResetSessions.

FILE_TRANSFER_PROTOCOL payload (https://mavlink.io/en/services/ftp.html)::

    seq u16 | session u8 | opcode u8 | size u8 | req_opcode u8 | burst_complete u8 | padding u8 | offset u32 | data[239]
"""
from __future__ import annotations

import struct

from protocol.dialect import mavlink

__all__ = ["answer"]

_HEADER = struct.Struct("<HBBBBBBI")
OP_TERMINATE_SESSION = 1
OP_RESET_SESSIONS = 2
OP_OPEN_FILE_RO = 4
OP_CREATE_FILE = 6
OP_OPEN_FILE_WO = 11
OP_ACK = 128
OP_NAK = 129
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_NOT_FOUND = 10


def answer(msg, system_id: int, component_id: int = 1):
    """The FILE_TRANSFER_PROTOCOL reply to ``msg`` (None if it is not an FTP request for us)."""
    if msg.get_type() != "FILE_TRANSFER_PROTOCOL" or msg.target_system not in (0, system_id):
        return None
    if msg.target_component not in (0, component_id):
        return None
    payload = bytes(msg.payload)
    if len(payload) < _HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, _offset = _HEADER.unpack_from(payload)
    if opcode in (OP_ACK, OP_NAK):
        return None  # a reply, not a request
    if opcode in (OP_TERMINATE_SESSION, OP_RESET_SESSIONS):
        reply, data = OP_ACK, b""
    elif opcode in (OP_OPEN_FILE_RO, OP_OPEN_FILE_WO, OP_CREATE_FILE):
        reply, data = OP_NAK, bytes([ERR_FILE_NOT_FOUND])
    else:
        reply, data = OP_NAK, bytes([ERR_UNKNOWN_COMMAND])
    body = _HEADER.pack((seq + 1) & 0xFFFF, session, reply, len(data), opcode, 0, 0, 0) + data
    body += bytes(251 - len(body))
    return mavlink.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(), list(body))
