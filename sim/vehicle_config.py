"""The validated contents of a vehicle file (sim/vehicle_file.py reads and checks the files): one
frozen dataclass per table, and the mass composition that payload pickups and drops change."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.airframe import Rotor, allocation_matrix
from sim.rigid_body import Tensor, add_tensors, inertia_tensor, parallel_axis
from sim.sensors import DEFAULT_MAG_FIELD


# ----------------------------------------------------------------------------------------------
# Configuration dataclasses
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MotorConfig:
    time_constant: float
    gain: float
    dead_time: float = 0.0
    time_constants: tuple[float, ...] | None = None   # per motor (explicit, or drawn from the spread)
    gains: tuple[float, ...] | None = None
    time_constant_spread: float = 0.0
    gain_spread: float = 0.0
    spread_seed: int = 0


@dataclass(frozen=True)
class SensorConfig:
    gyro_noise: float = 0.0
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_quantization: float = 0.0
    accel_noise: float = 0.0
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_noise: float = 0.0
    mag_field: tuple[float, float, float] = DEFAULT_MAG_FIELD
    baro_noise: float = 0.0
    home_altitude: float = 0.0
    esc_rate_hz: float = 250.0
    gyro_lowpass_hz: float = 0.0
    gyro_delay: float = 0.0


@dataclass(frozen=True)
class BatteryConfig:
    cells: int = 3
    capacity_mah: float = 2100.0
    internal_resistance: float = 0.045
    power_coefficient: float = 15.0
    idle_power: float = 1.0
    initial_charge: float = 1.0


@dataclass(frozen=True)
class AirframeConfig:
    name: str
    kn: float
    km: float
    max_speed: float
    rotors: tuple[Rotor, ...]
    min_speed: float = 0.0
    rotor_inertia: float = 0.0
    geometry: str | None = None
    arm_length: float | None = None

    def allocation_matrix(self, com=(0.0, 0.0, 0.0)) -> np.ndarray:
        return allocation_matrix(self.rotors, self.kn, self.km, com)


@dataclass(frozen=True)
class AeroConfig:
    """The [aero] table with every default resolved (sim/aero.py)."""
    enabled: bool
    rotor_radius: float
    air_density: float
    rotor_drag: float
    inflow_thrust: float
    flapping: float
    body_drag_linear: tuple[float, float, float]
    body_drag_quadratic: tuple[float, float, float]
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PayloadEvent:
    time: float
    action: str  # "pickup" | "drop"
    mass: float
    inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def time_us(self) -> int:
        return int(round(self.time * 1e6))


@dataclass(frozen=True)
class MassProperties:
    mass: float                          # kg
    com: tuple[float, float, float]      # m, body FRD, relative to the reference point
    inertia: Tensor                      # kg m^2 about the CoM (eq. 5.2 entries)


@dataclass(frozen=True)
class VehicleConfig:
    name: str
    mass: float
    inertia: tuple[float, float, float]
    motors: MotorConfig
    airframe: AirframeConfig
    products: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    payload: tuple[PayloadEvent, ...] = ()
    source: str = ""
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    aero: AeroConfig | None = None

    def inertia_tensor(self) -> Tensor:
        return inertia_tensor(self.inertia, self.products)

    def base_mass_properties(self) -> MassProperties:
        return MassProperties(self.mass, self.com, self.inertia_tensor())

    @property
    def aero_on(self) -> bool:
        return self.aero is not None and self.aero.enabled


# ----------------------------------------------------------------------------------------------
# Mass composition (payload pickup/drop)
# ----------------------------------------------------------------------------------------------

class MassComposition:
    """Mass, first moment and inertia about the reference point; payloads add or remove linearly."""

    def __init__(self, mass: float, inertia_about_com: Tensor, com=(0.0, 0.0, 0.0)):
        self.mass = float(mass)
        self.moment = tuple(self.mass * float(c) for c in com)
        self.j_ref = add_tensors(inertia_about_com, parallel_axis(self.mass, com))

    def apply(self, event: PayloadEvent) -> None:
        sign = 1.0 if event.action == "pickup" else -1.0
        m = sign * event.mass
        self.mass += m
        self.moment = tuple(s + m * d for s, d in zip(self.moment, event.offset))
        own = inertia_tensor(event.inertia)
        self.j_ref = add_tensors(self.j_ref, add_tensors(own, parallel_axis(event.mass, event.offset)),
                                 sign)

    def properties(self) -> MassProperties:
        if not self.mass > 0.0:
            return MassProperties(self.mass, (0.0, 0.0, 0.0), self.j_ref)
        com = tuple(s / self.mass for s in self.moment)
        j = add_tensors(self.j_ref, parallel_axis(self.mass, com), -1.0)
        # symmetrise exactly against rounding
        j = ((j[0][0], j[0][1], j[0][2]), (j[0][1], j[1][1], j[1][2]), (j[0][2], j[1][2], j[2][2]))
        return MassProperties(self.mass, com, j)  # type: ignore[arg-type]
