"""A simulator and an onboard core coupled in one process, for fast tests of the control cycle.

The coupling carries what the MAVLink vehicle link carries (HIL_SENSOR fields, HIL_STATE_QUATERNION
attitude/altitude/climb rate at 250 Hz, ESC_STATUS rotor speeds in whole RPM at 250 Hz) with the
same quantisation, so a behaviour seen here is the behaviour over the link (tests/test_closed_loop.py
checks the two agree on the scenario figures)."""

import math
from types import SimpleNamespace

from onboard.airframe import load_airframe
from onboard.core import OnboardCore
from onboard.node.commands import CoreCommands
from protocol.params import PARAMS
from sim.cli import resolve_vehicle
from sim.vehicle import Vehicle


class Flight:
    def __init__(self, vehicle="hummingbird", *, params=None, auto=True, test_stand=False, seed=0,
                 saved=None, esc=True, **vehicle_kwargs):
        path = resolve_vehicle(vehicle)
        self.vehicle = Vehicle(str(path), seed=seed, rotational_only=test_stand, **vehicle_kwargs)
        values = {p.name: p.default for p in PARAMS}
        values.update(params or {})
        self.core = OnboardCore(load_airframe(path), values, saved, test_stand=test_stand, auto=auto)
        self.dt = 0.001
        self.steps = 0
        self.esc = esc               # ESC_STATUS at 250 Hz, or none (a vehicle without ESC telemetry)

    def step(self):
        v, core = self.vehicle, self.core
        if self.steps % 4 == 0:
            x, y, z = v.position
            core.on_state(SimpleNamespace(attitude_quaternion=list(v.quaternion), alt=int(round(-z * 1000)),
                                          vz=int(round(v.velocity[2] * 100))))
            speeds = v.rotor_speeds if self.esc else ()
            for first in range(0, len(speeds), 4):
                chunk = list(speeds[first:first + 4]) + [0.0] * (4 - len(speeds[first:first + 4]))
                core.on_esc(SimpleNamespace(index=first, time_usec=v.time_us,
                                            rpm=[int(round(n * 60 / (2 * math.pi))) for n in chunk]))
        s = v.sensors()
        core.on_sensor((v.time_us, *s.accel, *s.gyro, *s.mag, s.abs_pressure, 0.0, s.pressure_alt,
                        s.temperature, 0x1FFF, 0))
        v.step(core.controls, self.dt)
        self.steps += 1

    def run(self, seconds, until=None):
        for _ in range(int(round(seconds / self.dt))):
            self.step()
            if until is not None and until(self):
                return True
        return False

    @property
    def altitude(self):
        return -self.vehicle.position[2]

    def command(self, command, *params):
        """Run a command handler as the command server would; returns (result, progress, reason)."""
        handler = CoreCommands(self.core).handlers()[command]
        full = tuple(params) + (0.0,) * (7 - len(params))
        return handler(full, SimpleNamespace(get_srcSystem=lambda: 255, get_srcComponent=lambda: 190))
