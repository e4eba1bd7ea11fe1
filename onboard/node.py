"""The onboard process: the imperative shell around ``onboard.core.OnboardCore``.

It owns the links (the vehicle link in PX4's simulator protocol, the GCS link), the parameter and
command servers, the telemetry schedule (in vehicle time), persistence and the loop-utilisation
measurement (the only wall-clock reading, for SYS_STATUS.load).  The PX4 ``src/modules`` half of
the design; the math is in the core and the algorithm modules beside it.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from onboard.core import OnboardCore
from onboard.links import VehicleLink
from onboard.persistence import StateStore
from protocol import hil_codec
from protocol.commands import CommandServer
from protocol.dialect import mavlink
from protocol.links import open_link
from protocol.param_server import ParamServer
from protocol.params import PARAMS

MSG_HIL_SENSOR = 107
MSG_HIL_STATE_QUATERNION = 115
MSG_ESC_STATUS = 291
MSG_BATTERY_STATUS = 147
LOCKSTEP_FLAG = 1
SAVE_PERIOD_S = 5.0  # vehicle time between state saves while running


@dataclass
class NodeConfig:
    vehicle_link: str = "tcp:127.0.0.1:4560"
    gcs: str | None = "udpout:127.0.0.1:14550"
    airframe_path: str = ""
    state_dir: str | None = None
    auto: bool = False
    test_stand: bool = False
    takeoff_altitude: float = 1.5
    param_overrides: dict = field(default_factory=dict)
    tlog: str | None = None
    system_id: int = 1


class Telemetry:
    """Decimates the GCS stream in vehicle time: stream name -> period (s)."""

    DEFAULT_PERIODS = {
        "HEARTBEAT": 1.0, "SYS_STATUS": 0.5, "ATTITUDE": 0.1, "ARC_INERTIA": 0.1, "ARC_MASS": 0.1,
        "ARC_RATE_LOOP": 0.04, "ARC_MONITOR": 0.5, "NAMED_VALUE_FLOAT": 0.5,
    }

    def __init__(self, periods=None) -> None:
        self.periods = dict(self.DEFAULT_PERIODS if periods is None else periods)
        self.next_due = {name: 0.0 for name in self.periods}

    def due(self, t: float):
        out = []
        for name, period in self.periods.items():
            if period > 0.0 and t >= self.next_due[name]:
                out.append(name)
                nxt = self.next_due[name] + period
                self.next_due[name] = nxt if nxt > t else t + period
        return out


class OnboardNode:
    """The whole onboard process; ``run`` is the loop."""

    def __init__(self, airframe, config: NodeConfig, log=None) -> None:
        self.airframe = airframe
        self.config = config
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.store = StateStore(config.state_dir, airframe.name, log=self.log) if config.state_dir else None

        # Parameters: defaults, then saved ones, then the command line.
        params = {p.name: p.default for p in PARAMS}
        saved = self.store.load() if self.store else None
        if saved:
            params.update({k: v for k, v in saved.get("params", {}).items() if k in params})
        for name, value in config.param_overrides.items():
            if name not in params:
                raise ValueError(f"unknown parameter {name}")
            params[name] = value
        self.param_server = ParamServer(PARAMS, params, on_set=self._on_param_set,
                                        system_id=config.system_id, component_id=1, explain=True)
        self.core = core = OnboardCore(airframe, self.param_server.values, saved, test_stand=config.test_stand,
                                       auto=config.auto, takeoff_altitude=config.takeoff_altitude)

        self.commands = CommandServer(system_id=config.system_id, component_id=1)
        for command, handler in core.command_handlers().items():
            self.commands.register(command, handler)

        self.vehicle = VehicleLink(config.vehicle_link)
        self.reader = hil_codec.FrameReader()
        self.seq = 0
        self.gcs = None
        self.gcs_last_heartbeat = None
        self.telemetry = Telemetry()
        self.cycles = 0
        self.busy_s = 0.0
        self.last_save_t = 0.0
        self._next_progress_t = 0.0
        self.mav = mavlink.MAVLink(None, srcSystem=config.system_id, srcComponent=1)

    def _on_param_set(self, name: str, value: float) -> None:
        self.core.apply_param(name, value)
        self._save()

    def statustext(self, severity: int, text: str) -> None:
        self.log(f"arc-onboard: {text}")
        if self.gcs is not None:
            self._gcs_send(self.mav.statustext_encode(severity, text[:50].encode()))

    def _gcs_send(self, msg) -> None:
        try:
            self.gcs.mav.send(msg)
        except OSError:
            pass

    def _after_cycle(self) -> None:
        """Telemetry, events and persistence, in vehicle time, after each control cycle."""
        core = self.core
        while core.outbox:
            self.statustext(*core.outbox.pop(0))
        t = core.t
        if self.gcs is not None:
            for name in self.telemetry.due(t):
                for msg in core.telemetry_messages(name, self.mav, t):
                    self._gcs_send(msg)
        if self.store and t - self.last_save_t >= SAVE_PERIOD_S:
            self._save()

    def service_gcs(self) -> None:
        """Read everything the GCS sent and answer it; stream pending PARAM_VALUEs."""
        gcs = self.gcs
        if gcs is None:
            return
        for _ in range(100):
            try:
                msg = gcs.recv_msg()
            except (OSError, ValueError):
                break
            if msg is None:
                break
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            if mtype == "HEARTBEAT":
                self.gcs_last_heartbeat = time.monotonic()
                continue
            target = getattr(msg, "target_system", None)
            if target not in (None, 0, self.config.system_id):
                continue
            if mtype.startswith("PARAM_"):
                for out in self.param_server.handle(msg):
                    self._gcs_send(out)
            elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
                for out in self.commands.handle(msg):
                    self._gcs_send(out)
        for out in self.param_server.poll(10):
            self._gcs_send(out)
        self._calibration_ack()

    def _calibration_ack(self) -> None:
        """IN_PROGRESS acks with progress while the manoeuvre runs, then the final ACCEPTED (as PX4's autotune)."""
        core = self.core
        requester = core.calibration_requester
        if requester is None or core.t < self._next_progress_t:
            return
        self._next_progress_t = core.t + 1.0
        done = not core.supervisor.calibrating
        result = mavlink.MAV_RESULT_ACCEPTED if done else mavlink.MAV_RESULT_IN_PROGRESS
        for out in self.commands.ack(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, result, requester[0], requester[1],
                                     progress=core.calibration_progress(),
                                     reason="ARC: calibration done" if done else ""):
            self._gcs_send(out)
        if done:
            core.calibration_requester = None

    # ================================================================= persistence
    def _save(self) -> None:
        if self.store is None:
            return
        self.last_save_t = self.core.t
        self.store.save({"params": dict(self.param_server.values), **self.core.snapshot()})

    # ================================================================= the loop
    def _send_actuators(self) -> None:
        core = self.core
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if core.supervisor.armed else 0
        frame = hil_codec.encode_hil_actuator_controls(self.seq, self.config.system_id, 1, core.t_us,
                                                       core.controls, mode, LOCKSTEP_FLAG)
        self.seq = (self.seq + 1) & 0xFF
        self.vehicle.send(frame)

    def _send_vehicle_heartbeat(self) -> None:
        msg = self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        self.vehicle.send(msg.pack(self.mav))

    def open_gcs(self) -> None:
        if self.config.gcs:
            self.gcs = open_link(self.config.gcs, self.config.system_id, 1, tlog_path=self.config.tlog)

    def run(self, max_seconds: float | None = None) -> None:
        self.open_gcs()
        last_hb_wall = 0.0
        last_hb_t = -1.0
        wall_start = time.monotonic()
        core = self.core
        self.log(f"arc-onboard: airframe {self.airframe.name} ({core.n_rotors} rotors), "
                 f"vehicle link {self.config.vehicle_link}, GCS {self.config.gcs}")
        try:
            while max_seconds is None or time.monotonic() - wall_start < max_seconds:
                if not self.vehicle.connected:
                    if not self.vehicle.connect():
                        self.service_gcs()
                        time.sleep(0.2)
                        continue
                    self.log("arc-onboard: vehicle link up")
                    self._send_vehicle_heartbeat()
                    last_hb_wall = time.monotonic()
                data = self.vehicle.recv(0.05)
                if data == b"":
                    self.log("arc-onboard: vehicle link lost, reconnecting")
                    self.vehicle.close()
                    self._save()
                    continue
                if data is None:
                    now = time.monotonic()
                    if now - last_hb_wall >= 1.0:
                        self._send_vehicle_heartbeat()
                        last_hb_wall = now
                    self.service_gcs()
                    continue
                self.reader.feed(data)
                for msgid, _sys, _comp, payload, _raw in self.reader.frames():
                    if msgid == MSG_HIL_SENSOR:
                        start = time.perf_counter()
                        core.on_sensor(hil_codec.decode_hil_sensor(payload))
                        self._send_actuators()
                        self._after_cycle()
                        self.cycles += 1
                        self.busy_s += time.perf_counter() - start
                        if core.t - last_hb_t >= 1.0:
                            # Loop utilisation: compute time per vehicle-time second (SYS_STATUS.load).
                            if last_hb_t >= 0.0:
                                core.load_permille = min(1000, int(1000.0 * self.busy_s / (core.t - last_hb_t)))
                            last_hb_t = core.t
                            self.busy_s = 0.0
                            self._send_vehicle_heartbeat()
                        if self.cycles % 10 == 0:
                            self.service_gcs()
                    elif msgid in (MSG_HIL_STATE_QUATERNION, MSG_ESC_STATUS, MSG_BATTERY_STATUS):
                        try:
                            msg = hil_codec.parse_slow(msgid, payload)
                        except Exception:  # a frame with a valid CRC but undecodable content
                            continue
                        if msgid == MSG_HIL_STATE_QUATERNION:
                            core.on_state(msg)
                        elif msgid == MSG_ESC_STATUS:
                            core.on_esc(msg)
                        else:
                            core.on_battery(msg)
        finally:
            self._save()
            self.vehicle.close()
