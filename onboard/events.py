"""Severities of the onboard's own event texts (``OnboardCore.outbox``).

The node maps them to MAVLink's MAV_SEVERITY when it sends the texts as STATUSTEXT; the
algorithms know only these three.
"""

from __future__ import annotations

import enum


class Severity(enum.IntEnum):
    """How much an event text matters, most urgent first."""

    WARNING = 1   # something is wrong or was refused, the vehicle goes on
    NOTICE = 2    # a normal but significant change (a problem cleared)
    INFO = 3      # progress and results
