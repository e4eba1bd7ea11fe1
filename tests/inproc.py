"""A simulator and an onboard core coupled in one process, for fast tests of the control cycle.

``Flight`` couples them through what the MAVLink vehicle link carries (HIL_SENSOR fields,
HIL_STATE_QUATERNION attitude/altitude/climb rate at 250 Hz, ESC_STATUS rotor speeds in whole RPM
at 250 Hz) with the same quantisation, so a behaviour seen here is the behaviour over the link.
``fly_scenario`` flies a scenario of harness.scenarios.definitions through the link's frames
themselves and returns the summary the two-process runner would: the same figures, to the last bit
(tests/test_robust_scenarios.py checks it)."""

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


def fly_scenario(name, *, params=None, seed=0, duration=None, vehicle=None):
    """Scenario ``name`` of harness.scenarios.definitions flown in this process; returns its summary as
    ``harness.scenarios.run.run_scenario`` does (``transport`` "in-process").

    The two programs are coupled through the frames the vehicle link carries, without the socket:
    the simulator server's own frames (HIL_SENSOR, HIL_STATE_QUATERNION, ESC_STATUS, BATTERY_STATUS,
    in its order and with its noise draws) decoded as the onboard decodes them, and the onboard's
    HIL_ACTUATOR_CONTROLS handed to the server as off the socket, one per sample as in lockstep.  The
    vehicle file, simulator options (``vehicle_options``) and onboard parameters are the runner's,
    stored as the onboard's parameter server stores them (float32 / int); the telemetry is what the
    onboard would stream (its stream scheduler and encoder in vehicle time, each message packed and
    decoded again as a ground station decodes it); the truth rows are the simulator's (50 Hz)."""
    import tempfile
    import time

    from harness.scenarios.definitions import vehicle_options
    from harness.scenarios.run import Telemetry, scenario_setup, summarise, with_payload
    from onboard.node import telemetry as streams
    from protocol import hil_codec
    from protocol.dialect import mavlink
    from protocol.param_server import ParamServer
    from protocol.telemetry import TelemetryScheduler
    from sim.server import SimServer

    scenario, vehicle_path, config, all_params = scenario_setup(name, vehicle, params, duration)
    values = ParamServer(PARAMS, {k: float(v) for k, v in all_params.items()}).values
    with tempfile.TemporaryDirectory(prefix=f"arc-inproc-{name}-") as workdir:
        path = with_payload(vehicle_path, config, scenario, workdir) if scenario.payload else vehicle_path
        sim = Vehicle(str(path), seed=seed, **vehicle_options(scenario))
        core = OnboardCore(load_airframe(path), values, None, test_stand=scenario.test_stand, auto=True)
    server = SimServer(sim, rate_hz=scenario.rate_hz, duration=scenario.duration, truth_hz=0.0, log=lambda _: None)
    reader = hil_codec.FrameReader()
    ids = (hil_codec.HIL_SENSOR_ID, hil_codec.HIL_STATE_QUATERNION_ID, hil_codec.ESC_STATUS_ID,
           hil_codec.BATTERY_STATUS_ID)
    schedule = TelemetryScheduler(streams.STREAMS_FAST, None)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    armed_flag = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    recorded = Telemetry()
    truth_rows = []
    end_us = int(scenario.duration * 1e6)
    truth_every = max(1, round(scenario.rate_hz / 50.0))
    seq = 0
    started = time.monotonic()
    while sim.time_us < end_us:
        if server.steps % truth_every == 0:
            b = sim.body
            truth_rows.append({"t": sim.time_us * 1e-6, "pos": [b.px, b.py, b.pz], "q": [b.qw, b.qx, b.qy, b.qz],
                               "mass": b.mass})
        reader.feed(server.sensor_frames())
        for msgid, _sys, _comp, payload, _raw in reader.frames():
            if msgid == ids[0]:
                core.on_sensor(hil_codec.decode_hil_sensor(payload))
            elif msgid == ids[1]:
                core.on_state(hil_codec.decode_hil_state_quaternion(payload))
            elif msgid == ids[2]:
                core.on_esc(hil_codec.decode_esc_status(payload))
            elif msgid == ids[3]:
                core.on_battery(hil_codec.parse_slow(msgid, payload))
        server._handle(hil_codec.encode_hil_actuator_controls(seq, 1, 1, core.t_us, core.controls,
                                                              armed_flag if core.supervisor.armed else 0, 1))
        seq = (seq + 1) & 0xFF
        server._step(truth_logged=True)
        while core.outbox:
            text = core.outbox.pop(0)[1].encode("utf-8", "replace")
            for first in range(0, len(text), 50):   # STATUSTEXT chunks, as the onboard sends them
                recorded.statustext.append(text[first:first + 50].decode("utf-8", "replace"))
        for stream in schedule.due(core.t):
            for msg in streams.messages(core, stream, mav, core.t):
                recorded.add(mav.decode(bytearray(msg.pack(mav))))
    return summarise(name, scenario, config, all_params, recorded, truth_rows,
                     wall_time_s=time.monotonic() - started, transport="in-process")
