"""The vehicle state the onboard core works on, as last received from the vehicle link.

``VehicleState`` is the part of ``OnboardCore`` that takes in the vehicle link's slower messages
(HIL_STATE_QUATERNION: attitude, altitude, climb rate; ESC_STATUS: rotor speeds; BATTERY_STATUS)
and holds what they said; ``OnboardCore.on_sensor`` takes the HIL_SENSOR samples.  Plain fields,
no I/O.
"""

from __future__ import annotations

import math

from onboard.rotation import G

RPM_TO_RAD_S = 2.0 * math.pi / 60.0

_isfinite = math.isfinite


class VehicleState:
    """Mixin of ``OnboardCore``: the vehicle's state and the handlers of the messages that bring it."""

    def _init_vehicle_state(self, n_rotors: int) -> None:
        self.t = 0.0                 # s, the last HIL_SENSOR's time_usec
        self.t_us = None
        self.gyro = (0.0, 0.0, 0.0)
        self.accel = (0.0, 0.0, -G)
        self.quat = (1.0, 0.0, 0.0, 0.0)
        self.have_state = False
        self.have_state_alt = False
        self.altitude = 0.0          # m above the start, up
        self.climb_rate = 0.0        # m/s, up
        self.alt_origin = None
        self.rotor_meas = None       # rad/s from ESC_STATUS
        self.rotor_meas_t = -1.0
        self.esc_fresh = False       # a complete ESC sample arrived since the last control cycle
        self._meas_sum_sq = None     # sum of n^2 and the wrench of rotor_meas (None: not computed since it changed)
        self._meas_wrench = None
        self.battery_voltage = 0.0
        self.battery_current = -1.0
        self.battery_remaining = -1

    def on_state(self, msg) -> None:
        w, x, y, z = msg.attitude_quaternion
        if _isfinite(w) and _isfinite(x) and _isfinite(y) and _isfinite(z):
            norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
            self.quat = (w / norm, x / norm, y / norm, z / norm)
            self.have_state = True
        alt = msg.alt * 1e-3
        if self.alt_origin is None or not self.have_state_alt:
            self.alt_origin = alt
            self.have_state_alt = True
        self.altitude = alt - self.alt_origin
        self.climb_rate = -msg.vz * 1e-2

    def on_esc(self, msg) -> None:
        if self.rotor_meas is None:
            self.rotor_meas = [0.0] * self.n_rotors
        self._meas_sum_sq = self._meas_wrench = None
        meas = self.rotor_meas
        n_rotors = self.n_rotors
        i = first = msg.index
        for rpm in msg.rpm:
            if i < n_rotors:
                meas[i] = abs(rpm) * RPM_TO_RAD_S
            i += 1
        if first + 4 >= n_rotors:
            self.rotor_meas_t = msg.time_usec * 1e-6
            self.esc_fresh = True
            self.motor_gain.update(self.rotor_meas)

    def on_battery(self, msg) -> None:
        cells = [v for v in msg.voltages if v != 65535]
        self.battery_voltage = sum(cells) * 1e-3
        self.battery_current = msg.current_battery * 1e-2 if msg.current_battery >= 0 else -1.0
        self.battery_remaining = msg.battery_remaining
