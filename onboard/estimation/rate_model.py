"""The axes a fit of the rate response may hand to the rate law (ARC_EST = 1).

The law's own gradient (eq. 5.20) learns the inertia from the tracking error; the damping and bias
columns it learns the same way, slowly (their regressors are small and, in a hover, nearly
constant), and what they have not learnt yet the gradient books as inertia: a centre of mass 2 mm
off, or motors 5 % apart without ESC telemetry to measure them, left the inertia 15 to 30 % off
on drawn vehicles (docs/adaptation.md sec. 8).  ``ActuatorLagFromRates`` fits the same model,
J w' + c g + D w + b = tau_cmd / (1 + T s) per axis, on filtered signals (least squares with the
reference model's rate as the instrument against the gyro's noise): every parameter at once,
over the whole manoeuvre.  It is read with T fixed at the law's motor time
constant (``fit_at``: the actuator model the law's pseudo-hedge uses; the fit's own best T can
sit at a spurious second minimum of the prediction-error curve at the grid's edge).  Where the
fit is trusted the law takes J, D and b from it and stops its own gradient on that axis
(certainty equivalence: the control law is eq. 5.21 with these values).

Trusted, per axis: at least MIN_LEARNING_S of learning (excited samples), J's relative standard
deviation at most MAX_REL_STD (the axis was excited enough to determine it), J finite and within
ARC_J_MIN .. ARC_J_MAX, D and b finite.  Pure.
"""

from __future__ import annotations

import math

__all__ = ["trusted_axes", "MAX_REL_STD", "MIN_LEARNING_S"]

MIN_LEARNING_S = 3.0     # s of excited samples on the axis
MAX_REL_STD = 0.03       # J's standard deviation / J


def trusted_axes(fits, j_min: float, j_max: float) -> list[tuple[int, float, float, float]]:
    """(axis, J kg m^2, D Nm s/rad, b Nm) of every axis of ``fits`` (``ActuatorLagFromRates.fit_at``'s
    list: (AxisFit, rel_std_J, seconds) or None per axis) that the law may take; D is clamped
    at 0 (rotors only damp)."""
    out = []
    for axis, item in enumerate(fits or ()):
        if item is None:
            continue
        fit, rel, seconds = item
        j, d, b = fit.inertia, fit.damping, fit.bias
        if not (seconds >= MIN_LEARNING_S and rel <= MAX_REL_STD):
            continue
        if not (math.isfinite(j) and math.isfinite(d) and math.isfinite(b)) or j <= 0.0 or not j_min <= j <= j_max:
            continue
        out.append((axis, j, max(d, 0.0), b))
    return out
