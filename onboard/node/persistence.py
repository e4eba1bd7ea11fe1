"""Learned state and parameters on disk, written atomically (temporary file, fsync, rename, fsync dir).

The thesis keeps the inertia estimate after landing and starts the next flight from it (sec. 5.4);
we keep it across restarts too. A reader sees either the previous complete file or the new
complete file, never a mixture, whenever the writer is killed (SIGKILL, power loss after the
directory fsync). Temporary files a killed writer left behind are removed when the store opens.

A state saved for another airframe (another name, or the same name with other geometry or
rotor constants: :func:`airframe_fingerprint`) is not applied: ``load`` returns None and
``refused_reason`` says why (the node sends it as STATUSTEXT). It is not lost either: it is moved
to ``arc_state.NAME-FINGERPRINT.json`` before this airframe saves its own, and an airframe that
finds its own file there (it flew from this directory before) resumes from it. Every value of an applied state is
checked (:func:`check_state`): a parameter the table refuses, a non-finite or non-positive
estimate is dropped and reported, never applied.

Saving from the 1 kHz loop goes through :class:`BackgroundSaver`: the loop hands over a snapshot
(a dict) and a thread writes the latest one, so fsync never stalls a control cycle.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import threading
from pathlib import Path

STATE_FILE = "arc_state.json"
TEMP_PREFIX = ".arc_state."
FORMAT_VERSION = 1
MOTOR_GAIN_RANGE = (0.5, 1.5)  # onboard.control.motor_gain.MotorGainEstimator's default clamp
MOTOR_TAU_MAX = 1.0            # s, ARC_MOT_TAU's upper limit


def airframe_fingerprint(airframe) -> str:
    """A short hash of what makes two airframes the same to the controller (geometry, rotor constants)."""
    parts = [airframe.name, repr(float(airframe.kn)), repr(float(airframe.km)), repr(float(airframe.max_speed)),
             repr(float(airframe.min_speed))]
    parts += [",".join(repr(float(v)) for v in rotor) for rotor in airframe.rotors]
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


class StateStore:
    """The state file of one airframe in ``directory``."""

    def __init__(self, directory, airframe_name: str, log=None, fingerprint: str | None = None) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / STATE_FILE
        self.airframe_name = airframe_name
        self.fingerprint = fingerprint
        self.log = log or (lambda text: None)
        self.refused_reason = ""
        self.saves = 0
        self.stale_removed = self._remove_stale_temporaries()

    def _remove_stale_temporaries(self) -> int:
        removed = 0
        for path in self.directory.glob(TEMP_PREFIX + "*"):
            try:
                path.unlink()
                removed += 1
            except OSError:
                pass
        return removed

    def _refuse(self, reason: str):
        self.refused_reason = reason
        self.log(reason)
        return None

    def archive_path(self, name: str, fingerprint: str | None) -> Path:
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in str(name))[:64]
        return self.directory / f"arc_state.{safe}-{fingerprint or 'nofp'}.json"

    def _archive_other(self, data: dict) -> str:
        """Move another airframe's state file aside (it is newer than any copy there); returns where it went."""
        target = self.archive_path(data.get("airframe"), data.get("airframe_fingerprint"))
        os.replace(self.path, target)
        return target.name

    def load(self):
        """The saved state dict, or None (no file, unreadable, or another airframe's: see ``refused_reason``)."""
        try:
            data = json.loads(self.path.read_text())
        except FileNotFoundError:
            return self._load_archived()
        except (OSError, ValueError) as exc:
            return self._refuse(f"state file {self.path} unreadable ({exc}); starting fresh")
        if not isinstance(data, dict) or data.get("version") != FORMAT_VERSION:
            return self._refuse(f"state file {self.path} has an unknown format; not applied")
        other_name = data.get("airframe") != self.airframe_name
        saved_print = data.get("airframe_fingerprint")
        other_print = bool(self.fingerprint and saved_print and saved_print != self.fingerprint)
        if other_name or other_print:
            what = (f"airframe {data.get('airframe')!r}, not {self.airframe_name!r}" if other_name else
                    f"another {self.airframe_name!r} (geometry or rotor constants differ)")
            try:
                kept = self._archive_other(data)
            except OSError:
                kept = self.path.name
            own = self._load_archived()
            self.refused_reason = f"saved state is for {what}: not applied (kept as {kept})"
            self.log(self.refused_reason)
            return own
        return data

    def _load_archived(self):
        """Our own state, moved aside when another airframe used this directory."""
        path = self.archive_path(self.airframe_name, self.fingerprint)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if isinstance(data, dict) and data.get("version") == FORMAT_VERSION and data.get("airframe") == self.airframe_name:
            self.log(f"resuming from {path.name}")
            return data
        return None

    def save(self, state: dict) -> None:
        """Write ``state`` (plus version and airframe) atomically; NaN/inf are stored as null."""
        data = {"version": FORMAT_VERSION, "airframe": self.airframe_name}
        if self.fingerprint:
            data["airframe_fingerprint"] = self.fingerprint
        data.update({k: _finite_or_none(v) for k, v in state.items()})
        text = json.dumps(data, indent=1, sort_keys=True)
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=self.directory)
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
        self.saves += 1


class BackgroundSaver:
    """Writes the latest submitted state in a thread; ``submit`` never blocks on the disk.

    States submitted while a write is running replace each other: only the newest is written.
    ``flush`` waits until everything submitted is on disk (used at shutdown). Write errors are
    logged and counted (``errors``), never raised into the loop.
    """

    def __init__(self, store: StateStore, log=None) -> None:
        self.store = store
        self.log = log or (lambda text: None)
        self.errors = 0
        self._pending: dict | None = None
        self._busy = False
        self._closed = False
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="arc-state-saver", daemon=True)
        self._thread.start()

    def submit(self, state: dict) -> None:
        with self._cond:
            self._pending = state
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._pending is None:
                    return
                state, self._pending = self._pending, None
                self._busy = True
            try:
                self.store.save(state)
            except Exception as exc:  # disk full, permissions...: keep flying, say so
                self.errors += 1
                self.log(f"arc-onboard: saving state failed: {exc}")
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every submitted state is written; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and not self._busy, timeout)

    def close(self, timeout: float = 5.0) -> None:
        self.flush(timeout)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout)


def check_state(data: dict, table, n_rotors: int) -> tuple[dict, list[str]]:
    """The parts of a loaded state that may be applied, and what was dropped (human-readable).

    Parameters must pass ``protocol.params.validate``; ``inertia`` 3 or 6 finite numbers (an
    estimate early in adaptation may be slightly negative: it is what was learnt); ``mass`` and ``mass_variance`` finite and positive; ``motor_gains``
    ``n_rotors`` finite numbers within the estimator's clamp; ``motor_tau`` within (0, 1] s.
    """
    from protocol.params import validate

    problems: list[str] = []
    clean = {k: v for k, v in data.items() if k in ("version", "airframe", "airframe_fingerprint")}
    params = {}
    saved_params = data.get("params")
    if isinstance(saved_params, dict):
        for name, value in saved_params.items():
            ok, _code, reason = validate(name, value, table)
            if ok:
                params[name] = value
            else:
                problems.append(f"saved {reason or name} dropped")
    elif saved_params is not None:
        problems.append("saved params are not a table: dropped")
    clean["params"] = params

    inertia = data.get("inertia")
    if inertia is not None:
        if isinstance(inertia, list) and len(inertia) in (3, 6) and all(_finite_number(v) for v in inertia):
            clean["inertia"] = [float(v) for v in inertia]
        else:
            problems.append("saved inertia is not 3 or 6 finite numbers: dropped")
    tau = data.get("motor_tau")
    if tau is not None:   # the learnt motor time constant [s]: the prior of the next flight
        if _finite_number(tau) and 0.0 < tau <= MOTOR_TAU_MAX:
            clean["motor_tau"] = float(tau)
        else:
            problems.append(f"saved motor_tau {tau!r} is not a time constant in (0, {MOTOR_TAU_MAX:g}] s: dropped")
    for key in ("damping", "bias"):
        value = data.get(key)
        if value is None:
            continue
        if isinstance(value, list) and len(value) == 3 and all(_finite_number(v) for v in value) and (
                key == "bias" or all(v >= 0.0 for v in value)):
            clean[key] = [float(v) for v in value]
        else:
            problems.append(f"saved {key} is not 3 finite numbers{' >= 0' if key == 'damping' else ''}: dropped")
    for key in ("mass", "mass_variance"):
        value = data.get(key)
        if value is None:
            continue
        if _finite_number(value) and value > 0.0:
            clean[key] = float(value)
        else:
            problems.append(f"saved {key} {value!r} is not a positive finite number: dropped")
    gains = data.get("motor_gains")
    if gains is not None:
        lo, hi = MOTOR_GAIN_RANGE
        if isinstance(gains, list) and len(gains) == n_rotors and all(_finite_number(g) and lo <= g <= hi for g in gains):
            clean["motor_gains"] = [float(g) for g in gains]
        else:
            problems.append(f"saved motor gains are not {n_rotors} numbers within [{lo}, {hi}]: dropped")
    for key, value in data.items():
        if key not in clean and key not in ("params", "inertia", "damping", "bias", "mass", "mass_variance",
                                            "motor_gains", "motor_tau"):
            clean[key] = value  # other keys (a newer core's) pass through untouched
    return clean, problems


def learned_state(core) -> dict:
    """What persists of the core: its learned estimates (the node adds the parameters)."""
    return {
        "inertia": list(core.mrac.estimate),
        "damping": list(core.mrac.damping),   # D (Nm s/rad) and b (Nm) of the rotational model
        "bias": list(core.mrac.bias),
        "mass": core.mass.mass if core.mass_learned else None,
        "mass_variance": core.mass.variance if core.mass_learned else None,
        "motor_gains": list(core.motor_gain.gains),
        "motor_tau": _learnt_motor_tau(core),
    }


def _learnt_motor_tau(core):
    """The identified (or restored) motor time constant [s], None while nothing was learnt."""
    learner = getattr(core, "motor_tau_learner", None)
    est = learner.estimate if learner is not None else math.nan
    return est if math.isfinite(est) and est > 0.0 else None


def apply_learned(core, state: dict) -> list[str]:
    """Restore what ``OnboardCore(saved=...)`` does not: motor gains and the mass covariance.

    Returns what was restored, for the log. The motor-gain estimator's running sums are set so its
    gain is the saved one with the prior's weight (a restored gain is neither forgotten at the
    first sample nor trusted more than one fresh second of data).
    """
    done = []
    damping, bias = state.get("damping"), state.get("bias")
    mrac = core.mrac
    if damping and bias and mrac.damp_enabled and state.get("inertia"):
        # with the inertia they were learnt with (OnboardCore restored it, or ARC_J*_INIT overrode both)
        if list(mrac.estimate[:3]) == [float(v) for v in state["inertia"][:3]]:
            mrac.set_damping_estimate(damping, bias)
            done.append("damping and bias")
    gains = state.get("motor_gains")
    mg = core.motor_gain
    if gains and len(gains) == mg.n_motors:
        restore = getattr(mg, "restore", None)
        if restore is not None:
            restore(gains)
        else:
            w = mg.prior_weight
            for i, g in enumerate(gains):
                mg.gains[i] = float(g)
                mg._s_mm[i] = w
                mg._s_nm[i] = w * float(g)
        done.append("motor gains")
    variance = state.get("mass_variance")
    mass = state.get("mass")
    if variance and mass and getattr(core, "mass_learned", False):
        theta = 1.0 / mass
        rls = core.mass.rls
        rls.P = min(max(variance * theta ** 4, rls.p_min), rls.p_max)
        done.append("mass covariance")
    return done


def _finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _finite_or_none(value):
    """NaN/inf never reach the file (JSON has no such numbers and a resumed flight must not get one)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    return value
