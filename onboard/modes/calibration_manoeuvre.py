"""The calibration manoeuvre: excite each body axis in turn (thesis fig. 5.3).

The adaptation law learns an axis only while the reference carries information on it (the
persistent-excitation condition of sec. 5.2); the thesis calibrates "every axis for a short period
of time".  We excite one axis at a time with a sine doublet of the body rate,

    w(t) = s_k A sin(2 pi t / P)   for period k = 0, 1, ... of the axis's window,  s_k = +1, -1, +1, ...

chosen over the square pulses of the figure because a smooth rate keeps the reference acceleration
(the regressor F of eq. 5.19) bounded, |w_dot| <= 2 pi A / P: the discrete adaptation law is
stable only while Gamma |F|^2 / K dt < 2 (docs/architecture.md sec. 6).  Each period integrates to a
zero angle change, and alternating signs make the mean tilt of consecutive periods cancel, so in
flight the vehicle comes back level with no net velocity.  ``angle`` gives that integral, the
attitude setpoint that goes with the rate, for flying the manoeuvre through attitude hold.

Pure: a function of the manoeuvre time only.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CalibrationManoeuvre:
    """One axis after the other: ``lead`` s of rest, then per axis ``cycles`` periods and ``gap`` s rest."""

    amplitude: tuple = (1.0, 1.0, 1.0)   # rad/s per axis
    period: tuple = (2.0, 2.0, 2.0)      # s per axis
    cycles: int = 2
    gap: float = 1.0                     # s of rest after each axis
    lead: float = 1.0                    # s of rest before the first axis
    axes: tuple = (0, 1, 2)
    shape: str = "sine"                  # "sine" doublets, or "square" pulses as in thesis fig. 5.9
    repeat: bool = False                 # start again when done (the thesis's 600 s bursting run)

    @property
    def duration(self) -> float:
        return self.lead + sum(self.cycles * self.period[a] + self.gap for a in self.axes)

    def windows(self):
        """(axis, start, end) of each excitation window, in manoeuvre time."""
        return list(self._windows())

    def _windows(self) -> tuple:
        cached = self.__dict__.get("_window_cache")
        if cached is None:
            t = self.lead
            out = []
            for a in self.axes:
                length = self.cycles * self.period[a]
                out.append((a, t, t + length))
                t += length + self.gap
            cached = tuple(out)
            object.__setattr__(self, "_window_cache", cached)  # frozen dataclass: computed once, not per sample
        return cached

    def setpoint(self, t: float):
        """(axis, rate, angle) at manoeuvre time t: the excited axis (-1 at rest), its rate (rad/s)
        and the matching angle offset (rad, zero at the start and end of every period)."""
        if self.repeat and t >= self.duration:
            t = math.fmod(t, self.duration)
        if self.shape == "multisine":
            raise ValueError("a multisine excites every axis at once: use rates()")
        for axis, start, end in self._windows():
            if start <= t < end:
                period = self.period[axis]
                amp = self.amplitude[axis]
                k, phase_t = divmod(t - start, period)
                sign = 1.0 if int(k) % 2 == 0 else -1.0
                if self.shape == "square":
                    half = 0.5 * period
                    rate = sign * amp if phase_t < half else -sign * amp
                    angle = sign * amp * (phase_t if phase_t < half else period - phase_t)
                    return axis, rate, angle
                w = 2.0 * math.pi / period
                rate = sign * amp * math.sin(w * phase_t)
                angle = sign * amp / w * (1.0 - math.cos(w * phase_t))
                return axis, rate, angle
        return -1, 0.0, 0.0

    def rates(self, t: float):
        """(p, q, r) of the manoeuvre at time t (rad/s): one axis at a time, or, for the "multisine"
        shape, all three at once with distinct frequencies (the rich excitation the six-parameter
        law needs to tell the products of inertia apart: the PE condition of sec. 5.2)."""
        if self.shape == "multisine":
            if t < self.lead or (not self.repeat and t >= self.duration):
                return 0.0, 0.0, 0.0
            s = t - self.lead
            ax, ay, az = self.amplitude
            return (ax * (math.sin(2.1 * s) + 0.5 * math.sin(5.3 * s)) / 1.5,
                    ay * math.sin(3.7 * s + 1.0),
                    az * math.sin(1.3 * s + 2.0))
        axis, rate, _angle = self.setpoint(t)
        out = [0.0, 0.0, 0.0]
        if axis >= 0:
            out[axis] = rate
        return tuple(out)

    def progress(self, t: float) -> float:
        """Fraction done, 0..1 (COMMAND_ACK progress is this times 100)."""
        if self.repeat:
            return math.fmod(max(t, 0.0), self.duration) / self.duration
        if t <= 0.0:
            return 0.0
        return min(1.0, t / self.duration)


# The thesis's test-stand cases I-III: 1 rad/s on each axis, as in fig. 5.3.
TEST_STAND = CalibrationManoeuvre(amplitude=(1.0, 1.0, 1.0), period=(2.0, 2.0, 2.0), cycles=2, gap=2.0, lead=1.0)
# In flight: smaller tilts (peak angle A P / pi = 15 deg on roll and pitch), gentler yaw so the
# rotors keep headroom (yaw authority is km times the thrust difference, sec. 3.2).
IN_FLIGHT = CalibrationManoeuvre(amplitude=(0.8, 0.8, 0.6), period=(1.0, 1.0, 2.0), cycles=4, gap=1.0, lead=1.0)


def manoeuvre(test_stand: bool, axes_mask: int = 7, shape: int = 0, repeat: bool = False) -> CalibrationManoeuvre:
    """The manoeuvre the parameters select: ARC_CAL_AXES (bit 0 x, 1 y, 2 z), ARC_CAL_SHAPE
    (0 sine doublets, 1 square pulses, 2 multisine on all axes at once, test stand only),
    ARC_CAL_LOOP (repeat until stopped)."""
    base = TEST_STAND if test_stand else IN_FLIGHT
    axes = tuple(a for a in (0, 1, 2) if int(axes_mask) & (1 << a)) or base.axes
    shape = {1: "square", 2: "multisine"}.get(int(shape), "sine")
    return dataclasses.replace(base, axes=axes, shape=shape, repeat=bool(repeat))
