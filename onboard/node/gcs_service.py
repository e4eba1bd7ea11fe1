"""The GCS side of the onboard process: what it sends to the GCS and how it serves what the GCS sends.

``GcsService`` is the part of ``onboard.node.process.OnboardNode`` that owns the GCS link: opening
it and its telemetry schedule, STATUSTEXT and answers within the link's byte budget, the telemetry
streams, reading and dispatching GCS messages (parameters, commands, signing set-up, FTP) within
the GCS's CPU share, and the wall-time housekeeping (heartbeat watchdog, reopening a lost link,
the parameter stream, calibration progress acks).
"""

from __future__ import annotations

import os
import time

from onboard.node import telemetry
from onboard.node.links import GcsLink
from onboard.node.telemetry import STREAMS_FAST, STREAMS_SERIAL
from protocol import ftp
from protocol.dialect import mavlink
from protocol.signing import KEY_LEN, SENSITIVE_IDS, write_key_file
from protocol.telemetry import TelemetryScheduler, frame_bytes

PARAM_BURST_UNBOUNDED = 2  # PARAM_VALUEs per service turn on UDP/TCP (serial: the byte budget decides)
GCS_CPU_SHARE = 0.15       # of one core, at most, for reading and answering the GCS (a flood is dropped
GCS_CPU_BURST_S = 0.02     # by the kernel beyond it); burst of CPU time it may use at once
SIGNING_KEY_FILE = "signing.key"


class GcsService:
    """Mixin of ``OnboardNode``: the GCS link's output, input and housekeeping."""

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
        msgs = telemetry.messages(core, name, self.mav, core.t)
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
        for out in self.core_commands.calibration_acks(self.commands):
            self._gcs_send(out, force=True)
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
