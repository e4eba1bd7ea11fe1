"""The onboard process: the imperative shell around ``onboard.core.OnboardCore``.

It owns the links (the vehicle link in PX4's simulator protocol, the GCS link), the parameter and
command servers, the telemetry schedule, persistence, signing, the link failsafes and the
loop-utilisation measurement.  The PX4 ``src/modules`` half of the design; the math is in the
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

import math
import os
import select
import sys
import time
from array import array
from dataclasses import dataclass, field

from onboard.modes import failsafe as fs
from onboard.core import OnboardCore
from onboard.node.links import GcsLink, VehicleLink
from onboard.node.persistence import BackgroundSaver, StateStore, airframe_fingerprint, apply_learned, check_state
from protocol import ftp, hil_codec
from protocol.commands import CommandServer
from protocol.dialect import mavlink
from protocol.param_server import ParamServer
from protocol.params import PARAMS
from protocol.signing import KEY_LEN, SENSITIVE_IDS, load_key_file, write_key_file
from protocol.telemetry import StreamSpec, TelemetryScheduler, TokenBucket, frame_bytes

MSG_HIL_SENSOR = 107
MSG_HIL_STATE_QUATERNION = 115
MSG_ESC_STATUS = 291
MSG_BATTERY_STATUS = 147
LOCKSTEP_FLAG = 1
SAVE_PERIOD_S = 5.0        # vehicle time between state saves while running
GCS_SERVICE_EVERY = 10     # cycles: the GCS gets at least one message's service this often
PARAM_BURST_UNBOUNDED = 2  # PARAM_VALUEs per service turn on UDP/TCP (serial: the byte budget decides)
GCS_CPU_SHARE = 0.15       # of one core, at most, for reading and answering the GCS (a flood is dropped
GCS_CPU_BURST_S = 0.02     # by the kernel beyond it); burst of CPU time it may use at once
ANSWER_TEXTS_PER_S = 5.0   # STATUSTEXTs explaining refusals (PARAM_ERROR/COMMAND_ACK reasons), at most:
ANSWER_TEXTS_BURST = 20.0  # a flood of bad requests must not become a flood of text
SIGNING_KEY_FILE = "signing.key"
CYCLE_BIN_US = 5           # cycle-time histogram: 5 us bins up to 10 ms
CYCLE_BINS = 2000

# Telemetry streams: UDP/TCP rates, and the profile of a bounded (serial) link, which the
# scheduler slows further when even these do not fit (e.g. 9600 baud).
STREAMS_FAST = {
    "HEARTBEAT": StreamSpec(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0, fixed=True),
    "SYS_STATUS": StreamSpec(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 0.5),
    "ATTITUDE": StreamSpec(mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.1),
    "ARC_INERTIA": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_INERTIA, 0.1),
    "ARC_MASS": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MASS, 0.1),
    "ARC_RATE_LOOP": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, 0.04),
    "ARC_MONITOR": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MONITOR, 0.5),
    "NAMED_VALUE_FLOAT": StreamSpec(mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 0.5, frames=4),
}
STREAMS_SERIAL = {
    "HEARTBEAT": StreamSpec(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0, fixed=True),
    "SYS_STATUS": StreamSpec(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    "ATTITUDE": StreamSpec(mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.2),
    "ARC_INERTIA": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_INERTIA, 0.25),
    "ARC_MASS": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MASS, 0.5),
    "ARC_RATE_LOOP": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, 0.1),
    "ARC_MONITOR": StreamSpec(mavlink.MAVLINK_MSG_ID_ARC_MONITOR, 1.0),
    "NAMED_VALUE_FLOAT": StreamSpec(mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1.0, frames=4),
}
# Messages MAV_CMD_REQUEST_MESSAGE can ask for, besides the streams.
_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)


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


class OnboardNode:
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
        self.notices.extend(core.outbox)  # sent at start and again to each GCS that appears
        core.outbox.clear()

        self.commands = CommandServer(system_id=config.system_id, component_id=1)
        for command, handler in core.command_handlers().items():
            self.commands.register(command, handler)
        self.commands.register(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, self._cmd_set_message_interval)
        self.commands.register(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, self._cmd_get_message_interval, idempotent=True)
        self.commands.register(mavlink.MAV_CMD_REQUEST_MESSAGE, self._cmd_request_message, idempotent=True)
        self.commands.register(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._cmd_capabilities,
                               idempotent=True)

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
        self._next_progress_t = 0.0
        self._deferred: list = []     # messages a command handler wants sent after its ACK
        self._statustext_id = 0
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
        state = {"params": dict(self.param_server.values), **self.core.snapshot()}
        if self.gcs is not None and self.gcs.key is not None:
            state["signing_timestamp"] = self.gcs.signing_timestamp
        self.saver.submit(state)

    # ================================================================= GCS output
    def statustext(self, severity: int, text: str) -> None:
        """Log ``text`` and send it as STATUSTEXT (in 50-character chunks sharing an id when longer)."""
        self.log(f"arc-onboard: {text}")
        if self.gcs is None or not self.gcs.up:
            return
        raw = text.encode("utf-8", "replace")
        if len(raw) <= 50:
            self._gcs_send(mavlink.MAVLink_statustext_message(severity, raw), force=True)
            return
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
        for seq, chunk in enumerate(chunks):
            self._gcs_send(mavlink.MAVLink_statustext_message(severity, chunk, self._statustext_id, seq), force=True)

    def _gcs_send(self, msg, *, force: bool = False, now: float | None = None) -> bool:
        """Send to the GCS within the link's byte budget (``force``: an answer, may borrow)."""
        gcs = self.gcs
        if gcs is None or not gcs.up:
            return False
        telemetry = self.telemetry
        if telemetry is not None and telemetry.service_bucket is not None:
            now = time.monotonic() if now is None else now
            size = frame_bytes(msg.id, gcs.key is not None) if msg.id in mavlink.mavlink_map else 64
            if not telemetry.admit_service(size, now, force=force):
                gcs.frames_dropped += 1
                return False
        return gcs.send(msg, time.monotonic() if now is None else now) > 0

    def _send_stream(self, name: str, now: float) -> None:
        core = self.core
        msgs = core.telemetry_messages(name, self.mav, core.t)
        if name == "ARC_MONITOR":
            for msg in msgs:
                msg.flags |= ((mavlink.ARC_MONITOR_FLAG_GCS_LOST if self.gcs_monitor.lost else 0)
                              | (mavlink.ARC_MONITOR_FLAG_VEHICLE_LINK_LOST if self.vehicle_fs.active else 0))
                msg.cycle_us_p99 = self.cycle_percentile(0.99, reset=True)
                msg.signing_rejected = self.signing_rejected
        for msg in msgs:
            self.gcs.send(msg, now)

    @property
    def signing_rejected(self) -> int:
        """Frames the GCS link dropped for a missing, bad or replayed signature, plus refused SETUP_SIGNINGs."""
        return (self.gcs.signing_rejected if self.gcs is not None else 0) + self.setup_signing_refused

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
                self.statustext(*core.outbox.pop(0))
        t = core.t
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

    # ================================================================= GCS input
    def open_gcs(self) -> None:
        if not self.config.gcs:
            return
        policy = self._accept_unsigned
        self.gcs = GcsLink(self.config.gcs, self.config.system_id, key=self._initial_key, accept_unsigned=policy,
                           tlog=self.config.tlog, secure=self.config.gcs_secure, log=self.log)
        self.gcs.signing_floor = self._signing_floor
        self.gcs.open()
        profile = STREAMS_SERIAL if self.gcs.kind == "serial" else STREAMS_FAST
        self.telemetry = TelemetryScheduler(profile, self.gcs.capacity, signed=self._initial_key is not None)
        if self.gcs.capacity:
            self.log(f"arc-onboard: GCS link {self.config.gcs}: {self.gcs.capacity:.0f} B/s, telemetry "
                     f"{self.telemetry.bytes_per_second():.0f} B/s (budget {self.telemetry.stream_budget:.0f})")

    def _accept_unsigned(self, msgid: int) -> bool:
        """Signing policy: read-only traffic may come unsigned; SETUP_SIGNING too, on a secure link only."""
        if msgid == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
            return self.gcs is not None and self.gcs.secure
        return msgid not in SENSITIVE_IDS

    def _gcs_cpu_left(self, now: float) -> float:
        """CPU seconds GCS input may still use now (negative: paused that long / share)."""
        tokens = self._gcs_cpu + (now - self._gcs_cpu_t) * GCS_CPU_SHARE
        self._gcs_cpu = tokens if tokens < GCS_CPU_BURST_S else GCS_CPU_BURST_S
        self._gcs_cpu_t = now
        return self._gcs_cpu

    def service_gcs(self, max_messages: int = 100, budget_s: float = 0.002) -> None:
        """Read what the GCS sent (at most ``max_messages`` / ``budget_s``, within the GCS's CPU share),
        answer it, run housekeeping."""
        gcs = self.gcs
        if gcs is None:
            return
        now = time.monotonic()
        if gcs.up and self._gcs_cpu_left(now) > 0.0:
            start = time.perf_counter()
            deadline = start + budget_s
            for _ in range(max_messages):
                msg = gcs.recv(now)
                if msg is None:
                    break
                self._handle_gcs(msg, now)
                if time.perf_counter() >= deadline:
                    break
            self._gcs_cpu -= time.perf_counter() - start
            now = time.monotonic()
        self._housekeeping(now)

    def _housekeeping(self, now: float) -> None:
        """Wall-time duties: GCS watchdog, reopening a lost GCS link, the parameter stream, acks."""
        gcs = self.gcs
        if gcs is None:
            return
        if not gcs.up:
            if gcs.maybe_reopen(now):
                self.statustext(mavlink.MAV_SEVERITY_NOTICE, "ARC: GCS link reopened")
            else:
                return
        event = self.gcs_monitor.update(now)
        if event == "lost":
            self.statustext(mavlink.MAV_SEVERITY_WARNING,
                            f"ARC: GCS heartbeat lost for {self.gcs_monitor.timeout_s:g} s; continuing")
        if now >= self._idle_next:
            # No control cycle for a second (no vehicle, or a silent one): the streams, which run in
            # vehicle time, have stopped; HEARTBEAT and ARC_MONITOR go on in wall time.
            if self.cycles == self._idle_cycles and self.telemetry is not None:
                for name in ("HEARTBEAT", "ARC_MONITOR"):
                    if name in self.telemetry.specs and self.telemetry.admit(name, now):
                        self._send_stream(name, now)
            self._idle_cycles = self.cycles
            self._idle_next = now + 1.0
        self._stream_params(now)
        self._calibration_ack()
        writer = getattr(gcs.conn, "serial_writer", None)
        if writer is not None and writer.pending:
            try:
                writer.flush()
            except OSError as exc:
                gcs.lost(now, str(exc))

    def _stream_params(self, now: float) -> None:
        server = self.param_server
        if not server.streaming:
            return
        telemetry = self.telemetry
        bounded = telemetry is not None and telemetry.service_bucket is not None
        size = frame_bytes(mavlink.MAVLINK_MSG_ID_PARAM_VALUE, self.gcs.key is not None)
        for _ in range(PARAM_BURST_UNBOUNDED if not bounded else 8):
            if bounded and telemetry.service_bucket.available(now) < size:
                return
            for msg in server.poll(1):
                self._gcs_send(msg, now=now)
            if not server.streaming:
                return

    def _answer(self, replies, now: float) -> None:
        """Send the answers to a request; the STATUSTEXT explaining a refusal only within its rate."""
        for out in replies:
            if out.id == mavlink.MAVLINK_MSG_ID_STATUSTEXT and not self._answer_texts.take(1, now):
                self.answer_texts_dropped += 1
                continue
            self._gcs_send(out, force=True, now=now)

    def _handle_gcs(self, msg, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.gcs_bad += 1
            return
        self.gcs_messages += 1
        try:
            if mtype == "HEARTBEAT":
                if msg.get_srcSystem() != self.config.system_id or msg.type == mavlink.MAV_TYPE_GCS:
                    event = self.gcs_monitor.heartbeat(now)
                    if event == "first":
                        for severity, text in self.notices:
                            self.statustext(severity, text)
                    elif event == "regained":
                        self.statustext(mavlink.MAV_SEVERITY_NOTICE, "ARC: GCS heartbeat back")
                return
            target = getattr(msg, "target_system", None)
            if target not in (None, 0, self.config.system_id):
                return
            if mtype.startswith("PARAM_"):
                self._answer(self.param_server.handle(msg), now)
            elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
                self._answer(self.commands.handle(msg), now)
                while self._deferred:
                    self._gcs_send(self._deferred.pop(0), force=True, now=now)
            elif mtype == "SETUP_SIGNING":
                self._setup_signing(msg)
            elif mtype == "FILE_TRANSFER_PROTOCOL":
                reply = ftp.answer(msg, self.config.system_id, 1)
                if reply is not None:
                    self._gcs_send(reply, force=True, now=now)
        except Exception as exc:  # a message we cannot digest must never stop the loop
            self.gcs_errors += 1
            self.log(f"arc-onboard: {mtype} from the GCS not handled: {exc!r}")

    def _setup_signing(self, msg) -> None:
        if msg.target_system not in (0, self.config.system_id):
            return
        if not self.gcs.secure:
            self.setup_signing_refused += 1
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "ARC: SETUP_SIGNING refused: link not secure (use serial/USB)")
            return
        key = bytes(msg.secret_key)
        path = self.store.directory / SIGNING_KEY_FILE if self.store is not None else None
        if not any(key) and msg.initial_timestamp == 0:
            self.gcs.set_key(None)
            if path is not None and path.exists():
                os.unlink(path)
            self.statustext(mavlink.MAV_SEVERITY_NOTICE, "ARC: signing disabled")
            return
        if len(key) != KEY_LEN:
            return
        self.gcs.set_key(key)
        self.gcs.conn.mav.signing.timestamp = max(self.gcs.conn.mav.signing.timestamp, msg.initial_timestamp)
        if path is not None:
            write_key_file(path, key)
        self.statustext(mavlink.MAV_SEVERITY_NOTICE, "ARC: signing key set")

    # ================================================================= commands of the node
    def _cmd_set_message_interval(self, params, msg):
        if self.telemetry is None:
            return mavlink.MAV_RESULT_DENIED, None, "no telemetry link"
        msgid, interval = params[0], params[1]
        if not (math.isfinite(msgid) and math.isfinite(interval)):
            return mavlink.MAV_RESULT_DENIED, None, "SET_MESSAGE_INTERVAL: parameters must be finite"
        ok, reason = self.telemetry.set_interval(int(msgid) if msgid.is_integer() else msgid, interval)
        if ok:
            return mavlink.MAV_RESULT_ACCEPTED, None, ""
        return mavlink.MAV_RESULT_DENIED, None, reason

    def _cmd_get_message_interval(self, params, msg):
        if self.telemetry is None or not math.isfinite(params[0]):
            return mavlink.MAV_RESULT_DENIED, None, ""
        interval = self.telemetry.interval_us(params[0])
        if interval is None:
            return mavlink.MAV_RESULT_DENIED, None, f"ARC: message {params[0]:g} is not a stream"
        self._deferred.append(mavlink.MAVLink_message_interval_message(int(params[0]), interval))
        return mavlink.MAV_RESULT_ACCEPTED, None, ""

    def _cmd_request_message(self, params, msg):
        msgid = params[0]
        if not math.isfinite(msgid):
            return mavlink.MAV_RESULT_DENIED, None, "REQUEST_MESSAGE: message id must be finite"
        if msgid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._deferred.append(self._autopilot_version())
            return mavlink.MAV_RESULT_ACCEPTED, None, ""
        name = self.telemetry.by_msgid.get(msgid) if self.telemetry is not None else None
        if name is None:
            return mavlink.MAV_RESULT_DENIED, None, f"ARC: cannot send message {msgid:g} on request"
        self._deferred.extend(self.core.telemetry_messages(name, self.mav, self.core.t))
        return mavlink.MAV_RESULT_ACCEPTED, None, ""

    def _cmd_capabilities(self, params, msg):
        if params[0] >= 0.5:
            self._deferred.append(self._autopilot_version())
        return mavlink.MAV_RESULT_ACCEPTED, None, ""

    def _autopilot_version(self):
        return mavlink.MAVLink_autopilot_version_message(_CAPABILITIES, 0x00010000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                         0, 0, self.config.system_id, [0] * 18)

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
            self._gcs_send(out, force=True)
        if done:
            core.calibration_requester = None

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
                    if msgid == MSG_HIL_SENSOR:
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
                    elif msgid == MSG_HIL_STATE_QUATERNION:  # 250 Hz: the lean decoders, not pymavlink's
                        core.on_state(hil_codec.decode_hil_state_quaternion(payload))
                    elif msgid == MSG_ESC_STATUS:
                        core.on_esc(hil_codec.decode_esc_status(payload))
                    elif msgid == MSG_BATTERY_STATUS:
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
