"""Learned state and parameters on disk, written atomically (temporary file, fsync, rename).

The thesis keeps the inertia estimate after landing and starts the next flight from it (sec. 5.4);
we keep it across restarts too.  A state saved for another airframe is not applied: ``load``
returns None and says why.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

STATE_FILE = "arc_state.json"
FORMAT_VERSION = 1


class StateStore:
    def __init__(self, directory, airframe_name: str, log=None) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / STATE_FILE
        self.airframe_name = airframe_name
        self.log = log or (lambda text: None)
        self.refused_reason = ""

    def load(self):
        """The saved state dict, or None (no file, unreadable, or another airframe's)."""
        try:
            data = json.loads(self.path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            self.refused_reason = f"state file {self.path} unreadable ({exc}); starting fresh"
            self.log(self.refused_reason)
            return None
        if not isinstance(data, dict) or data.get("version") != FORMAT_VERSION:
            self.refused_reason = f"state file {self.path} has an unknown format; not applied"
            self.log(self.refused_reason)
            return None
        if data.get("airframe") != self.airframe_name:
            self.refused_reason = (f"state file {self.path} is for airframe {data.get('airframe')!r}, "
                                   f"not {self.airframe_name!r}; not applied")
            self.log(self.refused_reason)
            return None
        return data

    def save(self, state: dict) -> None:
        data = {"version": FORMAT_VERSION, "airframe": self.airframe_name}
        data.update({k: _finite_or_none(v) for k, v in state.items()})
        text = json.dumps(data, indent=1, sort_keys=True)
        fd, tmp = tempfile.mkstemp(prefix=".arc_state.", dir=self.directory)
        try:
            with os.fdopen(fd, "w") as handle:
                handle.write(text)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise
        dir_fd = os.open(self.directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def _finite_or_none(value):
    """NaN/inf never reach the file (JSON has no such numbers and a resumed flight must not get one)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    return value
