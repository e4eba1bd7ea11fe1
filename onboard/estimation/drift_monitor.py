"""Parameter-drift and bursting monitor (thesis sec. 4.4.2 and 5.3.4, fig. 5.9).

Bursting (sec. 5.3.4): without persistent excitation the estimate "starts to drift in a direction
where the tracking error is kept small ... until the set of estimated parameters lead to a system
which is unstable"; then the tracking error and the estimates diverge.  The monitor watches for
both stages and, when either is seen, freezes adaptation and hands back the last estimate that
was known good, so the caller can restore it before the burst grows:

* DRIFT (ARC_MONITOR_FLAG_DRIFT = 1): an estimate moves while its parameter is not excited.  While
  excitation_c is below threshold (``excited[c]`` False, from ``ExcitationMonitor``) the monitor
  keeps the value the parameter had when it was last excited (or its first value); if the estimate
  leaves that value by more than ``drift_band`` * scale (scale: |value| for a principal moment,
  the largest principal moment for a product, at least ``abs_floor``), it has learnt something
  from data that carry no information on it: noise, quantisation, unmodelled dynamics.
* BURSTING (ARC_MONITOR_FLAG_BURSTING = 2): the tracking error grows.  Exponential moving mean
  squares of ||e||_2 with three time constants give RMS values: ``mid_rms`` (``mid_tau``, about
  one excitation period) against ``slow_rms`` (``slow_tau``): growth is mid_rms > ``error_floor``
  and mid_rms > ``ratio`` * slow_rms, i.e. the error is large in absolute terms and rising against
  its own recent history (periodic manoeuvre transients do not rise from period to period; a
  vehicle that has always tracked badly is not "bursting").  The averages are bias-corrected
  (divided by 1 - (1 - a)^k, the weight of the k samples seen so far), so early on the slow RMS is
  the RMS of the history there is, and a learning transient that decays (its envelope falls) does
  not look like growth.  While an axis is excited with no converged value yet (learning it for
  the first time) the envelope test waits: the error of an axis not yet learnt is the missing
  feed-forward, not a burst.  A last resort catches a burst too fast, or a growth too slow (linear),
  for the envelope test: ||e|| itself above ``error_limit`` (default 0.8 rad/s, below the 1 rad/s
  the scenario allows; gyro noise is two orders of magnitude smaller).  The tests are armed after ``arm_time`` s (default
  2 mid_tau) or as soon as some estimate has converged.
* ADAPTATION_FROZEN (= 4): set together with either; latched until ``release()`` (e.g. on the
  GCS's "reset estimates" or "calibrate" command) or ``reset()``, or until the way back below.

The way back (``auto_release``): a frozen monitor releases itself when a new excitation starts
(some parameter's ``excited`` flag rises after the trip, e.g. the next axis of the calibration
manoeuvre, or the next manoeuvre flown) while the tracking error is below ``error_floor`` (the
mid RMS, the test bursting uses), at least ``release_after`` s after the trip: the restored
estimate is then tracking well under fresh information, so adaptation may run again.  ``resumed``
is True on the update that released.

The estimate to restore (``restore_estimate``): per parameter the last converged value if there is
one (``ExcitationMonitor.converged_estimate``); else, on a DRIFT trip, for an unexcited parameter
the value held while it was unexcited (the value before it drifted); else the estimate of the
snapshot (one every ``snapshot_s`` over the last ``history_s``, taken once armed) at which mid_rms
was smallest, if that RMS was below ``error_floor`` (the last time the vehicle tracked well); else,
on a DRIFT trip, the estimate at the first update since the last ``release()`` (the prior: the
estimate the flight, the calibration or the reset started from), and on a BURSTING trip
zero: the law's feedback alone, tau = -K e, is passive and cannot burst, while the value held
unexcited may be the very estimate that bursts.

Pure: no clock (dt in), plain floats per step.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["DriftMonitor", "FLAG_DRIFT", "FLAG_BURSTING", "FLAG_ADAPTATION_FROZEN", "PARAM_NAMES"]

FLAG_DRIFT = 1               # ARC_MONITOR_FLAG_DRIFT
FLAG_BURSTING = 2            # ARC_MONITOR_FLAG_BURSTING
FLAG_ADAPTATION_FROZEN = 4   # ARC_MONITOR_FLAG_ADAPTATION_FROZEN

PARAM_NAMES = ("Jxx", "Jyy", "Jzz", "Jyz", "Jxz", "Jxy")

_sqrt = math.sqrt
_exp = math.exp


class DriftMonitor:
    """Drift and bursting detection; ``update`` returns True on the step it trips."""

    def __init__(self, n_params: int = 3, drift_band: float = 0.05, abs_floor: float = 1e-3,
                 fast_tau: float = 0.05, mid_tau: float = 2.0, slow_tau: float = 30.0, ratio: float = 1.3,
                 error_floor: float = 0.1, error_limit: float = 0.8, arm_time: float | None = None,
                 snapshot_s: float = 2.0, history_s: float = 60.0,
                 check_drift: bool = True, check_bursting: bool = True, auto_release: bool = True,
                 release_after: float = 1.0) -> None:
        if n_params not in (3, 6):
            raise ValueError(f"n_params must be 3 or 6, got {n_params}")
        if arm_time is None:
            arm_time = 2.0 * mid_tau
        for name, v in (("drift_band", drift_band), ("abs_floor", abs_floor), ("ratio", ratio),
                        ("error_floor", error_floor), ("error_limit", error_limit), ("arm_time", arm_time)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        if not (0.0 < fast_tau < mid_tau < slow_tau):
            raise ValueError(f"need 0 < fast_tau < mid_tau < slow_tau, got {fast_tau}, {mid_tau}, {slow_tau}")
        if not (snapshot_s > 0.0 and history_s >= snapshot_s):
            raise ValueError("need 0 < snapshot_s <= history_s")
        self.n_params = n_params
        self.drift_band = float(drift_band)
        self.abs_floor = float(abs_floor)
        self.fast_tau = float(fast_tau)
        self.mid_tau = float(mid_tau)
        self.slow_tau = float(slow_tau)
        self.ratio = float(ratio)
        self.error_floor = float(error_floor)
        self.error_limit = float(error_limit)
        self.arm_time = float(arm_time)
        self.snapshot_s = float(snapshot_s)
        self._n_snap = max(1, int(round(history_s / snapshot_s)))
        self.check_drift = bool(check_drift)
        self.check_bursting = bool(check_bursting)
        self.auto_release = bool(auto_release)
        self.release_after = float(release_after)
        self._dt = -1.0
        self._a = (0.0, 0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        """Forget everything (new flight, new estimate)."""
        self.time = 0.0
        self._fast = self._mid = self._slow = 0.0  # mean squares of ||e|| (bias-corrected below)
        self._w_mid = self._w_slow = 0.0            # weights 1 - (1 - a)^k of the samples so far
        self.error_norm = 0.0
        self._snapshots = deque(maxlen=self._n_snap)
        self._next_snapshot = 0.0
        self._was_excited = None
        self.resumed = False
        self.release()

    def release(self) -> None:
        """Unfreeze (after a reset of the estimate or a new calibration); the error history is kept."""
        self.flags = 0
        self.reason = ""
        self.frozen = False
        self.restore_estimate = None
        self.trip_time = None
        self._held = None            # value while unexcited, per parameter
        self._initial = None         # the estimate at the first update since: the prior to fall back on
        self._new_excitation = False  # an excitation started since the trip

    @property
    def fast_rms(self) -> float:
        return _sqrt(self._fast)

    @property
    def mid_rms(self) -> float:
        return _sqrt(self._mid / self._w_mid) if self._w_mid > 0.0 else 0.0

    @property
    def slow_rms(self) -> float:
        return _sqrt(self._slow / self._w_slow) if self._w_slow > 0.0 else 0.0

    def update(self, estimate, ex, ey, ez, excited, converged_estimate, dt, held=None) -> bool:
        """One step after the control law: the current estimate and tracking error (rad/s), the
        excitation flags and last converged values (``ExcitationMonitor``), the step dt (s).
        ``held``: principal moments another estimator sets (the least-squares rate model, which
        learns only from excited data but refits an axis while another is excited): no drift
        check on them, their value is the one to hold."""
        if not dt > 0.0:
            return False
        if dt != self._dt:
            self._dt = dt
            self._a = (1.0 - _exp(-dt / self.fast_tau), 1.0 - _exp(-dt / self.mid_tau),
                       1.0 - _exp(-dt / self.slow_tau))
        self.time += dt
        e2 = ex * ex + ey * ey + ez * ez
        if e2 != e2:  # NaN: treat as a burst
            e2 = math.inf
        self.error_norm = _sqrt(e2)
        af, am, asl = self._a
        self._fast += (e2 - self._fast) * af
        self._mid += (e2 - self._mid) * am
        self._slow += (e2 - self._slow) * asl
        self._w_mid += (1.0 - self._w_mid) * am
        self._w_slow += (1.0 - self._w_slow) * asl
        n = self.n_params
        self.resumed = False
        was = self._was_excited
        rising = was is not None and any(excited[c] and not was[c] for c in range(n))
        self._was_excited = [bool(x) for x in excited[:n]]
        if self.frozen:
            if rising and self.time - self.trip_time >= self.release_after:
                self._new_excitation = True
            if (self.auto_release and self._new_excitation
                    and self._mid / self._w_mid <= self.error_floor * self.error_floor):
                self.release()
                self.resumed = True
            return False
        mid = self._mid / self._w_mid
        slow = self._slow / self._w_slow
        armed = self.time >= self.arm_time or any(x is not None for x in converged_estimate[:n])
        if armed and self.time >= self._next_snapshot:
            self._snapshots.append((mid, list(estimate[:n])))
            self._next_snapshot = self.time + self.snapshot_s
        held_by = held
        held = self._held
        if held is None:
            held = self._held = list(estimate[:n])
        if self._initial is None:
            self._initial = list(estimate[:n])

        reason = ""
        flag = 0
        # ---- drift: moving while unexcited
        diag_scale = max(abs(held[0]), abs(held[1]), abs(held[2]), self.abs_floor)
        for c in range(n):
            v = estimate[c]
            if excited[c] or (held_by is not None and c < 3 and held_by[c]):
                held[c] = v
                continue
            scale = abs(held[c]) if c < 3 else diag_scale
            if scale < self.abs_floor:
                scale = self.abs_floor
            moved = abs(v - held[c])
            if self.check_drift and not flag and (moved > self.drift_band * scale or v != v):
                flag = FLAG_DRIFT
                reason = (f"drift: {PARAM_NAMES[c]} moved {moved:.3g} kg m^2 "
                          f"({100.0 * moved / scale:.1f} %) without excitation")
        # ---- bursting: tracking error large and rising
        if not flag and self.check_bursting:
            if armed:
                floor2 = self.error_floor * self.error_floor
                # An axis excited for the first time (no converged value yet) is learning: its
                # error rises from the level of the axes learnt before (the ratio test) to what
                # the missing feed-forward leaves, J w_ref' / K, which exceeds the floor on a
                # heavy vehicle's weak yaw (a 4 kg octocopter: 0.12 rad/s).  The envelope test
                # waits for it; the error limit below stays armed throughout.
                learning = any(excited[c] and converged_estimate[c] is None for c in range(min(n, 3)))
                if not learning and mid > floor2 and mid > self.ratio * self.ratio * slow:
                    flag = FLAG_BURSTING
                    reason = (f"bursting: tracking error RMS {_sqrt(mid):.3g} rad/s over {self.mid_tau:g} s, "
                              f"{_sqrt(mid / slow) if slow > 0 else math.inf:.3g}x its {self.slow_tau:g} s RMS")
                elif e2 > self.error_limit * self.error_limit:
                    flag = FLAG_BURSTING
                    reason = f"bursting: tracking error {self.error_norm:.3g} rad/s above {self.error_limit:g}"
        if not flag:
            return False
        self.flags = flag | FLAG_ADAPTATION_FROZEN
        self.reason = reason + "; adaptation frozen, last good estimate restored"
        self.frozen = True
        self.trip_time = self.time
        # The last time the vehicle tracked well: the snapshot with the smallest mid RMS, if that
        # RMS was below the error floor (a snapshot taken while the error was already large is no
        # "known good" estimate).
        good = [s for s in self._snapshots if s[0] <= self.error_floor * self.error_floor]
        best = min(good, key=lambda s: s[0])[1] if good else None
        restore = []
        for c in range(n):
            conv = converged_estimate[c]
            if conv is not None:
                restore.append(conv)
            elif flag == FLAG_DRIFT and not excited[c]:
                restore.append(held[c])      # the value before it drifted
            elif best is not None:
                restore.append(best[c])
            elif flag == FLAG_DRIFT:
                restore.append(self._initial[c])  # set on this update at the latest
            else:
                # A burst with nothing known good: zero, i.e. the law's feedback alone,
                # tau = -K e.  With J_hat = 0 the rate loop is passive (V = 1/2 w^T J w has
                # V' = -K w^T (w - w_ref), the gyroscopic term does no work), so it cannot burst;
                # restoring the value held while unexcited could be the very estimate that bursts
                # (|J_xx - J_yy| |r| > 2K makes the roll-pitch loop unstable).
                restore.append(0.0)
        self.restore_estimate = restore
        return True
