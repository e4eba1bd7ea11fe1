"""Persistent-excitation monitor and convergence rule (thesis sec. 5.2, eq. 5.37-5.38).

The estimate converges to the true inertia only if the reference is persistently exciting
(sec. 5.2, after [17]): with

    W(w_des, w_dot_des) = w_des^x T(w_des) + T(w_dot_des)                    (5.37)

stacked over sample times t_1..t_6 in every window [T, T + delta] (eq. 5.38), the smallest
singular value of the stack must stay above some gamma > 0.  For a stack of samples
sigma_min(W_bar)^2 = lambda_min(sum_k W_k^T W_k), so the windowed information matrix

    I(t) = integral over [t - T_w, t] of W^T W dt        (n x n, n = 3 or 6 parameters)

carries the test; its diagonal entry I_cc is the energy of the column of W that multiplies
parameter c, i.e. the part of the regressor that drives that parameter's adaptation.

Definition used here (per parameter c, in the units of W, rad/s^2):

    excitation_c = sqrt(I_cc / T_w)

the RMS over the window of the norm of column c of W.  For the diagonal law the columns are
(w_dot_x, r p, -q p), (-r q, w_dot_y, p q), (q r, -p r, w_dot_z): one per principal moment, so
excitation_c is the per-axis PE level; a single-axis manoeuvre excites its own column only
(T(w_dot) dominates; the gyroscopic terms are products of the other axes' rates).  With the full
tensor the products' columns mix axes and only lambda_min(I) tells whether the six-parameter
problem is excited: ``information()`` returns I for an offline eigen-decomposition (``sigma_min``
is the exact SVD of a stacked W for tests and batch work).

Cost: O(1) per step with running sums.  The window is made of blocks (default 0.1 s); the per-step
work adds the column energies to the current block; when a block completes it is pushed into a
ring of T_w / block blocks and the window sum is recomputed exactly from the ring (amortised
O(n) per block, no round-off drift of a subtract-on-evict running sum).

Convergence rule (per parameter).  A "stretch" starts whenever the estimate leaves the band
|J_hat - anchor| <= band * scale around the value it had when the stretch started (scale: |anchor|
for a principal moment, the largest principal moment for a product; at least ``abs_floor``).
The estimate counts as converged when, inside the current stretch, its parameter was excited
(excitation_c >= threshold) at some time t_e and t - t_e >= hold: it has been excited and has
stayed within the band since, for ``hold`` seconds.  ``converged_estimate`` keeps the last value
of each parameter while it counted as converged (what the drift monitor restores).

"Converged" means a physical estimate learnt under excitation: the rule above, and the principal
moment is positive, within ``j_min``..``j_max`` (ARC_J_MIN..ARC_J_MAX) and no larger than the sum of
the other two (the triangle inequality of a rigid body; checked against the axes whose estimate is
at least ``j_min``, so an axis not yet learnt does not veto the others).  A non-physical value is
not converged but does not restart its stretch: a moment learnt under excitation converges once
the others are learnt, without being excited again.  ``vouch`` counts a parameter as excited at the
next evaluation: its value was set from excited data by another estimator (the least-squares rate
model, whose value can move after the excitation ended, when it refits at a new motor T).  While ``suspended`` (adaptation frozen by the drift monitor) nothing converges: a frozen
estimate stays in its band without having learnt anything.

Which signals: the law uses the reference model's rate and acceleration in place of w_des and
w_dot_des (fig. 5.2), so the caller passes those (RateMRAC.ref_rate and its reference's accel);
they are noise-free, so the measure does not rise with gyro noise.

Pure: no clock (time is the sum of the dt passed in), plain floats per step.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["ExcitationMonitor", "regressor_w", "sigma_min", "information_matrix"]

_sqrt = math.sqrt


def regressor_w(wx, wy, wz, ax, ay, az, n_params: int = 3):
    """W of eq. 5.37 (rows x, y, z; columns the parameters of eq. 5.23 or 5.3) as a tuple of rows."""
    p, q, r = wx, wy, wz
    if n_params == 3:
        return ((ax, -r * q, q * r),
                (r * p, ay, -p * r),
                (-q * p, p * q, az))
    if n_params == 6:
        return ((ax, -r * q, q * r, q * q - r * r, q * p + az, -r * p + ay),
                (r * p, ay, -p * r, -p * q + az, r * r - p * p, r * q + ax),
                (-q * p, p * q, az, p * r + ay, -q * r + ax, p * p - q * q))
    raise ValueError(f"n_params must be 3 or 6, got {n_params}")


def information_matrix(samples, n_params: int = 3, dt=None):
    """sum_k W_k^T W_k (times dt if given) of samples (wx, wy, wz, ax, ay, az): numpy, offline."""
    import numpy as np

    info = np.zeros((n_params, n_params))
    for s in samples:
        w = np.array(regressor_w(*s, n_params=n_params))
        info += w.T @ w
    return info * (1.0 if dt is None else dt)


def sigma_min(samples, n_params: int = 3) -> float:
    """Smallest singular value of the stacked W_bar (eq. 5.38) of samples (wx, wy, wz, ax, ay, az)."""
    import numpy as np

    stack = np.vstack([np.array(regressor_w(*s, n_params=n_params)) for s in samples])
    return float(np.linalg.svd(stack, compute_uv=False).min())


class ExcitationMonitor:
    """Per-parameter PE level over a sliding window and the convergence rule (module docstring).

    window: T_w (s); block: resolution of the window (s); threshold: excitation (rad/s^2) above
    which a parameter counts as excited; band: relative band of the convergence rule; hold: s the
    estimate must stay in the band after excitation; full: also keep the whole information
    matrix (n(n+1)/2 running sums instead of n), for ``information()``.
    """

    def __init__(self, n_params: int = 3, window: float = 5.0, block: float = 0.1, threshold: float = 0.5,
                 band: float = 0.02, hold: float = 3.0, abs_floor: float = 1e-7, full: bool = False,
                 j_min: float = 0.0, j_max: float = math.inf) -> None:
        if n_params not in (3, 6):
            raise ValueError(f"n_params must be 3 or 6, got {n_params}")
        if not (block > 0.0 and window >= block):
            raise ValueError(f"need 0 < block <= window, got block={block}, window={window}")
        for name, v in (("threshold", threshold), ("band", band), ("hold", hold), ("abs_floor", abs_floor)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        self.n_params = n_params
        self.window = float(window)
        self.block = float(block)
        self.threshold = float(threshold)
        self.band = float(band)
        self.hold = float(hold)
        self.abs_floor = float(abs_floor)
        self.full = bool(full)
        self.set_bounds(j_min, j_max)
        self.suspended = False
        self._n_blocks = max(1, int(round(window / block)))
        n_sums = n_params * (n_params + 1) // 2 if full else n_params
        self._n_sums = n_sums
        self.reset()

    def reset(self) -> None:
        n = self.n_params
        self.time = 0.0
        self._ring = deque(maxlen=self._n_blocks)   # (duration, sums)
        self._ring_time = 0.0
        self._ring_sums = [0.0] * self._n_sums
        self._blk_time = 0.0
        self._blk = [0.0] * self._n_sums
        self.excitation = [0.0] * n
        self.excited = [False] * n
        self._anchor = None            # value at the start of the current stretch
        self._stretch_start = [0.0] * n
        self._t_exc = [None] * n       # first excited time inside the current stretch
        self.converged = [False] * n
        self._vouched = [False] * n   # set by ``vouch``: the estimate's new value comes from excited data
        self.ever_converged = [False] * n
        self.converged_estimate = [None] * n

    def vouch(self, params) -> None:
        """The estimate of these parameters was just set from data that were excited (the
        least-squares rate model learns only under excitation): a stretch counts as excited from
        the next evaluation, as if the excitation were seen then (the hold and band still apply)."""
        for c in params:
            self._vouched[c] = True

    def set_bounds(self, j_min: float, j_max: float) -> None:
        """The physical range of a principal moment (kg m^2): ARC_J_MIN..ARC_J_MAX."""
        self.j_min = float(j_min)
        self.j_max = float(j_max)

    def physical(self, estimate) -> list[bool]:
        """Per principal moment: positive, within j_min..j_max, at most the sum of the other two
        where they are at least j_min (see the module docstring)."""
        j = estimate
        out = []
        for c in range(3):
            v = j[c]
            ok = v > 0.0 and self.j_min <= v <= self.j_max
            a, b = j[(c + 1) % 3], j[(c + 2) % 3]
            if ok and a >= self.j_min and b >= self.j_min and v > a + b:
                ok = False
            out.append(ok)
        return out

    def physical_mask(self, estimate) -> int:
        """ARC_AXIS bits of the principal moments that are physical (``physical``)."""
        ok = self.physical(estimate)
        return (1 if ok[0] else 0) | (2 if ok[1] else 0) | (4 if ok[2] else 0)

    # ------------------------------------------------------------------------ per step
    def update(self, wx, wy, wz, ax, ay, az, estimate, dt) -> None:
        """One sample of the reference rate (rad/s) and acceleration (rad/s^2), the current estimate.

        The same as ``accumulate`` then ``evaluate``."""
        if not dt > 0.0:
            return
        self.accumulate(wx, wy, wz, ax, ay, az, dt)
        self._levels()
        self._convergence(estimate)

    def evaluate(self, estimate) -> None:
        """The levels and the convergence rule at the current time, from the samples accumulated so
        far: a caller that accumulates every sample may evaluate every few samples (the window sums,
        hence the levels at the evaluation instants, are exactly those of ``update`` every sample;
        the convergence rule then sees the estimate at the evaluation instants only)."""
        self._levels()
        self._convergence(estimate)

    def accumulate(self, wx, wy, wz, ax, ay, az, dt) -> None:
        """The per-sample part of ``update``: the sample's column energies into the window."""
        if not dt > 0.0:
            return
        blk = self._blk
        if self.n_params == 3 and not self.full:
            rq = wz * wy
            qp = wy * wx
            rp = wz * wx
            blk[0] += (ax * ax + rp * rp + qp * qp) * dt
            blk[1] += (rq * rq + ay * ay + qp * qp) * dt
            blk[2] += (rq * rq + rp * rp + az * az) * dt
        else:
            w = regressor_w(wx, wy, wz, ax, ay, az, self.n_params)
            n = self.n_params
            if self.full:
                k = 0
                for i in range(n):
                    for j in range(i, n):
                        blk[k] += (w[0][i] * w[0][j] + w[1][i] * w[1][j] + w[2][i] * w[2][j]) * dt
                        k += 1
            else:
                for c in range(n):
                    blk[c] += (w[0][c] * w[0][c] + w[1][c] * w[1][c] + w[2][c] * w[2][c]) * dt
        self._blk_time += dt
        self.time += dt
        if self._blk_time >= self.block - 1e-12:
            self._close_block()

    def _close_block(self) -> None:
        self._ring.append((self._blk_time, self._blk))
        self._blk = [0.0] * self._n_sums
        self._blk_time = 0.0
        t = 0.0
        if self._n_sums == 3:  # the same sums, written out for the diagonal law
            a = b = c = 0.0
            for dur, (v0, v1, v2) in self._ring:
                t += dur
                a += v0
                b += v1
                c += v2
            total = [a, b, c]
        else:
            total = [0.0] * self._n_sums
            for dur, sums in self._ring:
                t += dur
                for i, v in enumerate(sums):
                    total[i] += v
        self._ring_time = t
        self._ring_sums = total

    def _diag_index(self, c: int) -> int:
        if not self.full:
            return c
        n = self.n_params
        return c * n - c * (c - 1) // 2  # index of (c, c) in the packed upper triangle

    def _levels(self) -> None:
        t = self._ring_time + self._blk_time
        if t <= 0.0:
            return
        rs = self._ring_sums
        bs = self._blk
        thr = self.threshold
        excitation = self.excitation
        excited = self.excited
        full = self.full
        for c in range(self.n_params):
            k = self._diag_index(c) if full else c
            e = _sqrt((rs[k] + bs[k]) / t)
            excitation[c] = e
            excited[c] = e >= thr

    def _convergence(self, estimate) -> None:
        n = self.n_params
        now = self.time
        excited = self.excited
        if self._anchor is None:
            self._anchor = list(estimate[:n])
            self._stretch_start = [now] * n
            self._t_exc = [now if excited[c] else None for c in range(n)]
        anchor = self._anchor
        band = self.band
        floor = self.abs_floor
        hold = self.hold
        t_exc = self._t_exc
        converged = self.converged
        diag_scale = max(abs(anchor[0]), abs(anchor[1]), abs(anchor[2]))
        phys = self.physical(estimate)
        all_phys = phys[0] and phys[1] and phys[2]
        suspended = self.suspended
        for c in range(n):
            a = anchor[c]
            v = estimate[c]
            scale = abs(a) if c < 3 else diag_scale
            if scale < floor:
                scale = floor
            if suspended:
                converged[c] = False
                continue
            vouched = self._vouched[c]
            self._vouched[c] = False
            if abs(v - a) > band * scale or v != v:
                anchor[c] = v
                self._stretch_start[c] = now
                t_exc[c] = now if excited[c] or vouched else None
                converged[c] = False
                continue
            te = t_exc[c]
            if te is None and (excited[c] or vouched):
                t_exc[c] = te = now
            # A moment that is not physical yet (typically Jxx before Jyy and Jzz are learnt: the
            # triangle inequality fails) is not converged, but its stretch goes on: once the others
            # are learnt it counts as converged without being excited again.
            conv = te is not None and now - te >= hold and (phys[c] if c < 3 else all_phys)
            converged[c] = conv
            if conv:
                self.ever_converged[c] = True
                self.converged_estimate[c] = v

    # ------------------------------------------------------------------------ views
    @property
    def axis_excitation(self) -> list[float]:
        """Excitation of the principal moments (x, y, z): ARC_INERTIA.excitation."""
        return self.excitation[:3]

    @property
    def converged_mask(self) -> int:
        """ARC_AXIS bits of the axes whose principal moment has converged: ARC_INERTIA.converged."""
        return (1 if self.converged[0] else 0) | (2 if self.converged[1] else 0) | (4 if self.converged[2] else 0)

    @property
    def excited_mask(self) -> int:
        return (1 if self.excited[0] else 0) | (2 if self.excited[1] else 0) | (4 if self.excited[2] else 0)

    def information(self):
        """The windowed information matrix I = int W^T W dt (n x n list of lists; needs ``full``)."""
        if not self.full:
            raise ValueError("information() needs ExcitationMonitor(full=True)")
        n = self.n_params
        sums = [a + b for a, b in zip(self._ring_sums, self._blk)]
        out = [[0.0] * n for _ in range(n)]
        k = 0
        for i in range(n):
            for j in range(i, n):
                out[i][j] = out[j][i] = sums[k]
                k += 1
        return out

    def window_time(self) -> float:
        return self._ring_time + self._blk_time


# The drift monitor counts an axis as excited while its reference acceleration is above
# EXCITATION_ACCEL (rad/s^2), and for EXCITATION_HOLD_S (s) after.
EXCITATION_ACCEL = 0.2
EXCITATION_HOLD_S = 3.0


class ExcitationHold:
    """"Excited" for the drift check: the windowed PE measure, or a reference acceleration on the
    axis within the last EXCITATION_HOLD_S (the windowed measure lags the start of a manoeuvre,
    while the estimate starts learning at once)."""

    def __init__(self) -> None:
        self.until = [-1.0, -1.0, -1.0]   # vehicle time each axis stays excited until

    def excited(self, t: float, ax: float, ay: float, az: float, windowed) -> list:
        """Per parameter: ``windowed`` (the monitor's ``excited``) or the axis held excited at ``t``
        by the reference accelerations (ax, ay, az); products of inertia by any axis."""
        until = self.until
        if abs(ax) > EXCITATION_ACCEL:
            until[0] = t + EXCITATION_HOLD_S
        if abs(ay) > EXCITATION_ACCEL:
            until[1] = t + EXCITATION_HOLD_S
        if abs(az) > EXCITATION_ACCEL:
            until[2] = t + EXCITATION_HOLD_S
        axes = (t < until[0], t < until[1], t < until[2])
        if len(windowed) == 3:
            return [windowed[0] or axes[0], windowed[1] or axes[1], windowed[2] or axes[2]]
        anyaxis = axes[0] or axes[1] or axes[2]
        return [windowed[c] or (axes[c] if c < 3 else anyaxis) for c in range(len(windowed))]
