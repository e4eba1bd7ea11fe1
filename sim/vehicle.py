"""The simulated vehicle: motors + rigid body + sensors + battery + payload events, one `step` per tick.

    v = Vehicle(load_vehicle("hummingbird"), seed=1)
    while ...:
        v.step(controls, 0.001)       # controls[i] in [0, 1] = n_cmd,i / max_speed (HIL_ACTUATOR_CONTROLS)
        s = v.sensors()               # HIL_SENSOR fields
        v.position, v.quaternion, v.rates, v.rotor_speeds, v.battery_voltage, ...

Order inside one step of dt: (1) sanitise the controls (NaN/inf/negative -> 0, > 1 -> 1, missing -> 0,
extra entries ignored), (2) advance the rotor speeds (exact PT1, sim/motors.py), (3) integrate the rigid
body by RK4 with the rotor loads averaged over the step, (4) draw the battery current, (5) advance
the clock (integer microseconds) and apply the payload events that are due (time <= now): mass,
centre of mass and inertia change at that instant (thesis fig. 7.2/7.3); velocity and body rates are
kept.

Positions are those of the current centre of mass. Rotor and payload positions in the vehicle file
are relative to the reference point; the empty vehicle's centre of mass is at `vehicle.com` from it
(default: at the reference point), its inertia given about the CoM.

Optional effects (all off unless the vehicle file asks; off, the step is the plain one, bit for bit):
rotor and body aerodynamics ([aero], sim/aero.py: loads from the state at the start of the step and
the rotor speeds' mean over it, added to the rotor loads in (3)); per-motor lag and gain and a dead
time (sim/motors.py); a gyro low-pass and delay (after (3): the true rates go through an exact
first-order low-pass, alpha = 1 - exp(-2 pi f_c dt), then a delay line of whole steps; `sensors()`
adds bias, noise and quantisation to that, so the noise is what the driver outputs).

This is the truth: it never imports onboard/.
"""
from __future__ import annotations

import math
from collections import deque
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sim.aero import Aero
from sim.airframe import allocation_matrix
from sim.battery import Battery
from sim.motors import Motors
from sim.rigid_body import GRAVITY, RigidBody, quat_to_euler, tensor_to_vector
from sim.sensors import Sensors, SensorSample
from sim.vehicle_file import MassComposition, VehicleConfig, load_vehicle

_INF = math.inf


class VehicleState(NamedTuple):
    time_us: int
    position: tuple[float, float, float]       # m, NED (CoM)
    velocity: tuple[float, float, float]       # m/s, NED
    quaternion: tuple[float, float, float, float]  # (w, x, y, z) body FRD -> NED
    rates: tuple[float, float, float]          # rad/s, body FRD
    acceleration: tuple[float, float, float]   # m/s^2, NED (over the last step)
    rotor_speeds: tuple[float, ...]            # rad/s
    thrust_total: float                        # N
    battery_voltage: float                     # V
    battery_current: float                     # A
    battery_remaining: float                   # 0..1
    on_ground: bool


class Vehicle:
    """The true vehicle. See the module docstring for the step order and conventions.

    config          a VehicleConfig (or a path / shipped vehicle name, loaded with load_vehicle)
    seed            seed of the sensor noise (random.Random(seed)); runs are deterministic for a seed
    rotational_only the thesis's test stand (cases I-III): no translation, no gravity, no ground
    motor_dynamics  False: ideal actuator n = n_cmd (thesis case I; the gain is ignored as well)
    gyro_noise      overrides sensors.gyro_noise (rad/s, 1-sigma per sample) when not None
    gyro_quantization overrides sensors.gyro_quantization (rad/s step) when not None
    accel_noise     overrides sensors.accel_noise (m/s^2, 1-sigma per sample) when not None
    propeller_gyro  include the propeller gyroscopic torque eq. 3.4 (needs airframe.rotor_inertia > 0)
    position, quaternion, rates, velocity   initial state (NED m, (w,x,y,z), rad/s body, m/s NED)
    hovering        start with every rotor spinning at the hover speed (see hover_controls)
    """

    def __init__(self, config: VehicleConfig | str | Path, *, seed: int = 0,
                 rotational_only: bool = False, motor_dynamics: bool = True,
                 gyro_noise: float | None = None, gyro_quantization: float | None = None,
                 accel_noise: float | None = None,
                 propeller_gyro: bool = False,
                 position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                 quaternion=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), hovering: bool = False):
        if not isinstance(config, VehicleConfig):
            config = load_vehicle(config)
        self.config = config
        af = config.airframe
        if propeller_gyro and not af.rotor_inertia > 0.0:
            raise ValueError("propeller_gyro=True needs airframe.rotor_inertia > 0 in the vehicle file")
        self.rotational_only = bool(rotational_only)
        self.motor_dynamics = bool(motor_dynamics)
        self.propeller_gyro = bool(propeller_gyro)
        self.n_rotors = len(af.rotors)
        self.max_speed = af.max_speed

        self._mass = MassComposition(config.mass, config.inertia_tensor(), config.com)
        self._events = list(config.payload)
        props = self._mass.properties()
        self.body = RigidBody(props.mass, props.inertia, position=position, velocity=velocity,
                              quaternion=quaternion, rates=rates,
                              rotational_only=self.rotational_only)
        mc = config.motors
        self.motors = Motors(af.rotors, kn=af.kn, km=af.km,
                             time_constant=mc.time_constant, gain=mc.gain,
                             min_speed=af.min_speed, max_speed=af.max_speed,
                             dynamics=self.motor_dynamics, rotor_inertia=af.rotor_inertia,
                             gyro=self.propeller_gyro, com=props.com, time_constants=mc.time_constants,
                             gains=mc.gains, dead_time=mc.dead_time)
        self.com = props.com
        ac = config.aero
        self.aero = None
        if ac is not None and ac.enabled:
            self.aero = Aero(af.rotors, rotor_drag=ac.rotor_drag, inflow_thrust=ac.inflow_thrust,
                             flapping=ac.flapping, rotor_radius=ac.rotor_radius, kn=af.kn,
                             body_drag_linear=ac.body_drag_linear, body_drag_quadratic=ac.body_drag_quadratic,
                             wind=ac.wind, com=props.com)
        sc = config.sensors
        self._sensors = Sensors(seed=seed, gyro_noise=sc.gyro_noise if gyro_noise is None else gyro_noise,
                                gyro_bias=sc.gyro_bias,
                                gyro_quantization=sc.gyro_quantization if gyro_quantization is None else gyro_quantization,
                                accel_noise=sc.accel_noise if accel_noise is None else accel_noise, accel_bias=sc.accel_bias,
                                mag_noise=sc.mag_noise, mag_field=sc.mag_field,
                                baro_noise=sc.baro_noise, home_altitude=sc.home_altitude)
        bc = config.battery
        self.battery = Battery(cells=bc.cells, capacity_mah=bc.capacity_mah,
                               internal_resistance=bc.internal_resistance,
                               power_coefficient=bc.power_coefficient, idle_power=bc.idle_power,
                               initial_charge=bc.initial_charge)
        self.time_us = 0
        self._dt = None
        self._dt_us = 0
        # gyro driver: first-order low-pass (0 = off) and a delay of whole steps
        self._gyro_lp_hz = float(sc.gyro_lowpass_hz)
        self._gyro_delay = float(sc.gyro_delay)
        self._gyro_chain = self._gyro_lp_hz > 0.0 or self._gyro_delay > 0.0
        self._gyro_alpha = 1.0
        self._gyro_lp = (self.body.wx, self.body.wy, self.body.wz)
        self._gyro_line = deque([self._gyro_lp], maxlen=1)
        self._gyro_out = self._gyro_lp
        # the plain step and sensors unless an effect needs more (the plain ones stay the hot path)
        self._plain = self.aero is None and not self._gyro_chain
        if not self._plain:
            self.step = self._step_with_effects
            self.sensors = self._sensors_with_effects
        self._apply_due_events()
        if hovering:
            n_h = self.hover_speeds()
            self.motors.speeds = list(n_h)
            self.motors.update_loads_now()
        self.battery.step(self.motors.rotor_thrusts(), 0.0)

    # -- the tick ----------------------------------------------------------------------------------
    def step(self, controls, dt: float = 0.001) -> None:
        """Advance by dt (s) with normalised commands controls[i] = n_cmd,i / max_speed in [0, 1]."""
        # (_commands and _step_with_effects are this step with the optional effects: keep them alike)
        ms = self.max_speed
        nc = len(controls)
        cmd = []
        for i in range(self.n_rotors):
            if i < nc:
                c = controls[i]
                if type(c) is not float:
                    try:
                        c = float(c)
                    except (TypeError, ValueError):
                        c = 0.0
                if c >= 0.0:
                    if c > 1.0:
                        c = 1.0 if c < _INF else 0.0
                else:  # negative, -inf or NaN
                    c = 0.0
            else:
                c = 0.0
            cmd.append(c * ms)
        if dt != self._dt:
            if not (dt > 0.0 and math.isfinite(dt)):
                raise ValueError(f"dt must be > 0 s and finite, got {dt!r}")
            self._dt = dt
            self._dt_us = int(round(dt * 1e6))
        m = self.motors
        m.step(cmd, dt)
        self.body.step(0.0, 0.0, -m.thrust, m.L, m.M, m.N, dt, m.hz)
        self.battery.step(m.rotor_thrusts(), dt)
        self.time_us += self._dt_us
        if self._events and self._events[0].time_us <= self.time_us:
            self._apply_due_events()

    def _commands(self, controls) -> list[float]:
        """Step (1) of `step`: the sanitised commands in rad/s."""
        ms = self.max_speed
        nc = len(controls)
        cmd = []
        for i in range(self.n_rotors):
            c = controls[i] if i < nc else 0.0
            if type(c) is not float:
                try:
                    c = float(c)
                except (TypeError, ValueError):
                    c = 0.0
            if c >= 0.0:
                if c > 1.0:
                    c = 1.0 if c < _INF else 0.0
            else:  # negative, -inf or NaN
                c = 0.0
            cmd.append(c * ms)
        return cmd

    def _step_with_effects(self, controls, dt: float = 0.001) -> None:
        """`step` with the aerodynamic loads and the gyro chain (module docstring)."""
        cmd = self._commands(controls)
        if dt != self._dt:
            if not (dt > 0.0 and math.isfinite(dt)):
                raise ValueError(f"dt must be > 0 s and finite, got {dt!r}")
            self._dt = dt
            self._dt_us = int(round(dt * 1e6))
            self._set_gyro_chain(dt)
        m, b = self.motors, self.body
        old = m.speeds
        m.step(cmd, dt)
        if self.aero is not None:
            fx, fy, fz, tx, ty, tz = self.aero.loads(b, old, m.speeds)
            b.step(fx, fy, fz - m.thrust, m.L + tx, m.M + ty, m.N + tz, dt, m.hz)
        else:
            b.step(0.0, 0.0, -m.thrust, m.L, m.M, m.N, dt, m.hz)
        self.battery.step(m.rotor_thrusts(), dt)
        self.time_us += self._dt_us
        if self._events and self._events[0].time_us <= self.time_us:
            self._apply_due_events()
        if self._gyro_chain:
            a = self._gyro_alpha
            lx, ly, lz = self._gyro_lp
            lp = (lx + (b.wx - lx) * a, ly + (b.wy - ly) * a, lz + (b.wz - lz) * a)
            self._gyro_lp = lp
            line = self._gyro_line
            line.append(lp)
            self._gyro_out = line[0]

    def _set_gyro_chain(self, dt: float) -> None:
        if not self._gyro_chain:
            return
        f = self._gyro_lp_hz
        self._gyro_alpha = -math.expm1(-2.0 * math.pi * f * dt) if f > 0.0 else 1.0
        size = int(round(self._gyro_delay / dt)) + 1
        if size != self._gyro_line.maxlen:
            items = list(self._gyro_line)[-size:]
            self._gyro_line = deque([items[0]] * (size - len(items)) + items, maxlen=size)
            self._gyro_out = self._gyro_line[0]

    def _apply_due_events(self) -> None:
        changed = False
        while self._events and self._events[0].time_us <= self.time_us:
            self._mass.apply(self._events.pop(0))
            changed = True
        if not changed:
            return
        props = self._mass.properties()
        old = self.com
        self.body.set_mass_properties(props.mass, props.inertia)
        self.body.shift_reference(props.com[0] - old[0], props.com[1] - old[1], props.com[2] - old[2])
        self.motors.set_com(props.com)
        if self.aero is not None:
            self.aero.set_com(props.com)
        self.com = props.com

    # -- sensors -----------------------------------------------------------------------------------
    def sensors(self) -> SensorSample:
        """One sample of every sensor (gyro, accel, mag, baro) at the current time; draws noise."""
        b = self.body
        return self._sensors.sample(self.time_us, (b.qw, b.qx, b.qy, b.qz), (b.wx, b.wy, b.wz),
                                    (b.ax, b.ay, b.az), b.pz)

    def _sensors_with_effects(self) -> SensorSample:
        """`sensors` with the gyro chain's output in place of the true rates."""
        b = self.body
        rates = self._gyro_out if self._gyro_chain else (b.wx, b.wy, b.wz)
        return self._sensors.sample(self.time_us, (b.qw, b.qx, b.qy, b.qz), rates,
                                    (b.ax, b.ay, b.az), b.pz)

    # -- state -------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.time_us * 1e-6

    @property
    def position(self):
        return self.body.position

    @property
    def velocity(self):
        return self.body.velocity

    @property
    def quaternion(self):
        return self.body.quaternion

    @property
    def euler(self):
        """(roll, pitch, yaw) rad, ZYX."""
        return quat_to_euler(self.body.quaternion)

    @property
    def rates(self):
        return self.body.rates

    @property
    def acceleration(self):
        return self.body.acceleration

    @property
    def rotor_speeds(self) -> tuple[float, ...]:
        return tuple(self.motors.speeds)

    @property
    def thrust_total(self) -> float:
        """Total rotor thrust now (N)."""
        return self.motors.kn * sum(s * s for s in self.motors.speeds)

    @property
    def battery_voltage(self) -> float:
        return self.battery.voltage

    @property
    def battery_current(self) -> float:
        return self.battery.current

    @property
    def battery_remaining(self) -> float:
        return self.battery.remaining

    @property
    def on_ground(self) -> bool:
        return self.body.on_ground

    @property
    def state(self) -> VehicleState:
        b = self.body
        return VehicleState(self.time_us, b.position, b.velocity, b.quaternion, b.rates,
                            b.acceleration, self.rotor_speeds, self.thrust_total,
                            self.battery.voltage, self.battery.current, self.battery.remaining,
                            b.on_ground)

    def truth(self) -> dict:
        """The true parameters now: mass (kg), inertia (Jxx, Jyy, Jzz, Jyz, Jxz, Jxy) about the CoM
        (kg m^2), inertia_tensor, com (m, body FRD from the reference point), kn, km, gain,
        time_constant, max_speed, time_us."""
        af = self.config.airframe
        extra = {}
        mc = self.config.motors
        if self.motor_dynamics and mc.time_constants is not None:
            extra["time_constants"] = list(mc.time_constants)
        if self.motor_dynamics and mc.gains is not None:
            extra["gains"] = list(mc.gains)
        if mc.dead_time > 0.0:
            extra["dead_time"] = mc.dead_time
        return {
            "time_us": self.time_us,
            "mass": self.body.mass,
            "inertia": tensor_to_vector(self.body.inertia),
            "inertia_tensor": self.body.inertia,
            "com": self.com,
            "kn": af.kn,
            "km": af.km,
            "gain": self.config.motors.gain if self.motor_dynamics else 1.0,
            "time_constant": self.config.motors.time_constant if self.motor_dynamics else 0.0,
            "max_speed": af.max_speed,
            "min_speed": af.min_speed,
        } | extra

    def allocation_matrix(self) -> np.ndarray:
        """The true 4 x N allocation (L, M, N, T) = A n^2 about the current CoM (for tests)."""
        af = self.config.airframe
        return allocation_matrix(af.rotors, af.kn, af.km, self.com)

    def hover_speeds(self) -> tuple[float, ...]:
        """Rotor speeds (rad/s) giving zero torque and thrust = weight (minimum-norm n^2).

        In rotational_only mode the weight is still used (the test stand's operating point)."""
        a = self.allocation_matrix()
        rhs = np.array([0.0, 0.0, 0.0, self.body.mass * GRAVITY])
        n2, *_ = np.linalg.lstsq(a, rhs, rcond=None)
        return tuple(math.sqrt(max(0.0, float(v))) for v in n2)

    def hover_controls(self) -> list[float]:
        """The normalised commands (HIL_ACTUATOR_CONTROLS convention) that hover the true vehicle."""
        gains = self.motors.gains if self.motor_dynamics else [1.0] * self.n_rotors
        return [min(1.0, max(0.0, n / k / self.max_speed)) for n, k in zip(self.hover_speeds(), gains)]
