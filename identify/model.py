"""What identification produces and what it reads: the identified per-axis model and the common
sample structure every log reader returns.

Per body axis the model is the one the onboard's rates-based estimator fits
(onboard/estimation/actuator_lag_from_rates.py, eq. 1, with a normalised command u):

    w_dot = b_eff u / (1 + T s) e^(-d s) - (D / J) w - bias

b_eff (rad/s^2 per unit command) is 1 / J of that fit when the command is the autopilot's
normalised torque (PX4's torque setpoint in -1..1, ArduPilot's RATE.*Out); with the rotor geometry
and the rotor constant the absolute inertia follows (J = arm x thrust per unit command / b_eff).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["AXES", "AxisModel", "LogSamples"]

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class AxisModel:
    """One body axis as identified from a log; a None quantity was not identified (see reasons)."""
    axis: str                          # "roll" | "pitch" | "yaw"
    effectiveness: float | None        # rad/s^2 per unit normalised command (as the autopilot logs it)
    time_constant_s: float | None      # first-order lag from command to angular acceleration, s
    delay_s: float | None              # pure delay, s (absorbed into time_constant_s when None)
    damping_per_s: float | None        # D / J, 1/s
    bias: float | None                 # rad/s^2 (constant angular acceleration the command cancels)
    inertia_kg_m2: float | None        # absolute inertia, only with the geometry and the rotor constant
    identified: dict[str, bool]        # per quantity: "effectiveness", "lag", "damping", "bias", "inertia"
    reasons: dict[str, str]            # why a quantity is not identified ("" when it is)
    r2_heldout: float | None           # held-out R^2 (the worse of the two halves) where the axis moves
    ci: dict[str, tuple[float, float]] = field(default_factory=dict)   # 95 % interval per quantity
    r2_heldout_all: float | None = None   # the same over every airborne sample, the hovers too
    excited_s: float | None = None        # s of airborne time where the axis moves
    lag_assumed_s: float | None = None    # the lag a design assumes when the log does not identify it, s


@dataclass(frozen=True)
class LogSamples:
    """A log's samples on one time base (the rate-loop samples), in SI units unless stated.

    Arrays have N rows; motor-count columns M. Commands are normalised as the autopilot logs them.
    """
    t_s: np.ndarray                    # (N,) seconds from the log's start, increasing
    gyro: np.ndarray                   # (N, 3) body rates, rad/s
    command: np.ndarray                # (N, 3) normalised roll/pitch/yaw torque command
    thrust: np.ndarray                 # (N,) normalised collective thrust command, 0..1
    motors: np.ndarray | None          # (N, M) normalised motor outputs 0..1, or None
    esc_rad_s: np.ndarray | None       # (N, M) ESC-measured rotor speeds, rad/s, or None (NaN where no sample)
    accel: np.ndarray                  # (N, 3) specific force in body axes, m/s^2 (NaN where absent)
    airborne: np.ndarray               # (N,) bool: the log's own land detector, or derived
    parameters: dict[str, float]       # the log's parameters by name
    rate_hz: float                     # the rate-loop samples' median rate
    source: str                        # "ulog" | "dataflash" | "tlog"
    vehicle_type: str                  # "multirotor" | "fixed_wing" | "rover" | ... | "unknown"
    autopilot: str = "unknown"         # "px4" | "ardupilot" | "arc" | "unknown"
    hover_estimate: np.ndarray | None = None   # (N,) the autopilot's own hover-thrust estimate, or None
    airborne_source: str = "derived"   # "land_detector" | "derived"
    notes: tuple[str, ...] = ()        # what the reader found missing or assumed
    tilt_cos: np.ndarray | None = None         # (N,) cos(roll) cos(pitch), where the log has the attitude
    rate_sp: np.ndarray | None = None          # (N, 3) the rate loop's setpoint, rad/s, where the log has it
