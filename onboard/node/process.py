"""The onboard process: the imperative shell around ``onboard.core.OnboardCore``.

It owns the loop: the vehicle link (PX4's simulator protocol), the parameter and command servers,
persistence, the link failsafes and the loop-utilisation measurement.  The GCS side (the GCS
link, its telemetry, its input, signing set-up) is ``onboard.node.gcs_service``; the MAVLink
commands are mapped to the core in ``onboard.node.commands`` and its state encoded as telemetry
in ``onboard.node.telemetry``.  The PX4 ``src/modules`` half of the design; the math is in the
core and the algorithm modules beside it.

Clocks: control runs on the vehicle link's ``time_usec`` only.  The wall clock (``time.monotonic``)
is read for what is wall-time by nature: the GCS heartbeat watchdog, the vehicle-link silence
failsafe (real-time mode), the link byte budget, and the loop's own utilisation.

Hot path (one HIL_SENSOR): select on the vehicle socket (and the GCS fd), recv, decode with the
fixed-struct codec, ``core.on_sensor``, encode and send HIL_ACTUATOR_CONTROLS, then one comparison
for telemetry when nothing is due.  The GCS is served while waiting for the next sample (one
message at a time, so a flood on the GCS port delays a sample by one message at most) and, so
that a fast simulator cannot starve it, a little every ``GCS_SERVICE_EVERY`` cycles.
"""

from __future__ import annotations

import select
import sys
import time
from array import array
from dataclasses import dataclass, field

from onboard.modes import failsafe as fs
from onboard.core import OnboardCore
from onboard.node.commands import CoreCommands, NodeCommands
from onboard.node.gcs_service import GCS_CPU_BURST_S, GCS_CPU_SHARE, SIGNING_KEY_FILE, GcsService
from onboard.node.links import GcsLink, VehicleLink
from onboard.node.telemetry import MAV_SEVERITY
from onboard.node.persistence import (BackgroundSaver, StateStore, airframe_fingerprint, apply_learned, check_state,
                                      learned_state)
from protocol import hil_codec
from protocol.commands import CommandServer
from protocol.dialect import mavlink
from protocol.param_server import ParamServer
from protocol.params import PARAMS
from protocol.signing import load_key_file
from protocol.telemetry import TelemetryScheduler, TokenBucket

LOCKSTEP_FLAG = 1
SAVE_PERIOD_S = 5.0        # vehicle time between state saves while running
FROZEN_NOTICE_S = 10.0  # s between repeats of the frozen-adaptation STATUSTEXT
GCS_SERVICE_EVERY = 10     # cycles: the GCS gets at least one message's service this often
ANSWER_TEXTS_PER_S = 5.0   # STATUSTEXTs explaining refusals (PARAM_ERROR/COMMAND_ACK reasons), at most:
ANSWER_TEXTS_BURST = 20.0  # a flood of bad requests must not become a flood of text
CYCLE_BIN_US = 5           # cycle-time histogram: 5 us bins up to 10 ms
CYCLE_BINS = 2000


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
    signing_key: bytes | None = None     # 32 bytes (protocol.signing.resolve_key)
    gcs_secure: bool | None = None       # None: serial links are secure, network links are not
    realtime: bool = False               # the vehicle link runs in real time: silence is a failsafe
    save_period: float = SAVE_PERIOD_S   # vehicle seconds between saves


class OnboardNode(GcsService):
    """The whole onboard process; ``run`` is the loop."""

    def __init__(self, airframe, config: NodeConfig, log=None) -> None:
        self.airframe = airframe
        self.config = config
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.notices: list[tuple[int, str]] = []  # told to every GCS when its first heartbeat arrives
        self.store = (StateStore(config.state_dir, airframe.name, log=self.log,
                                 fingerprint=airframe_fingerprint(airframe)) if config.state_dir else None)
        self.saver = BackgroundSaver(self.store, log=self.log) if self.store else None

        # Saved state: checked value by value; another airframe's is not applied (and we say so).
        saved = self.store.load() if self.store else None
        if self.store and self.store.refused_reason:
            self.notices.append((mavlink.MAV_SEVERITY_WARNING, f"ARC: {self.store.refused_reason}"))
        if saved is not None:
            saved, problems = check_state(saved, PARAMS, len(airframe.rotors))
            for problem in problems:
                self.notices.append((mavlink.MAV_SEVERITY_WARNING, f"ARC: {problem}"))

        # Parameters: defaults, then saved ones, then the command line.
        params = {p.name: p.default for p in PARAMS}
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
        if saved:
            restored = apply_learned(core, saved)
            if restored:
                self.log(f"arc-onboard: restored {', '.join(restored)} from {self.store.path}")
        self.notices.extend((MAV_SEVERITY[sev], text) for sev, text in core.outbox)  # sent at start and to each new GCS
        core.outbox.clear()

        self.commands = CommandServer(system_id=config.system_id, component_id=1)
        self.core_commands = CoreCommands(core)
        for command, handler in self.core_commands.handlers().items():
            self.commands.register(command, handler)
        NodeCommands(self).register(self.commands)

        self.vehicle = VehicleLink(config.vehicle_link)
        self.reader = hil_codec.FrameReader()
        self.seq = 0
        self.mav = mavlink.MAVLink(None, srcSystem=config.system_id, srcComponent=1)

        # Signing: the command line's key, else the one a secure link provisioned earlier.
        key = config.signing_key
        if key is None and self.store is not None:
            key_path = self.store.directory / SIGNING_KEY_FILE
            if key_path.exists():
                try:
                    key = load_key_file(key_path)
                except ValueError as exc:
                    self.log(f"arc-onboard: {exc}; signing off")
        self.gcs: GcsLink | None = None
        self._initial_key = key
        # Signing timestamps must only grow, even across a restart on a computer without a real-time
        # clock: the last one is saved, and the next run starts 10 s (1e6 units) past it.
        saved_stamp = saved.get("signing_timestamp") if saved else None
        self._signing_floor = int(saved_stamp) + 1_000_000 if isinstance(saved_stamp, int) and saved_stamp > 0 else 0
        self.telemetry: TelemetryScheduler | None = None

        # Failsafes and counters.
        self.gcs_monitor = fs.GcsLinkMonitor()
        self.vehicle_fs = fs.VehicleLinkFailsafe(float(self.param_server.values["ARC_FS_LAND_S"]))
        self._fs_controls = [0.0] * 16
        self.cycles = 0
        self.ready_reads = 0         # vehicle reads that found the sample waiting (no select)
        self.busy_s = 0.0
        self.last_save_t = 0.0
        self._deferred: list = []     # messages a command handler wants sent after its ACK
        self._statustext_id = 0
        self._frozen_notice_t = 0.0   # vehicle time of the next check for the frozen-adaptation notice
        self._frozen_seen = False
        self.gcs_messages = 0
        self.gcs_bad = 0
        self.gcs_errors = 0
        self._gcs_cpu = GCS_CPU_BURST_S      # CPU-time tokens for GCS input (refilled at GCS_CPU_SHARE)
        self._gcs_cpu_t = time.monotonic()
        self.gcs_throttled = 0               # times GCS input was paused to keep within its CPU share
        self._answer_texts = TokenBucket(ANSWER_TEXTS_PER_S, ANSWER_TEXTS_BURST)
        self.answer_texts_dropped = 0
        self._idle_next = 0.0                # wall time of the next check for "no control cycles lately"
        self._idle_cycles = -1
        self.setup_signing_refused = 0
        self.cycle_hist = array("l", bytes(8 * CYCLE_BINS))  # compute time per cycle, 5 us bins

    # ================================================================= parameters, persistence
    def _on_param_set(self, name: str, value: float) -> None:
        self.core.apply_param(name, value)
        if name == "ARC_FS_LAND_S":
            self.vehicle_fs.land_after_s = float(value)
        self._save()

    def _save(self) -> None:
        if self.saver is None:
            return
        self.last_save_t = self.core.t
        state = {"params": dict(self.param_server.values), **learned_state(self.core)}
        if self.gcs is not None and self.gcs.key is not None:
            state["signing_timestamp"] = self.gcs.signing_timestamp
        self.saver.submit(state)

    # ================================================================= loop measurement
    def cycle_percentile(self, q: float, reset: bool = False) -> float:
        """Compute time per cycle (us) below which a fraction ``q`` of the cycles since the last reset fell."""
        hist = self.cycle_hist
        total = sum(hist)
        if total == 0:
            return 0.0
        need = q * total
        acc = 0
        value = 0.0
        for i in range(CYCLE_BINS):
            acc += hist[i]
            if acc >= need:
                value = (i + 1) * CYCLE_BIN_US
                break
        if reset:
            for i in range(CYCLE_BINS):
                hist[i] = 0
        return float(value)

    # ================================================================= after each control cycle
    def _after_cycle(self) -> None:
        """Telemetry, events and persistence, in vehicle time, after each control cycle."""
        core = self.core
        if core.outbox:
            while core.outbox:
                severity, text = core.outbox.pop(0)
                self.statustext(MAV_SEVERITY[severity], text)
        t = core.t
        if t >= self._frozen_notice_t:  # while a monitor holds adaptation frozen, say so every 10 s
            text = core.frozen_notice()
            if text is not None and self._frozen_seen:  # (the core said it at the trip itself)
                self.statustext(mavlink.MAV_SEVERITY_WARNING, text)
            self._frozen_seen = text is not None
            self._frozen_notice_t = t + (FROZEN_NOTICE_S if text is not None else 1.0)
        telemetry = self.telemetry
        if telemetry is not None:
            due = telemetry.due(t)
            if due and self.gcs.up:
                now = time.monotonic()
                for name in due:
                    if telemetry.admit(name, now):
                        self._send_stream(name, now)
        if self.saver is not None and t - self.last_save_t >= self.config.save_period:
            self._save()

    # ================================================================= vehicle link
    def _send_actuators(self) -> None:
        core = self.core
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if core.supervisor.armed else 0
        frame = hil_codec.encode_hil_actuator_controls(self.seq, self.config.system_id, 1, core.t_us,
                                                       core.controls, mode, LOCKSTEP_FLAG)
        self.seq = (self.seq + 1) & 0xFF
        self.vehicle.send(frame)

    def _send_failsafe_actuators(self, now: float) -> None:
        """Level-hover (then landing) command while the vehicle link is silent (real-time mode)."""
        core = self.core
        vfs = self.vehicle_fs
        controls = fs.hover_controls(core, vfs.thrust_fraction(now), self._fs_controls) if core.supervisor.armed \
            else [0.0] * 16
        t_us = (core.t_us or 0) + int((now - vfs.last_sample) * 1e6)
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if core.supervisor.armed else 0
        frame = hil_codec.encode_hil_actuator_controls(self.seq, self.config.system_id, 1, t_us, controls, mode, 0)
        self.seq = (self.seq + 1) & 0xFF
        self.vehicle.send(frame)

    def _vehicle_failsafe(self, now: float) -> None:
        vfs = self.vehicle_fs
        event = vfs.update(now)
        if event == "hold":
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL,
                            f"ARC: vehicle link silent: level hover, landing in {vfs.land_after_s:g} s")
        elif event == "land":
            if self.core.supervisor.flying:
                self.core.supervisor.land()
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "ARC: vehicle link still silent: landing")
        if vfs.send_due(now) and self.vehicle.connected:
            self._send_failsafe_actuators(now)

    def _send_vehicle_heartbeat(self) -> None:
        msg = self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        self.vehicle.send(msg.pack(self.mav))

    def _wait_vehicle(self, timeout: float):
        """Vehicle bytes (b'' when it closed, None after ``timeout``), serving the GCS meanwhile."""
        vsock = self.vehicle.sock
        gcs = self.gcs
        deadline = time.monotonic() + timeout
        while True:
            gfd = gcs.fileno() if gcs is not None and gcs.up else None
            now = time.monotonic()
            remaining = deadline - now
            if gfd is not None:
                left = self._gcs_cpu_left(now)
                if left <= 0.0:  # over its CPU share: leave the GCS socket alone for a while
                    self.gcs_throttled += 1
                    gfd = None
                    pause = -left / GCS_CPU_SHARE + 1e-4
                    if pause < remaining:
                        remaining = pause
                elif gcs.buffered:
                    remaining = 0.0
            if remaining < 0.0:
                remaining = 0.0
            try:
                ready, _, _ = select.select([vsock] if gfd is None else [vsock, gfd], [], [], remaining)
            except (OSError, ValueError):  # the GCS fd went away under us
                ready = [vsock] if gfd is None else []
                if gcs is not None:
                    gcs.lost(time.monotonic(), "select failed")
            if vsock in ready:
                return self.vehicle.read()
            if gfd is not None and (ready or gcs.buffered):
                self.service_gcs(max_messages=1)
                continue
            if time.monotonic() >= deadline:
                return None

    def run(self, max_seconds: float | None = None) -> None:
        self.open_gcs()
        last_hb_wall = 0.0
        last_hb_t = -1.0
        wall_start = time.monotonic()
        core = self.core
        vfs = self.vehicle_fs
        realtime = self.config.realtime
        hist = self.cycle_hist
        top_bin = CYCLE_BINS - 1
        self.log(f"arc-onboard: airframe {self.airframe.name} ({core.n_rotors} rotors), "
                 f"vehicle link {self.config.vehicle_link}{' (real time)' if realtime else ''}, GCS {self.config.gcs}")
        for severity, text in self.notices:
            self.statustext(severity, text)
        try:
            while max_seconds is None or time.monotonic() - wall_start < max_seconds:
                if not self.vehicle.connected:
                    if not self.vehicle.connect():
                        self.service_gcs()
                        if realtime:
                            self._vehicle_failsafe(time.monotonic())
                        time.sleep(0.05 if vfs.active else 0.2)
                        continue
                    self.log("arc-onboard: vehicle link up")
                    self._send_vehicle_heartbeat()
                    last_hb_wall = time.monotonic()
                timeout = 0.05
                if realtime:
                    left = vfs.timeout(time.monotonic())
                    if left is not None and left < timeout:
                        timeout = left
                # The next sample is often there already (lockstep: the simulator ran while we sent
                # the actuators): read it without the select; else wait for it, serving the GCS.
                data = self.vehicle.read_ready()
                if data is None:
                    data = self._wait_vehicle(timeout)
                else:
                    self.ready_reads += 1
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
                    if realtime:
                        self._vehicle_failsafe(now)
                    self.service_gcs()
                    continue
                self.reader.feed(data)
                for msgid, _sys, _comp, payload, _raw in self.reader.frames():
                    if msgid == hil_codec.HIL_SENSOR_ID:
                        start = time.perf_counter()
                        if realtime and vfs.on_sample(time.monotonic()) == "regained":
                            self.statustext(mavlink.MAV_SEVERITY_NOTICE, "ARC: vehicle link back")
                        core.on_sensor(hil_codec.decode_hil_sensor(payload))
                        self._send_actuators()
                        self._after_cycle()
                        self.cycles += 1
                        spent = time.perf_counter() - start
                        self.busy_s += spent
                        b = int(spent * (1e6 / CYCLE_BIN_US))
                        hist[b if b < top_bin else top_bin] += 1
                        if core.t - last_hb_t >= 1.0:
                            # Loop utilisation: compute time per vehicle-time second (SYS_STATUS.load).
                            if last_hb_t >= 0.0:
                                core.load_permille = min(1000, int(1000.0 * self.busy_s / (core.t - last_hb_t)))
                            last_hb_t = core.t
                            self.busy_s = 0.0
                            self._send_vehicle_heartbeat()
                        if self.cycles % GCS_SERVICE_EVERY == 0:
                            self.service_gcs(max_messages=1)
                    elif msgid == hil_codec.HIL_STATE_QUATERNION_ID:  # 250 Hz: the lean decoders, not pymavlink's
                        core.on_state(hil_codec.decode_hil_state_quaternion(payload))
                    elif msgid == hil_codec.ESC_STATUS_ID:
                        core.on_esc(hil_codec.decode_esc_status(payload))
                    elif msgid == hil_codec.BATTERY_STATUS_ID:
                        try:
                            msg = hil_codec.parse_slow(msgid, payload)
                        except Exception:  # a frame with a valid CRC but undecodable content
                            continue
                        core.on_battery(msg)
        finally:
            self.close()

    def close(self) -> None:
        """Save the state (waiting for the disk) and close the links."""
        self._save()
        if self.saver is not None:
            self.saver.close()
        self.vehicle.close()
        if self.gcs is not None:
            self.gcs.close()
