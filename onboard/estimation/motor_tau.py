"""The motor time constant the rate law's actuator model uses, learnt in flight (thesis sec. 3.4,
sec. 5.3.2 pseudo-hedging; docs/motor_lag.md).

``MotorTauLearner`` feeds one of two estimators and decides when the law's T changes:

* with ESC telemetry, ``MotorLagEstimator`` (``motor_lag``): the commands sent since the last
  ESC sample enter its PT1 bank once per ESC sample, as their mean held over the block (the mean
  keeps the input's integral, so the response differs from the sample-by-sample one only by the
  commands' variation within the block: second order in block / T, under 1 % of that variation
  for a 4 ms block and T >= 30 ms), then the speeds measured at that sample teach it;
* without, ``ActuatorLagFromRates`` (``actuator_lag_from_rates``, the caller feeds ``rates``
  directly: one call per sample) on the gyro and the torque command, learning only while the
  rates are excited (the calibration manoeuvre, the excitation monitor's verdict), its filters
  and bank at 1 kHz / ``RATES_DECIMATION``.

``evaluate`` (every ``ESTIMATE_PERIOD_S`` of sample time, not per sample) runs the active
estimator's ``estimate``; ``proposal`` returns the T the law should switch to, or None: only an
identified T, only when it differs from the law's by more than ``SWITCH_HYSTERESIS`` (a changing T
changes the law's filters; the caller also holds it during the calibration manoeuvre).

Pure: no I/O, no clock (time is the samples' time ``t``).  A non-finite sample is skipped by the
estimators and leaves them as they were.
"""

from __future__ import annotations

import math

from onboard.estimation.actuator_lag_from_rates import ActuatorLagFromRates
from onboard.estimation.motor_lag import MotorLagEstimator

__all__ = ["MotorTauLearner", "SOURCE_PARAMETER", "SOURCE_ESC", "SOURCE_RATES", "MOTOR_TAU_PRIOR"]

# ARC_MOTOR_TAU_SOURCE
SOURCE_PARAMETER, SOURCE_ESC, SOURCE_RATES = 0, 1, 2
SOURCE_NAMES = {SOURCE_PARAMETER: "parameter", SOURCE_ESC: "ESC", SOURCE_RATES: "rates"}
# T [s] the law assumes until one is identified (the thesis's motors, fig. 3.4)
MOTOR_TAU_PRIOR = 0.05
# The estimators' estimate() allocates and solves small systems (0.4-1.3 ms here): twice a second.
ESTIMATE_PERIOD_S = 0.5
# The law's T changes only by more than this fraction.
SWITCH_HYSTERESIS = 0.05
# The rates bank and its filters every 10th sample (100 Hz at 1 kHz; F's corner 10 Hz).
RATES_DECIMATION = 10
# A gap between two ESC samples longer than this (s): the block re-synchronises, no learning.
ESC_BLOCK_MAX_S = 0.05


class MotorTauLearner:
    """T from ESC speeds or the rate response, and whether the law should switch to it."""

    def __init__(self, n_motors: int, max_speed: float, dt: float = 0.001, prior: float = MOTOR_TAU_PRIOR):
        self.prior = self.default_prior = float(prior)
        self.esc = MotorLagEstimator(n_motors, max_speed, prior=self.prior)
        self.rates = ActuatorLagFromRates(dt=dt, decimation=RATES_DECIMATION, prior=self.prior, corrected=True,
                                          instrumented=True)
        self._cmds = []              # rotor commands since the last ESC sample (one list per step)
        self._block_t = None         # s, time of the last ESC sample
        self.esc_samples = 0         # ESC samples learnt from
        self.next_evaluation = 0.0   # s, sample time of the next ``evaluate``
        self._esc_identified = False  # the last ESC fit identified T
        self._turn = True            # ESC not identifying T: whose turn (see ``evaluate``)
        # With the rate model on (ARC_EST = 1) its fit at the law's T runs half a period after
        # the T fit: each takes up to about a millisecond here, and two in one control step
        # would delay that step by two.
        self.next_rates_evaluation = 0.5 * ESTIMATE_PERIOD_S
        self.source = SOURCE_PARAMETER   # where the latest estimate came from (ESC or rates)
        self.estimate = math.nan     # s, the latest identified T (NaN until one is)
        self.rel_std = math.nan
        self.identified = False      # the latest fit identified T
        self.reason = "no estimate yet"

    def restore(self, time_constant: float) -> bool:
        """Start from a saved T (the prior of both estimators, and ``estimate``); False if not usable."""
        if not (math.isfinite(time_constant) and time_constant > 0.0):
            return False
        t = float(time_constant)
        self.prior = t
        self.esc.restore([t] * self.esc.n_motors, t)
        self.rates.restore([t, t, t], t)
        self.estimate = t
        return True

    def reset(self) -> None:
        """Forget what was learnt, a restored T too: back to the default prior."""
        self.prior = self.default_prior
        self.esc.reset()
        self.rates.reset()
        self.esc.restore([self.prior] * self.esc.n_motors, self.prior)
        self.rates.restore([self.prior] * 3, self.prior)
        self._cmds = []
        self._block_t = None
        self.source = SOURCE_PARAMETER
        self.estimate = self.rel_std = math.nan
        self.identified = False
        self.reason = "reset"

    @property
    def best(self) -> float:
        """The T to assume now: the latest identified one, else the prior."""
        return self.estimate if self.estimate == self.estimate else self.prior

    # ------------------------------------------------------------ per sample
    def esc_step(self, t: float, rotor_cmd, speeds=None) -> None:
        """One control step with ESC telemetry: ``speeds`` [rad/s] when a new ESC sample arrived at
        this step (else None), then ``rotor_cmd`` [rad/s], the commands just sent."""
        if speeds is not None:
            cmds = self._cmds
            t0 = self._block_t
            self._block_t = t
            self._cmds = [rotor_cmd]
            if cmds and t0 is not None:   # (after a gap the block is long: re-synchronise only)
                h = t - t0
                if h > 0.0:
                    k = 1.0 / len(cmds)
                    self.esc.predict([sum(col) * k for col in zip(*cmds)], h)
                    if h <= ESC_BLOCK_MAX_S and self.esc.update(speeds):
                        self.esc_samples += 1
            return
        self._cmds.append(rotor_cmd)

    # --------------------------------------------------------------- results
    def evaluate(self, t: float, with_esc: bool, rates_fed: bool = False) -> None:
        """The active estimator's fit (ESC if ``with_esc``, else rates); at ``next_evaluation``.

        ``rates_fed``: the rates estimator is fed with ESC telemetry too (the rate model).  Then,
        while the ESC fit does not identify T (ESC samples too sparse for fast motors: at 32 Hz a
        10 ms motor settles between two), every other evaluation is the rates fit's: one
        estimate() per evaluation (each takes up to about a millisecond)."""
        self.next_evaluation = t + ESTIMATE_PERIOD_S
        use_rates = not with_esc
        if with_esc and rates_fed and not self._esc_identified:
            self._turn = not self._turn
            use_rates = self._turn
        if not use_rates:
            veh = self.esc.estimate().vehicle
            self._esc_identified = veh.identified
            source = SOURCE_ESC
        else:
            veh = self.rates.estimate().vehicle
            source = SOURCE_RATES
        self.identified = veh.identified
        self.reason = veh.reason
        if veh.identified and math.isfinite(veh.time_constant) and veh.time_constant > 0.0:
            self.estimate = veh.time_constant
            self.rel_std = veh.rel_std
            self.source = source

    def evaluate_rates(self, t: float, time_constant: float) -> list:
        """The rates fit with the lag fixed at ``time_constant`` (s, the law's T), per axis
        (``ActuatorLagFromRates.fit_at``), for the rate model; at ``next_rates_evaluation``."""
        self.next_rates_evaluation = t + ESTIMATE_PERIOD_S
        return self.rates.fit_at(time_constant)

    def forget_rates(self) -> None:
        """Forget the rates fit's data (the inertia was reset), keep the T in use as its prior."""
        best = self.best
        self.rates.reset()
        self.rates.restore([best] * 3, best)

    def proposal(self, current: float):
        """The T [s] the law should switch to from ``current``, or None (not identified, or within
        the hysteresis)."""
        if not self.identified:
            return None
        est = self.estimate
        if current > 0.0 and abs(est - current) <= SWITCH_HYSTERESIS * current:
            return None
        return est
