"""arc-onboard --observe: ARC beside a stock PX4 or ArduPilot autopilot, listening only.

    arc-onboard --observe px4|ardupilot --vehicle-link CONNECTION --gcs CONNECTION
                [--airframe FILE] [--rate HZ] [--window S] [--result FILE]

The process: it reads the autopilot's parameters, asks for the streams of observe.streams with
MAV_CMD_SET_MESSAGE_INTERVAL, keeps the messages in ring buffers (observe.samples) and runs
arc-identify's pipeline on them in a worker process (every 2 s, or 8 times as long as the last run
took, whichever is longer), then designs the autopilot's rate gains (identify.gains) and checks
the current and the suggested ones on the identified model. To the ground station: its own
HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, component 191), ARC_AUTOPILOT_AXIS and
ARC_AUTOPILOT_GAIN once a second, ARC_MASS with the hover thrust (``thrust``: normalised 0..1,
the autopilot's own unit; ``mass`` NaN), STATUSTEXT for what it got, was refused and lost.
A reboot of the autopilot (observe.reboot: its boot clock went back) starts everything afresh:
buffers, estimates, parameters and stream requests, with a STATUSTEXT saying so; until the new
boot is identified ARC_AUTOPILOT_AXIS carries NaN, no flags and "autopilot rebooted: learning
afresh", so that nothing of the boot before is offered.

Routing (docs/observe.md): everything the autopilot sends that a ground station needs for its
parameters (HEARTBEAT, PARAM_VALUE, PARAM_ERROR, STATUSTEXT) goes on to the GCS link, and its
EXTENDED_SYS_STATE (is it landed?) on a change and once a second; from the
GCS only the parameter protocol addressed to the autopilot (PARAM_REQUEST_LIST/READ, PARAM_SET)
goes on to the autopilot, byte for byte under the GCS's own ids. The observer itself sends the
autopilot nothing but COMMAND_LONG SET_MESSAGE_INTERVAL and parameter reads (PARAM_REQUEST_LIST/READ).
"""

from __future__ import annotations

import argparse
import json
import math
import select
import signal
import sys
import time

PROG = "arc-onboard --observe"
COMPONENT = 191                   # MAV_COMP_ID_ONBOARD_COMPUTER
LINK_TIMEOUT_S = 2.0
REQUEST_TIMEOUT_S = 1.0
REQUEST_TRIES = 3
PARAM_LIST_TIMEOUT_S = 5.0
MIN_REFRESH_S = 2.0
REFRESH_DUTY = 8.0                # wait at least this many times the last identification's duration
_FORWARD_UP = ("HEARTBEAT", "PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT")
_FORWARD_DOWN = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")
_EXTENDED_SYS_STATE_ID = 245
LAND_STATE_PERIOD_S = 1.0         # EXTENDED_SYS_STATE to the GCS at least this often while it comes, and on a change


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-onboard", description="ARC beside a stock autopilot: observe, "
                                 "identify, suggest its rate gains; never commands it")
    ap.add_argument("--observe", required=True, choices=("px4", "ardupilot"), help="the autopilot's firmware")
    ap.add_argument("--vehicle-link", required=True, metavar="CONNECTION",
                    help="the autopilot: udpin:HOST:PORT (it sends to us), udpout:, tcp:, DEVICE:921600")
    ap.add_argument("--gcs", required=True, metavar="CONNECTION", help="the ground station: udpout:HOST:PORT, udpin:, ...")
    ap.add_argument("--airframe", default=None, metavar="FILE",
                    help="vehicle or airframe TOML: the rotor geometry that turns motor outputs into the torque "
                         "command (PX4's CA_ROTOR* parameters otherwise; needed for ArduPilot)")
    ap.add_argument("--rate", type=float, default=250.0, metavar="HZ", help="rate asked for the fast streams (250)")
    ap.add_argument("--window", type=float, default=600.0, metavar="S", help="seconds of stream kept (600)")
    ap.add_argument("--result", default=None, metavar="FILE", help="write the latest identification here as JSON")
    ap.add_argument("--system", type=int, default=None, help="own system id (default: the autopilot's)")
    return ap


def _fd(conn):
    port = getattr(conn, "port", None)
    return port.fileno() if port is not None and hasattr(port, "fileno") else conn.fd


RECEIVE_BUFFER_BYTES = 4 << 20   # about 40 s of a 250 Hz stream: a busy machine's pauses lose nothing


def _deep_receive_buffer(conn) -> None:
    """A UDP link's socket buffer as deep as the system allows (Linux caps it at rmem_max)."""
    import socket
    port = getattr(conn, "port", None)
    if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:
        try:
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError:
            pass


def _param_error(code: int) -> str:
    from protocol.params import ParamErrorCode
    try:
        return ParamErrorCode(code).name
    except ValueError:
        return f"error {code}"


def _nan(x):
    return float("nan") if x is None else float(x)


class Observer:
    """The observer's state; ``run`` is its loop (see the module docstring)."""

    def __init__(self, args, airframe=None, motor_gain: float = 1.0) -> None:
        from observe.samples import StreamBuffers
        from observe.streams import plan, rate_parameters, wanted_parameters
        from protocol.dialect import mavlink
        from protocol.links import open_link

        self.m = mavlink
        self.args = args
        self.autopilot = args.observe
        self.airframe, self.motor_gain = airframe, motor_gain
        self.system = args.system or 1
        self.vehicle = open_link(args.vehicle_link, self.system, COMPONENT, input=True)
        self.gcs = open_link(args.gcs, self.system, COMPONENT, input=False)
        _deep_receive_buffer(self.vehicle)
        from protocol.hil_codec import FrameReader
        self.reader = FrameReader()
        self.datagrams = self.vehicle.endpoint.kind in ("udpin", "udpout")
        self.plan = plan(self.autopilot, args.rate)
        self.buffers = StreamBuffers(args.window, args.rate)
        self.gain_names = rate_parameters(self.autopilot)
        self.wanted = [n for n, _ in self.gain_names] + wanted_parameters(self.autopilot)
        self.target = None                   # (system, component) of the autopilot
        self.params = None                   # ParamClient once the autopilot is known
        self.param_phase = "none"            # none -> list -> reads -> done
        self.param_deadline = 0.0
        self.read_tries: dict[str, int] = {}
        self.read_at: dict[str, float] = {}
        self.refused_params: dict[str, str] = {}
        self.pending = None                  # (need index, message, sent at, tries)
        self.streams_told = False
        self.last_seen = None
        self.lost = False
        self.bad_frames = 0
        self.result = None                   # the latest identification (dict), or None
        self.missing_reason = ""
        self.pool = None                     # the identification's worker process
        self.job = None
        self.job_started, self.job_final = 0.0, False
        self.next_refresh = 0.0
        self.last_duration = 0.0
        self.text_id = 0                     # STATUSTEXT id of a text sent in chunks
        self.next_telemetry = 0.0
        self.stop = False
        self.refreshes = 0
        self.land_state = None               # the autopilot's last landed_state forwarded, and when
        self.land_state_sent = -math.inf
        self.reboots = 0
        self.stale_job = False               # the running identification is of a boot before a reboot

    # ------------------------------------------------------------------ sending
    def statustext(self, text: str, severity: int | None = None) -> None:
        """STATUSTEXT to the GCS (chunked at 50 characters), and the same line on stdout."""
        sev = self.m.MAV_SEVERITY_INFO if severity is None else severity
        print(f"arc-observe: {text}", flush=True)
        data = text.encode("utf-8", "replace")
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)] or [b""]
        if len(chunks) > 1 and len(chunks[-1]) == 50:
            chunks.append(b"")               # a chunk shorter than 50 ends the text
        self.text_id = self.text_id % 0xFFFF + 1
        ident = self.text_id if len(chunks) > 1 else 0
        for seq, chunk in enumerate(chunks):
            self.gcs.mav.statustext_send(sev, chunk, ident, seq)

    def to_vehicle(self, msg) -> None:
        self.vehicle.mav.send(msg)

    # ------------------------------------------------------------------ receiving
    def on_vehicle_bytes(self, data: bytes, now: float) -> None:
        """Every frame of ``data``: the hot stream messages as views, the rest as pymavlink messages."""
        from observe.wire import view
        from protocol.hil_codec import parse_slow

        reader = self.reader
        reader.feed(data)
        for frame in reader.frames():
            src = (frame.sysid, frame.compid)
            hot = view(frame.msgid, frame.payload)
            if hot is not None:
                if src == self.target:
                    self.last_seen = now
                    if not self.buffers.add(hot, now) and self.buffers.reboot is not None:
                        self.on_reboot(self.buffers.reboot, now)
                        self.buffers.add(hot, now)
                    if frame.msgid == _EXTENDED_SYS_STATE_ID:
                        self.forward_land_state(hot.landed_state, frame.raw, now)
                continue
            try:
                msg = parse_slow(frame.msgid, frame.payload, frame.sysid, frame.compid, frame.seq)
            except Exception:         # a frame the dialect cannot decode: counted, skipped
                self.bad_frames += 1
                continue
            self.on_vehicle(msg, src, frame.raw, now)
        if self.datagrams:
            reader.discard()          # a UDP datagram holds whole frames: a rest is damage
        self.bad_frames = reader.crc_errors

    def on_vehicle(self, msg, src, raw: bytes, now: float) -> None:
        kind = msg.get_type()
        if self.target is None:
            if kind != "HEARTBEAT" or msg.type in (self.m.MAV_TYPE_GCS, self.m.MAV_TYPE_ONBOARD_CONTROLLER) \
                    or msg.autopilot == self.m.MAV_AUTOPILOT_INVALID:
                return
            self.found_autopilot(msg, src, now)
        if src != self.target:
            return
        self.last_seen = now
        if self.lost:
            self.lost = False
            self.statustext("autopilot link back: asking for the streams again", self.m.MAV_SEVERITY_NOTICE)
            self.plan = type(self.plan)(self.plan.autopilot, self.plan.rate_hz, self.plan.needs)
            self.pending, self.streams_told = None, False
            self.next_refresh = 0.0
        if not self.buffers.add(msg, now) and self.buffers.reboot is not None:
            self.on_reboot(self.buffers.reboot, now)
            self.buffers.add(msg, now)
        if kind == "COMMAND_ACK" and msg.command == self.m.MAV_CMD_SET_MESSAGE_INTERVAL and self.pending:
            i, name, _, _ = self.pending
            words = {self.m.MAV_RESULT_ACCEPTED: "accepted", self.m.MAV_RESULT_DENIED: "denied",
                     self.m.MAV_RESULT_UNSUPPORTED: "unsupported", self.m.MAV_RESULT_FAILED: "failed"}
            self.plan.answer(i, name, words.get(msg.result, f"result {msg.result}"))
            self.pending = None
            return
        if kind in ("PARAM_VALUE", "PARAM_ERROR") and self.params is not None:
            self.params.handle(msg)
            if kind == "PARAM_ERROR" and msg.param_id in self.read_tries:
                self.refused_params[msg.param_id] = "refused: " + _param_error(msg.error)
        if kind in _FORWARD_UP:
            self.gcs.write(raw)

    def on_reboot(self, reboot, now: float) -> None:
        """The autopilot rebooted (observe.reboot): what was learnt of the boot before is dropped, its
        parameters read and its streams asked for again (a reboot forgets the intervals set)."""
        from observe.samples import StreamBuffers
        from protocol.param_client import ParamClient

        self.statustext(f"autopilot rebooted ({reboot.words}): estimates started fresh; reading its "
                        "parameters and asking for the streams again", self.m.MAV_SEVERITY_NOTICE)
        self.reboots += 1
        self.buffers = StreamBuffers(self.args.window, self.args.rate)
        self.result, self.missing_reason = None, ""
        self.stale_job = self.job is not None       # its result is of the boot before: dropped
        self.lost = False
        self.plan = type(self.plan)(self.plan.autopilot, self.plan.rate_hz, self.plan.needs)
        self.pending, self.streams_told = None, False
        self.read_tries, self.read_at, self.refused_params = {}, {}, {}
        self.params = ParamClient(self.to_vehicle, self.target[0], self.target[1])
        self.params.request_list()
        self.param_phase, self.param_deadline = "list", now + PARAM_LIST_TIMEOUT_S
        self.land_state, self.land_state_sent = None, -math.inf
        self.next_refresh = 0.0
        self.next_telemetry = 0.0                    # the ground station hears of it now

    def forward_land_state(self, landed_state: int, raw: bytes, now: float) -> None:
        """The autopilot's EXTENDED_SYS_STATE on to the GCS (it says whether the gains may be applied):
        on a change and once a second, not at the stream's rate."""
        if landed_state != self.land_state or now - self.land_state_sent >= LAND_STATE_PERIOD_S:
            self.land_state, self.land_state_sent = landed_state, now
            self.gcs.write(raw)

    def found_autopilot(self, msg, src, now: float) -> None:
        from protocol.param_client import ParamClient

        self.target = src
        if self.args.system is None:
            self.system = src[0]
            for link in (self.vehicle, self.gcs):
                link.mav.srcSystem = src[0]
        firmware = {self.m.MAV_AUTOPILOT_PX4: "px4", self.m.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}.get(
            msg.autopilot, f"MAV_AUTOPILOT {msg.autopilot}")
        self.statustext(f"autopilot {firmware} at {src[0]}/{src[1]}", self.m.MAV_SEVERITY_NOTICE)
        if firmware != self.autopilot:
            self.statustext(f"--observe {self.autopilot} but the autopilot says {firmware}: its parameter "
                            "names will not match", self.m.MAV_SEVERITY_WARNING)
        self.params = ParamClient(self.to_vehicle, src[0], src[1])
        self.params.request_list()
        self.param_phase, self.param_deadline = "list", now + PARAM_LIST_TIMEOUT_S

    def on_gcs(self, msg) -> None:
        kind = msg.get_type()
        if kind in _FORWARD_DOWN and self.target is not None and msg.target_system == self.target[0] \
                and msg.target_component in (0, self.target[1]):
            self.vehicle.write(msg.get_msgbuf())

    # ------------------------------------------------------------------ periodic work
    def tick(self, now: float) -> None:
        if self.target is None:
            return
        if self.last_seen is not None and not self.lost and now - self.last_seen > LINK_TIMEOUT_S:
            self.lost = True
            self.statustext(f"autopilot link lost: nothing for {LINK_TIMEOUT_S:g} s; estimates kept",
                            self.m.MAV_SEVERITY_WARNING)
            self.buffers.clock.link_lost()   # a reboot meanwhile is told by how little its clock advanced
            self.next_refresh = 0.0          # a last identification on everything received
        if self.lost:
            self.maybe_refresh(now, final=True)
            return
        self.params_tick(now)
        if self.param_phase in ("reads", "done"):
            self.streams_tick(now)
        self.maybe_refresh(now)

    def params_tick(self, now: float) -> None:
        p = self.params
        if self.param_phase == "list" and (p.complete or now > self.param_deadline):
            if not p.complete:
                self.statustext(f"parameter list incomplete after {PARAM_LIST_TIMEOUT_S:g} s: "
                                f"{len(p.values)} of {p.count or '?'}; reading the ones needed")
            self.param_phase = "reads"
        if self.param_phase == "reads":
            missing = [n for n in self.wanted if n not in p.values and n not in self.refused_params]
            waiting = False
            for name in missing:
                tries, last = self.read_tries.get(name, 0), self.read_at.get(name, -1e9)
                if now - last < REQUEST_TIMEOUT_S:
                    waiting = True
                    continue
                if tries >= REQUEST_TRIES:
                    self.refused_params[name] = "no answer"
                    continue
                self.read_tries[name] = tries + 1
                self.read_at[name] = now
                p.request_read(name)
                waiting = True
            if not waiting:
                self.param_phase = "done"
                if self.refused_params:
                    self.statustext("parameters not read from the autopilot: " + ", ".join(
                        f"{n} ({why})" for n, why in sorted(self.refused_params.items()))
                        + "; their defaults are assumed, gain rows show NaN", self.m.MAV_SEVERITY_WARNING)
                else:
                    self.statustext(f"read {len(self.wanted)} rate-controller and output-mapping parameters")

    def streams_tick(self, now: float) -> None:
        if self.pending is not None:
            i, name, sent, tries = self.pending
            if now - sent < REQUEST_TIMEOUT_S:
                return
            if tries >= REQUEST_TRIES:
                self.plan.answer(i, name, "no answer")
                self.pending = None
            else:
                self.request_stream(i, name, now, tries + 1)
                return
        nxt = self.plan.next_request()
        if nxt is not None:
            self.request_stream(nxt[0], nxt[1], now, 1)
        elif not self.streams_told:
            self.streams_told = True
            for line in self.plan.summary():
                refused = "none" in line.split(":")[1] if ":" in line else False
                self.statustext("stream " + line, self.m.MAV_SEVERITY_WARNING if refused else None)

    def request_stream(self, i: int, name: str, now: float, tries: int) -> None:
        from observe.streams import MSG_ID

        need = self.plan.needs[i]
        interval = self.plan.interval_us(need, self.params.values if self.params else {})
        self.vehicle.mav.command_long_send(self.target[0], self.target[1], self.m.MAV_CMD_SET_MESSAGE_INTERVAL,
                                           tries - 1, MSG_ID[name], interval, 0, 0, 0, 0, 0)
        self.pending = (i, name, now, tries)

    # ------------------------------------------------------------------ identification
    def maybe_refresh(self, now: float, final: bool = False) -> None:
        """Start an identification in the worker process, or collect the one that has finished."""
        if self.job is not None:
            if not self.job.done():
                return
            if self.stale_job:
                self.stale_job = False
                self.next_refresh = 0.0
            else:
                self.collect(self.job, final=self.job_final)
            self.job = None
            return
        if now < self.next_refresh or not self.buffers.kinds_seen:
            return
        from observe.suggest import identify_and_suggest

        if self.pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            self.pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
        params = dict(self.params.values) if self.params else {}
        self.job_started, self.job_final = time.monotonic(), final
        self.job = self.pool.submit(identify_and_suggest, self.buffers.snapshot(), params, self.autopilot,
                                    self.airframe, self.motor_gain)
        self.next_refresh = math.inf

    def collect(self, job, final: bool) -> None:
        try:
            out = job.result()
        except Exception as exc:         # MissingData and anything else: said once per reason, never raised
            reason = str(exc) or type(exc).__name__
            if reason != self.missing_reason:
                self.missing_reason = reason
                self.statustext(f"cannot identify yet: {reason}", self.m.MAV_SEVERITY_WARNING)
        else:
            self.result = out
            self.missing_reason = ""
            self.refreshes += 1
            self.report(out, final)
        self.last_duration = time.monotonic() - self.job_started
        if final:
            self.next_refresh = math.inf     # until the link is back
        elif self.lost:
            self.next_refresh = 0.0          # the final one, on everything received
        else:
            self.next_refresh = time.monotonic() + max(MIN_REFRESH_S, REFRESH_DUTY * self.last_duration)

    def report(self, out: dict, final: bool) -> None:
        r = out["result"]
        words = []
        for name, a in r["axes"].items():
            words.append(f"{name} {a['effectiveness']:.4g}" if a["identified"] else f"{name} -")
        h = r["hover_thrust"]
        words.append(f"hover {h['value']:.3f}" if h["identified"] else "hover -")
        print(f"arc-observe: estimates ({out['samples']} samples{', final' if final else ''}): "
              + ", ".join(words), flush=True)
        if self.args.result:
            import os
            tmp = self.args.result + ".tmp"
            with open(tmp, "w") as f:
                json.dump({**out, "final": final, "refreshes": self.refreshes,
                           "received": dict(self.buffers.kinds_seen)}, f, default=str)
            os.replace(tmp, self.args.result)

    # ------------------------------------------------------------------ telemetry
    def telemetry(self, now: float) -> None:
        m = self.m
        self.gcs.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0,
                                    m.MAV_STATE_ACTIVE if not self.lost else m.MAV_STATE_CRITICAL)
        if self.target is None:
            return
        boot_ms = int(now * 1000) & 0xFFFFFFFF
        res = self.result
        values = self.params.values if self.params else {}
        autopilot_id = m.MAV_AUTOPILOT_PX4 if self.autopilot == "px4" else m.MAV_AUTOPILOT_ARDUPILOTMEGA
        suggested = res["suggestion"]["params"] if res else {}
        for idx, (name, axis) in enumerate(self.gain_names):
            self.gcs.mav.arc_autopilot_gain_send(boot_ms, self.target[0], self.target[1], name.encode(),
                                                 _nan(values.get(name)), _nan(suggested.get(name)), axis, idx,
                                                 len(self.gain_names), autopilot_id)
        if res is None:
            if self.reboots:                 # the ground station's rows of the boot before are void
                for axis in range(3):
                    self.gcs.mav.arc_autopilot_axis_send(boot_ms, axis, 0, *[math.nan] * 10,
                                                         b"autopilot rebooted: learning afresh")
            return
        for axis in res["axes_out"]:
            self.gcs.mav.arc_autopilot_axis_send(boot_ms, axis["axis"], axis["flags"], *[_nan(axis[k]) for k in (
                "effectiveness", "time_constant", "damping", "r2_holdout", "current_rise_time", "current_overshoot",
                "current_phase_margin", "suggested_rise_time", "suggested_overshoot", "suggested_phase_margin")],
                axis["reason"].encode()[:50])
        h = res["result"]["hover_thrust"]
        if h["value"] is not None:
            ci = h["ci"] or [None, None]
            var = ((ci[1] - ci[0]) / 3.92) ** 2 if None not in ci else float("nan")
            flags = 0 if h["identified"] else m.ARC_MASS_FLAG_IMPLAUSIBLE
            self.gcs.mav.arc_mass_send(boot_ms, float("nan"), var, float("nan"), h["value"], m.ARC_MASS_MODE_HOVER,
                                       flags)

    # ------------------------------------------------------------------ loop
    def run(self) -> int:
        fds = [_fd(self.vehicle), _fd(self.gcs)]
        self.statustext(f"observing a {self.autopilot} autopilot on {self.args.vehicle_link}; "
                        "it is never commanded")
        while not self.stop:
            try:
                select.select(fds, [], [], 0.05)
            except InterruptedError:
                pass
            now = time.monotonic()
            while True:
                try:
                    data = self.vehicle.recv(4096)
                except (ConnectionError, OSError):
                    data = b""
                if not data:
                    break
                self.on_vehicle_bytes(bytes(data), now)
            while True:
                try:
                    msg = self.gcs.recv_msg()
                except (ConnectionError, OSError):
                    msg = None
                if msg is None:
                    break
                self.on_gcs(msg)
            self.tick(now)
            if now >= self.next_telemetry:
                self.next_telemetry = now + 1.0
                self.telemetry(now)
        if self.pool is not None:
            self.pool.shutdown(wait=False, cancel_futures=True)
        print("arc-observe: received " + ", ".join(f"{k} {n}" for k, n in sorted(self.buffers.kinds_seen.items())),
              flush=True)
        return 0


def _load_airframe(path: str):
    import tomllib

    from onboard.airframe import AirframeError, load_airframe
    try:
        airframe = load_airframe(path)
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such airframe file") from None
    except AirframeError as exc:      # names the file already
        raise ValueError(str(exc)) from None
    except (tomllib.TOMLDecodeError, OSError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    motors = doc.get("motors") if isinstance(doc.get("motors"), dict) else {}
    return airframe, float(motors.get("gain", 1.0))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from protocol.links import LinkError

    if not (math.isfinite(args.rate) and args.rate > 0.0):
        print(f"arc-onboard: --rate must be > 0 Hz, got {args.rate!r}", file=sys.stderr)
        return 2
    airframe, gain = None, 1.0
    if args.airframe:
        try:
            airframe, gain = _load_airframe(args.airframe)
        except ValueError as exc:
            print(f"arc-onboard: {exc}", file=sys.stderr)
            return 2
    try:
        observer = Observer(args, airframe, gain)
    except (LinkError, ValueError) as exc:
        print(f"arc-onboard: {exc}", file=sys.stderr)
        return 2

    def stop(_sig, _frame):
        observer.stop = True
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    return observer.run()


if __name__ == "__main__":
    sys.exit(main())
