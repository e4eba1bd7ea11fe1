"""Which mass the thrust feed-forward may use (thesis ch. 6, fig. 6.1, sec. 6.3 case II).

``MassPlausibility`` checks a learnt estimate against the airframe's physical bounds (the
estimator's ``check_plausibility``), lets a drifting estimate pass for ``DRIFT_PERSISTENCE_S``
(a payload change moves it for a few seconds too: only a drift that goes on is implausible), and
keeps the fallback the feed-forward uses while the estimate is implausible: the last plausible
estimate, else the lift-off mass, else the initial mass.  ``liftoff_mass`` is the lift-off
measurement: Newton on the thrust the rotors deliver (allocation's kn, measured speeds) and the
accelerometer's specific force, m = T / -f_z, independent of the mass estimator and of a wrong kn
in it.  No I/O: the checks return the text to report.
"""

from __future__ import annotations

import math

from onboard.events import Severity

# A mass estimate that keeps moving for this long (s) is flagged as drifting (not a payload step).
DRIFT_PERSISTENCE_S = 4.0
# Learnt samples between two checks (the first learnt sample is checked at once).
CHECK_EVERY = 20


def liftoff_mass(thrust: float, specific_force_z: float) -> float:
    """m = T / -f_z at lift-off (f_z floored at 1 m/s^2 in magnitude)."""
    return thrust / max(-specific_force_z, 1.0)


class MassPlausibility:
    """The plausibility verdict on the mass estimate and the fallback mass."""

    def __init__(self, initial_mass: float) -> None:
        self.initial_mass = initial_mass  # MASS_INIT (or the saved estimate): the last resort
        self.fallback = initial_mass      # what the feed-forward uses when the estimate is implausible
        self.plausible = True             # until a check of a learnt estimate says otherwise
        self.problem = None
        self.liftoff_mass = None
        self._drift_since = None
        self._countdown = 0

    def due(self) -> bool:
        """Called per learnt sample: True on the first, then every CHECK_EVERY."""
        self._countdown -= 1
        if self._countdown <= 0:
            self._countdown = CHECK_EVERY
            return True
        return False

    def check(self, estimator, max_total_thrust: float, t: float, mass_init: float):
        """Check the estimate at vehicle time ``t``; returns (Severity, text) to report, or None.

        ``max_total_thrust`` [N]: full rotor speed with the estimator's kn; ``mass_init`` MASS_INIT
        (a fallback still on it is replaced by the lift-off mass when there is one)."""
        problem = estimator.check_plausibility(max_total_thrust)
        if problem is not None and "drifting" in problem:
            if self._drift_since is None:
                self._drift_since = t
            if t - self._drift_since < DRIFT_PERSISTENCE_S:
                problem = None
        else:
            self._drift_since = None
        report = None
        if problem is None:
            self.fallback = estimator.mass
            if self.problem is not None:
                report = (Severity.NOTICE, f"ARC: mass estimate plausible again: {estimator.mass:.3f} kg")
        elif self.plausible or problem.split(" ")[0] != (self.problem or "").split(" ")[0]:
            if self.liftoff_mass is not None and self.fallback == mass_init:
                self.fallback = self.liftoff_mass
            report = (Severity.WARNING, f"ARC: mass implausible ({problem}); feed-forward on {self.fallback:.3f} kg")
        self.plausible = problem is None
        self.problem = problem
        return report

    def lifted_off(self, thrust: float, specific_force_z: float, learned: bool) -> None:
        """Record the lift-off mass; it becomes the fallback unless a plausible estimate exists."""
        self.liftoff_mass = liftoff_mass(thrust, specific_force_z)
        if not learned or not self.plausible:
            self.fallback = self.liftoff_mass

    def reset(self, mass_init: float) -> None:
        """The estimate was reset to ``mass_init``."""
        self.fallback = mass_init

    def mass_for_control(self, estimator, learned: bool) -> float:
        """The estimate while learnt and plausible (and finite, positive), else the fallback."""
        if learned and self.plausible:
            mass = estimator.mass
            if 0.0 < mass < math.inf:
                return mass
        return self.fallback
