"""A simple LiPo battery: open-circuit voltage over state of charge, internal resistance, rotor power.

Model (documented simplifications; the battery does not feed back into the motors):

    V_oc(soc)   = cells * v_cell(soc)     piecewise-linear LiPo curve below (4.20 V full, 3.30 V empty)
    P           = power_coefficient * sum_i T_i^1.5 + idle_power
                  momentum theory: ideal induced power of a rotor is T^1.5 / sqrt(2 rho A); the
                  coefficient folds in 1/sqrt(2 rho A) and the propeller, motor and ESC efficiency
                  (W/N^1.5; about 3.6 ideal for an 8-inch propeller, 10-20 real).
    I           = the current that delivers P at the terminals: P = (V_oc - I R) I
                  -> I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R); beyond the maximum power point
                  V_oc^2 / (4 R) the current saturates at V_oc / (2 R).
    V           = V_oc - I R                (terminal voltage, sags with current)
    soc_dot     = -I / (3600 * capacity_mah / 1000)
"""
from __future__ import annotations

import bisect
import math

# LiPo cell open-circuit voltage (V) against state of charge (0..1)
_SOC = (0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00)
_VCELL = (3.30, 3.50, 3.61, 3.69, 3.73, 3.77, 3.80, 3.84, 3.89, 3.96, 4.06, 4.20)


def cell_voltage(soc: float) -> float:
    """Open-circuit voltage of one LiPo cell at state of charge soc (clamped to 0..1), V."""
    s = 0.0 if soc < 0.0 else 1.0 if soc > 1.0 else soc
    i = bisect.bisect_right(_SOC, s) - 1
    if i >= len(_SOC) - 1:
        return _VCELL[-1]
    f = (s - _SOC[i]) / (_SOC[i + 1] - _SOC[i])
    return _VCELL[i] + f * (_VCELL[i + 1] - _VCELL[i])


class Battery:
    def __init__(self, *, cells: int = 3, capacity_mah: float = 2100.0,
                 internal_resistance: float = 0.045, power_coefficient: float = 15.0,
                 idle_power: float = 1.0, initial_charge: float = 1.0):
        self.cells = int(cells)
        self.capacity_mah = float(capacity_mah)
        self.internal_resistance = float(internal_resistance)
        self.power_coefficient = float(power_coefficient)
        self.idle_power = float(idle_power)
        self.soc = float(initial_charge)
        self._capacity_as = 3.6 * self.capacity_mah  # A s
        self.current = 0.0
        self.power = 0.0
        self.voltage = self.open_circuit_voltage()

    def open_circuit_voltage(self) -> float:
        return self.cells * cell_voltage(self.soc)

    @property
    def remaining(self) -> float:
        """Remaining charge, 0..1."""
        return self.soc

    def consumed_mah(self) -> float:
        return (1.0 - self.soc) * self.capacity_mah

    def step(self, rotor_thrusts, dt: float) -> None:
        """Draw the power of rotors producing `rotor_thrusts` (N each) for dt seconds."""
        k = self.power_coefficient
        p = self.idle_power
        for t in rotor_thrusts:
            if t > 0.0:
                p += k * t * math.sqrt(t)
        voc = self.open_circuit_voltage()
        r = self.internal_resistance
        if r > 0.0:
            disc = voc * voc - 4.0 * r * p
            i = (voc - math.sqrt(disc)) / (2.0 * r) if disc > 0.0 else voc / (2.0 * r)
        else:
            i = p / voc if voc > 0.0 else 0.0
        self.power = p
        self.current = i
        self.voltage = voc - i * r
        self.soc -= i * dt / self._capacity_as
        if self.soc < 0.0:
            self.soc = 0.0
