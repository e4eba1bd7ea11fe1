"""One simulated flight recorded sample by sample, as an autopilot's logger sees it.

The simulator (``sim.server.SimServer`` with its ``sim.vehicle.Vehicle``) and the onboard's
functional core (``onboard.core.OnboardCore``) run in this process in lockstep, coupled by the
same MAVLink frames the vehicle link carries: the server's HIL_SENSOR / HIL_STATE_QUATERNION /
ESC_STATUS / BATTERY_STATUS bytes are parsed with the onboard's own frame reader and decoders,
and the core's controls go back as a HIL_ACTUATOR_CONTROLS frame the server decodes.  Only the
sockets are left out, so a recording costs no process start and no scheduling.

Each logged row holds, at the HIL_SENSOR's time: the gyro and accelerometer as the autopilot
received them, the true body rates, attitude, position, velocity and rotor speeds, and what the
onboard computed from that sample: the torque (N m) and thrust (N) commands, the rate setpoint,
the normalised rotor commands (n_cmd / n_max), armed and its mass estimate.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field, replace

import numpy as np

from identify.authority import torque_authority

G = 9.80665


@dataclass
class FlightLog:
    """A recorded flight: the airframe the autopilot knows, the rows, and the truth (never logged)."""
    vehicle: str
    rotors: tuple                 # (x, y, z, spin_sign) per rotor, body FRD m; spin +1 ccw
    kn: float                     # N/(rad/s)^2
    km: float                     # m
    max_speed: float              # rad/s
    sensor_rate_hz: float
    log_rate_hz: float
    data: dict                    # name -> np.ndarray, one row per logged sample (see record_flight)
    truth: dict = field(default_factory=dict)
    esc_rate_hz: float = 250.0    # the vehicle's ESC telemetry rate (0: none, the log has no rotor speeds)

    def esc_rows(self) -> np.ndarray:
        """(N,) True where the log has an ESC report: none without ESC telemetry, else at most one per
        ESC period (the logger writes what the ESCs sent, at their rate)."""
        t = self.data["t_us"]
        out = np.zeros(len(t), dtype=bool)
        if self.esc_rate_hz <= 0.0 or not len(t):
            return out
        period_us = 1e6 / self.esc_rate_hz
        last = None
        for k, ts in enumerate(t):
            if last is None or ts - last >= period_us - 1.0:
                out[k] = True
                last = ts
        return out

    def every(self, n: int) -> "FlightLog":
        """The same flight logged at 1/n of the rate: every n-th row (what record_flight writes at
        that rate, the rows being the sensor samples at multiples of the logging period)."""
        return replace(self, log_rate_hz=self.log_rate_hz / n, data={k: v[::n] for k, v in self.data.items()})

    @property
    def n_rotors(self) -> int:
        return len(self.rotors)

    @property
    def rotor_thrust_max(self) -> float:
        """T_max = kn n_max^2, N: the thrust of one rotor at full command."""
        return self.kn * self.max_speed ** 2

    @property
    def authority(self) -> tuple[float, float, float]:
        """Torque of one unit of normalised command per axis, N m (identify.authority)."""
        return torque_authority([r[:2] for r in self.rotors], self.rotor_thrust_max,
                                [self.km] * self.n_rotors)

    @property
    def torque_normalised(self) -> np.ndarray:
        """(N, 3) the torque command / torque authority: what the log's torque setpoint holds."""
        return self.data["torque"] / np.array(self.authority)

    @property
    def thrust_normalised(self) -> np.ndarray:
        """(N,) the collective thrust command / (n T_max), 0..1."""
        return self.data["thrust"] / (self.n_rotors * self.rotor_thrust_max)

    @property
    def hover_thrust_estimate(self) -> float:
        """The hover thrust (normalised) the autopilot would store: its last mass estimate's."""
        mass = float(self.data["mass_estimate"][-1])
        return mass * G / (self.n_rotors * self.rotor_thrust_max)


def record_flight(scenario_name: str, *, vehicle: str | None = None, params: dict | None = None, seed: int = 0,
                  duration: float | None = None, log_rate_hz: float = 250.0, workdir: str | None = None) -> FlightLog:
    """Fly scenario ``scenario_name`` in process (as ``arc-scenario`` flies it over the links) and
    record it at ``log_rate_hz``, which must divide the scenario's sensor rate."""
    from harness.scenarios.definitions import SCENARIOS, Scenario
    from harness.scenarios.run import with_payload
    from onboard.airframe import load_airframe
    from onboard.core import OnboardCore
    from protocol import hil_codec
    from protocol.dialect import mavlink
    from protocol.params import PARAMS
    from sim.server import SimServer
    from sim.vehicle import Vehicle
    from sim.vehicle_file import load_vehicle, resolve_vehicle

    if scenario_name not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario_name!r}")
    base = SCENARIOS[scenario_name]
    scenario = Scenario(**{**base.__dict__, **({"duration": duration} if duration else {})})
    every = scenario.rate_hz / log_rate_hz
    if not (log_rate_hz > 0 and abs(every - round(every)) < 1e-9 and round(every) >= 1):
        raise ValueError(f"log rate {log_rate_hz:g} Hz must divide the sensor rate {scenario.rate_hz:g} Hz")
    every = int(round(every))
    vehicle_path = resolve_vehicle(vehicle or scenario.vehicle)
    config = load_vehicle(vehicle_path)
    if scenario.payload:
        vehicle_path = with_payload(vehicle_path, config, scenario, workdir or tempfile.mkdtemp(prefix="arc-log-"))
    values = {p.name: p.default for p in PARAMS}
    values.update(scenario.params)
    values.update(params or {})
    sim_vehicle = Vehicle(str(vehicle_path), seed=seed, rotational_only=scenario.test_stand,
                          motor_dynamics=scenario.motor_dynamics, gyro_noise=scenario.gyro_noise,
                          gyro_quantization=scenario.gyro_quantization, accel_noise=scenario.accel_noise)
    server = SimServer(sim_vehicle, rate_hz=scenario.rate_hz, duration=scenario.duration, truth_hz=0.0,
                       log=lambda text: None)
    airframe = load_airframe(vehicle_path)
    core = OnboardCore(airframe, values, None, test_stand=scenario.test_stand, auto=True)
    reader = hil_codec.FrameReader()
    n = len(airframe.rotors)
    rows = {k: [] for k in ("t_us", "gyro", "accel", "gyro_true", "q", "position", "velocity", "rotor_speed",
                            "motors", "torque", "thrust", "rate_sp", "armed", "landed", "mass_estimate",
                            "battery_v")}
    end_us = int(scenario.duration * 1e6)
    armed_flag = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    sensor_id, state_id = hil_codec.HIL_SENSOR_ID, hil_codec.HIL_STATE_QUATERNION_ID
    esc_id, battery_id = hil_codec.ESC_STATUS_ID, hil_codec.BATTERY_STATUS_ID
    seq = 0
    step = 0
    while sim_vehicle.time_us < end_us:
        reader.feed(server.sensor_frames())
        sample = None
        for msgid, _sys, _comp, payload, _raw in reader.frames():
            if msgid == sensor_id:
                sample = hil_codec.decode_hil_sensor(payload)
                core.on_sensor(sample)
            elif msgid == state_id:
                core.on_state(hil_codec.decode_hil_state_quaternion(payload))
            elif msgid == esc_id:
                core.on_esc(hil_codec.decode_esc_status(payload))
            elif msgid == battery_id:
                core.on_battery(hil_codec.parse_slow(msgid, payload))
        if sample is not None and step % every == 0:
            armed = core.supervisor.armed
            rows["t_us"].append(sample[0])
            rows["accel"].append(sample[1:4])
            rows["gyro"].append(sample[4:7])
            rows["gyro_true"].append(tuple(sim_vehicle.rates))
            rows["q"].append(tuple(sim_vehicle.quaternion))
            rows["position"].append(tuple(sim_vehicle.position))
            rows["velocity"].append(tuple(sim_vehicle.velocity))
            rows["rotor_speed"].append(tuple(sim_vehicle.rotor_speeds))
            rows["motors"].append(tuple(core.controls[:n]))
            rows["torque"].append(tuple(core.torque))
            rows["thrust"].append(core.thrust if armed else 0.0)
            rows["rate_sp"].append(tuple(core.rate_des))
            rows["armed"].append(armed)
            rows["landed"].append(sim_vehicle.on_ground or not core.airborne)
            rows["mass_estimate"].append(core.mass.mass)
            rows["battery_v"].append(sim_vehicle.battery_voltage)
        frame = hil_codec.encode_hil_actuator_controls(seq, 1, 1, core.t_us or 0, core.controls,
                                                       armed_flag if core.supervisor.armed else 0, 1)
        seq = (seq + 1) & 0xFF
        server._handle(frame)  # the simulator decodes the controls from the frame, as off the socket
        server._step(truth_logged=True)
        step += 1
    data = {k: np.asarray(v, dtype=np.int64 if k == "t_us" else bool if k in ("armed", "landed") else float)
            for k, v in rows.items()}
    truth = {"mass": config.mass, "inertia": tuple(config.inertia), "motor_time_constant": config.motors.time_constant,
             "motor_gain": config.motors.gain, "scenario": scenario_name, "seed": seed}
    return FlightLog(config.name, tuple(airframe.rotors), airframe.kn, airframe.km, airframe.max_speed,
                     scenario.rate_hz, log_rate_hz, data, truth, esc_rate_hz=config.sensors.esc_rate_hz)


def rpm(rad_s):
    """Rotor speed in revolutions per minute, as ESCs report it."""
    return np.asarray(rad_s) * (60.0 / (2.0 * math.pi))
