"""The ARC MAVLink dialect: common.xml plus the ARC_* messages (ids 46000-46009).

``mavlink`` is the module mavgen generated from ``arc.xml`` (``protocol/arc_mavlink.py``,
MAVLink 2 only); ``new_mav()`` makes an encoder/decoder bound to a system and
component id. pymavlink's ``mavutil`` only loads dialects from its own package, so
:func:`use_in_mavutil` registers ours there under the name ``arc_mavlink``.
"""
from __future__ import annotations

import os
import sys

from protocol import arc_mavlink as mavlink


def _release_compile_memory() -> None:
    """Give back what compiling the 25,000-line generated module took.

    Without a bytecode cache (PYTHONDONTWRITEBYTECODE, a read-only install) every process compiles
    arc_mavlink.py at import: ~75 MB of AST and compiler arenas that are freed but that glibc keeps
    mapped, so each of the three processes sits at ~105 MB instead of ~50 MB (the memory
    budget: the onboard at most 80 MB).  malloc_trim returns the free heap to the system; a no-op elsewhere.
    """
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


_release_compile_memory()

__all__ = ["DIALECT_NAME", "mavlink", "new_mav", "use_in_mavutil"]

DIALECT_NAME = "arc_mavlink"


def new_mav(srcsys: int, srccomp: int, file=None) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/decoder for ``srcsys``/``srccomp`` (``file`` only needed to ``send``)."""
    return mavlink.MAVLink(file, srcSystem=srcsys, srcComponent=srccomp)


def use_in_mavutil() -> None:
    """Make ``pymavlink.mavutil`` speak MAVLink 2 with the ARC dialect, for every connection it opens.

    Idempotent. Sets the ``MAVLINK20`` environment variable (which mavutil reads) and
    registers ``protocol.arc_mavlink`` as ``pymavlink.dialects.v20.arc_mavlink``, so that
    ``mavutil.mavlink_connection(..., dialect="arc_mavlink")`` and mavutil's own protocol
    switching both find it.
    """
    import pymavlink.dialects.v20 as v20
    from pymavlink import mavutil

    os.environ["MAVLINK20"] = "1"
    sys.modules[f"{v20.__name__}.{DIALECT_NAME}"] = mavlink
    setattr(v20, DIALECT_NAME, mavlink)
    if mavutil.current_dialect != DIALECT_NAME or mavutil.mavlink is not mavlink:
        mavutil.set_dialect(DIALECT_NAME)
