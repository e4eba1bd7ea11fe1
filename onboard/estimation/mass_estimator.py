"""Online mass estimation by recursive least squares (thesis ch. 6, eq. 6.1-6.13).

The estimated parameter is theta = 1/m (eq. 6.8), so the measurement equation stays linear;
the recursion is ``onboard.estimation.rls.ScalarRLS`` (eq. 6.10-6.12, with forgetting, eq. 4.7-4.9).
Thrust from rotor speeds, eq. 6.2: T = kn * sum_i n_i^2, from the ESC-measured speeds or the
commanded ones (thesis sec. 7.2.1).

Frames: world NED (z down), body FRD, attitude quaternion q = (w, x, y, z) rotating body to
world (MAVLink's convention). Thrust-only model: m a = m g_vec + R (0, 0, -T), g_vec =
(0, 0, g). The accelerometer measures the specific force f = R^T (a - g_vec), which for the
thrust-only model is f = (0, 0, -T/m) in body axes. Three measurement equations
y = theta * Phi are offered (``MassMode``):

* ``HOVER`` (eq. 6.9, the thesis's flight result): y = g, Phi = cos(phi) cos(theta) T.
  Assumes no vertical acceleration; needs no accelerometer; climbing biases it.
* ``GENERAL`` (eq. 6.7): y = z_ddot_up + g, Phi = cos(phi) cos(theta) T. The world
  acceleration is a = R f + g_vec, so the upward acceleration is z_ddot_up = -a_z =
  -(R f)_z - g and y = -(R f)_z = -(R31 f_x + R32 f_y + R33 f_z). cos(phi) cos(theta) is
  R33 = w^2 - x^2 - y^2 + z^2 (the world-z component of the body z axis). Indeed with the
  thrust-only model R f = -(T/m) R e_z, so -(R f)_z = R33 T / m: eq. 6.7.
* ``SPECIFIC_FORCE`` (exact for the thrust-only model, attitude-free): y = -f_z, Phi = T.
  An accelerometer bias b along z shifts the estimate by b/g relative.

Learning happens only while the caller says ``airborne`` (PX4's hover-thrust estimator was
found to learn wrong values near the ground); otherwise the estimate is held. The variance of
m follows from that of theta by the delta method: var(m) = P / theta^4.

Plausibility (``check_plausibility``): the mass must be finite, positive and inside
[mass_min, mass_max]; the thrust-to-weight ratio at full rotor speed must lie in
[1.2, 20] (below 1.2 a multirotor cannot hold altitude and manoeuvre, PX4 likewise rejects
hover thrusts above 0.9 of full thrust; above 20 no multirotor we know of flies, it points to a
wrong kn or a runaway estimate); after ``convergence_time`` seconds of airborne learning the
estimate must not still move by more than ``max_drift`` (fraction per second, measured over
``drift_window``). A thrust coefficient wrong by orders of magnitude fails one of these
(thesis sec. 6.3 case II: with kn 1e6 too small the estimate drifts away).

kn calibration (eq. 6.13): in a hover with a known mass, kn = m g / mean(cos(phi)cos(theta)
sum n_i^2), ``calibrate_kn``.
"""

from __future__ import annotations

import enum
import math
from typing import Iterable, Sequence

from onboard.estimation.rls import ScalarRLS
from onboard.rotation import G

__all__ = [
    "MassEstimator",
    "MassMode",
    "calibrate_kn",
    "thrust_from_speeds",
]

_isfinite = math.isfinite


class MassMode(enum.Enum):
    HOVER = "hover"
    GENERAL = "general"
    SPECIFIC_FORCE = "specific_force"


_GENERAL = MassMode.GENERAL  # an enum member lookup costs 70 ns per sample

def thrust_from_speeds(kn: float, rotor_speeds: Sequence[float]) -> float:
    """T = kn * sum n_i^2 [N] (eq. 6.2)."""
    s = 0.0
    for n in rotor_speeds:
        s += n * n
    return kn * s


def calibrate_kn(samples: Iterable[Sequence[float]], mass: float, g: float = G) -> float:
    """Thrust coefficient from a hover with known ``mass`` (eq. 6.13), averaged over samples.

    Each sample is ``(sum_i n_i^2, cos(phi) cos(theta))``. Averaging the vertical force
    balance kn * c_j * S_j = m (g + z_ddot_up,j) over a hover (mean z_ddot_up = 0) gives
    kn = m g / mean(c_j S_j).
    """
    if not (_isfinite(mass) and mass > 0.0):
        raise ValueError(f"mass must be finite and > 0, got {mass!r}")
    total = 0.0
    count = 0
    for index, sample in enumerate(samples):
        s2, c = float(sample[0]), float(sample[1])
        if not (_isfinite(s2) and s2 > 0.0 and _isfinite(c) and 0.0 < c <= 1.0 + 1e-9):
            raise ValueError(f"sample {index}: need sum n^2 > 0 and 0 < tilt cosine <= 1, got {sample!r}")
        total += c * s2
        count += 1
    if count == 0:
        raise ValueError("no samples")
    return mass * g * count / total


class MassEstimator:
    """RLS estimate of the vehicle mass from thrust and (optionally) accelerometer and attitude.

    Parameters: ``kn`` thrust coefficient [N/(rad/s)^2]; ``mode`` (MassMode); ``initial_mass``
    [kg] (theta0 = 1/initial_mass); ``P0`` initial variance of theta = 1/m [1/kg^2];
    ``R`` measurement noise variance of y [(m/s^2)^2]; ``forgetting`` lambda in (0, 1];
    ``dt`` sample period [s] (only for the drift check); the plausibility settings above.
    """

    def __init__(
        self,
        kn: float,
        mode: MassMode = MassMode.HOVER,
        initial_mass: float = 1.0,
        P0: float = 1.0,
        R: float = 1e-3,
        forgetting: float = 1.0,
        g: float = G,
        dt: float = 0.001,
        min_tilt_cosine: float = 0.5,
        convergence_time: float = 2.0,
        drift_window: float = 0.5,
        max_drift: float = 0.05,
        mass_min: float = 0.01,
        mass_max: float = 100.0,
        thrust_to_weight_min: float = 1.2,
        thrust_to_weight_max: float = 20.0,
        p_min: float = 1e-9,
        p_max: float = 1e6,
    ):
        if not (_isfinite(kn) and kn > 0.0):
            raise ValueError(f"kn must be finite and > 0, got {kn!r}")
        if not (_isfinite(initial_mass) and initial_mass > 0.0):
            raise ValueError(f"initial_mass must be finite and > 0, got {initial_mass!r}")
        if not (_isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        if not (_isfinite(drift_window) and drift_window > 0.0):
            raise ValueError(f"drift_window must be > 0, got {drift_window!r}")
        self.mode = MassMode(mode)
        self.kn = float(kn)
        self.g = float(g)
        self.dt = float(dt)
        self.min_tilt_cosine = float(min_tilt_cosine)
        self.convergence_time = float(convergence_time)
        self.drift_window = float(drift_window)
        self.max_drift = float(max_drift)
        self.mass_min = float(mass_min)
        self.mass_max = float(mass_max)
        self.thrust_to_weight_min = float(thrust_to_weight_min)
        self.thrust_to_weight_max = float(thrust_to_weight_max)
        self.rls = ScalarRLS(1.0 / initial_mass, P0, R, forgetting, p_min, p_max)
        self._attitude_key = None     # the last attitude tuple and its row (R31, R32, R33)
        self._attitude_row = (0.0, 0.0, 1.0)
        self.learn_time = 0.0
        self.drift = None
        self._win_mass = 1.0 / self.rls.theta
        self._win_time = 0.0

    # -- state -------------------------------------------------------------------------
    @property
    def theta(self) -> float:
        """Estimate of 1/m [1/kg]."""
        return self.rls.theta

    @property
    def P(self) -> float:
        """Variance of the estimate of 1/m [1/kg^2]."""
        return self.rls.P

    @property
    def mass(self) -> float:
        """Mass estimate [kg] (1/theta; inf if theta is 0)."""
        theta = self.rls.theta
        return 1.0 / theta if theta != 0.0 else math.inf

    @property
    def variance(self) -> float:
        """Variance of the mass estimate [kg^2], delta method: P / theta^4."""
        theta = self.rls.theta
        t2 = theta * theta
        return self.rls.P / (t2 * t2) if theta != 0.0 else math.inf

    @property
    def converged(self) -> bool:
        """True once ``convergence_time`` of airborne learning has passed and the drift is small."""
        return self.learn_time >= self.convergence_time and self.drift is not None and self.drift <= self.max_drift

    def reset(self, initial_mass: float | None = None, P0: float | None = None) -> None:
        """Forget everything learnt; optionally with a new initial mass and variance."""
        if initial_mass is not None and not (_isfinite(initial_mass) and initial_mass > 0.0):
            raise ValueError(f"initial_mass must be finite and > 0, got {initial_mass!r}")
        self.rls.reset(None if initial_mass is None else 1.0 / initial_mass, P0)
        self.learn_time = 0.0
        self.drift = None
        self._win_mass = 1.0 / self.rls.theta
        self._win_time = 0.0

    # -- per-step ----------------------------------------------------------------------
    def measurement(
        self,
        thrust: float,
        attitude: Sequence[float] | None,
        specific_force: Sequence[float] | None,
    ) -> tuple[float, float] | None:
        """(y, Phi) of the selected mode, or None if the inputs do not allow a sample."""
        mode = self.mode
        if mode is MassMode.SPECIFIC_FORCE:
            if specific_force is None:
                return None
            return (-specific_force[2], thrust)
        if attitude is None:
            return None
        qw, qx, qy, qz = attitude
        nn = qw * qw + qx * qx + qy * qy + qz * qz
        if not (nn > 0.0 and _isfinite(nn)):
            return None
        r33 = (qw * qw - qx * qx - qy * qy + qz * qz) / nn
        if r33 < self.min_tilt_cosine:
            return None
        if mode is MassMode.HOVER:
            return (self.g, r33 * thrust)
        if specific_force is None:
            return None
        r31 = 2.0 * (qx * qz - qw * qy) / nn
        r32 = 2.0 * (qy * qz + qw * qx) / nn
        fx, fy, fz = specific_force
        return (-(r31 * fx + r32 * fy + r33 * fz), r33 * thrust)

    def update_thrust(
        self,
        thrust: float,
        attitude: Sequence[float] | None = None,
        specific_force: Sequence[float] | None = None,
        airborne: bool = True,
    ) -> bool:
        """One sample with collective thrust T [N]; True if the estimate learnt from it.

        ``attitude`` (w, x, y, z) body to NED (HOVER, GENERAL); ``specific_force`` the
        accelerometer (f_x, f_y, f_z) [m/s^2] in body FRD (GENERAL, SPECIFIC_FORCE).
        """
        if not airborne:
            return False
        if self.mode is _GENERAL and attitude is not None and specific_force is not None:
            # ``measurement`` of the general mode written out (the control cycle's hot path); the
            # attitude's row of R once per attitude (a tuple: it arrives at 250 Hz, samples at 1 kHz)
            if attitude is self._attitude_key:
                r31, r32, r33 = self._attitude_row
            else:
                qw, qx, qy, qz = attitude
                nn = qw * qw + qx * qx + qy * qy + qz * qz
                if not (nn > 0.0 and _isfinite(nn)):
                    return False
                r33 = (qw * qw - qx * qx - qy * qy + qz * qz) / nn
                r31 = 2.0 * (qx * qz - qw * qy) / nn
                r32 = 2.0 * (qy * qz + qw * qx) / nn
                if type(attitude) is tuple:
                    self._attitude_key = attitude
                    self._attitude_row = (r31, r32, r33)
            if r33 < self.min_tilt_cosine:
                return False
            fx, fy, fz = specific_force
            y = -(r31 * fx + r32 * fy + r33 * fz)
            phi = r33 * thrust
        else:
            sample = self.measurement(thrust, attitude, specific_force)
            if sample is None:
                return False
            y, phi = sample
        if not self.rls.update(phi, y):
            return False
        # the drift check's window (per learnt sample)
        dt = self.dt
        self.learn_time += dt
        self._win_time = win_time = self._win_time + dt
        if win_time >= self.drift_window:
            self._close_drift_window()
        return True

    def update(
        self,
        rotor_speeds: Sequence[float],
        attitude: Sequence[float] | None = None,
        specific_force: Sequence[float] | None = None,
        airborne: bool = True,
    ) -> bool:
        """One sample with rotor speeds n_i [rad/s] (measured or commanded); see update_thrust."""
        s = 0.0
        for n in rotor_speeds:
            s += n * n
        return self.update_thrust(self.kn * s, attitude, specific_force, airborne)

    def _close_drift_window(self) -> None:
        theta = self.rls.theta
        mass = 1.0 / theta if theta != 0.0 else math.inf
        if _isfinite(mass) and mass != 0.0 and _isfinite(self._win_mass):
            self.drift = abs(mass - self._win_mass) / (abs(mass) * self._win_time)
        else:
            self.drift = math.inf
        self._win_mass = mass
        self._win_time = 0.0

    # -- monitoring --------------------------------------------------------------------
    def check_plausibility(self, max_total_thrust: float) -> str | None:
        """None if the estimate is plausible, else a short reason (for STATUSTEXT).

        ``max_total_thrust`` [N]: the collective thrust at full rotor speed, computed with the
        same kn the estimator uses.
        """
        m = self.mass
        if not (_isfinite(m) and m > 0.0):
            return f"mass estimate not positive/finite ({m!r})"
        if m < self.mass_min or m > self.mass_max:
            return f"mass {m:.4g} kg outside [{self.mass_min:g}, {self.mass_max:g}] kg"
        ratio = max_total_thrust / (m * self.g)
        if not (self.thrust_to_weight_min <= ratio <= self.thrust_to_weight_max):
            return (
                f"thrust-to-weight {ratio:.3g} outside "
                f"[{self.thrust_to_weight_min:g}, {self.thrust_to_weight_max:g}] (kn wrong?)"
            )
        if self.learn_time >= self.convergence_time and self.drift is not None and self.drift > self.max_drift:
            return f"mass estimate still drifting {100.0 * self.drift:.3g} %/s"
        return None

    def is_plausible(self, max_total_thrust: float) -> bool:
        """True if ``check_plausibility`` finds nothing wrong."""
        return self.check_plausibility(max_total_thrust) is None
