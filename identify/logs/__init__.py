"""Flight-log readers: each turns one format into :class:`identify.model.LogSamples`.

``read_log(path)`` picks the reader from the file's first bytes (ULog's magic, DataFlash's
record header) or, failing that, its extension; every refusal is a :class:`LogError` with a
one-line message and the exit code the CLI returns (docs/identify.md).
"""

from __future__ import annotations

import os

from identify.logs.common import LogError, MissingData, NotMultirotor, UnreadableLog
from identify.model import LogSamples

__all__ = ["LogError", "MissingData", "NotMultirotor", "UnreadableLog", "detect_format", "read_log"]

_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DATAFLASH_HEAD = b"\xa3\x95"


def detect_format(path: str | os.PathLike) -> str:
    """'ulog', 'dataflash' or 'tlog' from the first bytes, else from the extension."""
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except FileNotFoundError:
        raise UnreadableLog(f"{path}: no such file") from None
    except OSError as exc:
        raise UnreadableLog(f"{path}: cannot read: {exc.strerror}") from None
    if not head:
        raise UnreadableLog(f"{path}: the file is empty")
    if head.startswith(_ULOG_MAGIC):
        return "ulog"
    if head.startswith(_DATAFLASH_HEAD):
        return "dataflash"
    ext = os.path.splitext(str(path))[1].lower()
    if ext in (".tlog", ".mavlink"):
        return "tlog"
    if ext == ".ulg":
        raise UnreadableLog(f"{path}: not a ULog file (no ULog header)")
    if ext == ".bin":
        raise UnreadableLog(f"{path}: not a DataFlash log (no record header)")
    raise UnreadableLog(f"{path}: unknown log format (expected .ulg, .bin or .tlog)")


def read_log(path: str | os.PathLike) -> LogSamples:
    """The log's samples on the rate loop's time base; raises LogError when it cannot."""
    fmt = detect_format(path)
    if fmt == "ulog":
        from identify.logs.ulog import read_ulog
        return read_ulog(path)
    if fmt == "dataflash":
        from identify.logs.dataflash import read_dataflash
        return read_dataflash(path)
    from identify.logs.tlog import read_tlog
    return read_tlog(path)
