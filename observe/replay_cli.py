"""arc-replay: a flight log played back as the MAVLink stream of the autopilot that flew it.

    arc-replay LOG --as px4|ardupilot --to CONNECTION [--speed X] [--system N] [--exit-at-end]

LOG is a PX4 ULog, an ArduPilot DataFlash log or a tlog (read with arc-identify's readers).
Until someone asks for a stream (MAV_CMD_SET_MESSAGE_INTERVAL) the replay sends only its
HEARTBEAT with SYSTEM_TIME and answers the parameter protocol; the log starts playing 0.5 s after
the first request, so that the requests that follow it are in force from the log's first sample. --speed
scales the log's clock (2: twice real time; it must be > 0: UDP has no back-pressure, so "as
fast as possible" would only lose frames). After the log's end the replay keeps its HEARTBEAT and
parameters (so a ground station can still set and read back) until stopped, or exits with
--exit-at-end. Exit codes: 0 done, 2 bad arguments or an unreadable log.
"""

from __future__ import annotations

import argparse
import select
import sys
import time

PROG = "arc-replay"
START_DELAY_S = 0.5


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("log", help="flight log: .ulg, .bin or .tlog")
    ap.add_argument("--as", dest="persona", required=True, choices=("px4", "ardupilot"), help="the autopilot to be")
    ap.add_argument("--to", required=True, metavar="CONNECTION",
                    help="where to send: udpout:HOST:PORT (an observer's udpin), udpin:HOST:PORT, tcpin:, DEVICE:BAUD")
    ap.add_argument("--speed", type=float, default=1.0, help="log seconds per wall second (> 0; default 1)")
    ap.add_argument("--system", type=int, default=1, help="the autopilot's MAVLink system id (default 1)")
    ap.add_argument("--exit-at-end", action="store_true", help="exit when the log has played")
    return ap


def _fd(conn):
    return conn.port.fileno() if hasattr(conn, "port") and hasattr(conn.port, "fileno") else conn.fd


def _send_together(conn, messages) -> None:
    """One sample's messages in one write (one UDP datagram), as PX4 packs its network link."""
    if not messages:
        return
    mav = conn.mav
    frames = []
    for m in messages:
        frames.append(m.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    conn.write(b"".join(frames))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if not args.speed > 0.0:
        print(f"{PROG}: --speed must be > 0, got {args.speed!r}", file=sys.stderr)
        return 2
    from identify.logs import LogError, read_log
    from observe.arming import logged_arming
    from observe.replay import Replay
    from protocol.dialect import mavlink
    from protocol.links import LinkError, open_link

    try:
        samples = read_log(args.log)
    except LogError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    try:
        replay = Replay(samples, args.persona, system_id=args.system, armed=logged_arming(args.log, samples))
        conn = open_link(args.to, args.system, 1, input=False)
    except (ValueError, LinkError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    mav = conn.mav
    print(f"{PROG}: {args.log} as {args.persona}: {replay.n} samples at {replay.rate_hz:.4g} Hz, "
          f"{len(replay.params.table)} parameters"
          + (f" (defaults for {', '.join(replay.defaulted)})" if replay.defaulted else "") + f", to {args.to}",
          flush=True)
    print(f"{PROG}: armed from {replay.armed_source}, landed state from "
          + ("the log's land detector" if samples.airborne_source == "land_detector" else
             "the thrust command (the log has no land detector)") + ": " + replay.state_changes(), flush=True)
    fd = _fd(conn)
    start = None                 # wall time of the log's first sample
    index = 0
    next_heartbeat = 0.0
    ended = False
    try:
        while True:
            now = time.monotonic()
            if now >= next_heartbeat:
                mav.send(replay.heartbeat(index))
                mav.send(replay.system_time(index))
                if start is None or ended:           # not playing: the land state goes on at 1 Hz
                    _send_together(conn, replay.state_messages(index))
                next_heartbeat = now + 1.0
            if start is not None and not ended:
                due = int((now - start) * args.speed * replay.rate_hz) + 1
                while index < min(due, replay.n):
                    _send_together(conn, replay.messages(index))
                    index += 1
                if index >= replay.n:
                    ended = True
                    print(f"{PROG}: the log has played ({replay.n} samples in {now - start:.1f} s)", flush=True)
                    if args.exit_at_end:
                        return 0
            while True:                       # everything that has arrived
                try:
                    msg = conn.recv_msg()
                except (ConnectionError, OSError):
                    msg = None
                if msg is None:
                    break
                kind = msg.get_type()
                if kind == "COMMAND_LONG" and msg.target_system in (0, args.system):
                    if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                        result = replay.set_interval(int(msg.param1), msg.param2)
                        mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
                        word = {0: "accepted", 2: "denied", 3: "unsupported"}.get(result, str(result))
                        why = "" if result == 0 else f": {replay.why_not(int(msg.param1))}"
                        print(f"{PROG}: interval of message {int(msg.param1)} {msg.param2:.0f} us {word}{why}",
                              flush=True)
                        if start is None and not ended:
                            start = time.monotonic() + START_DELAY_S
                    else:
                        mav.command_ack_send(msg.command, mavlink.MAV_RESULT_UNSUPPORTED, 0, 0,
                                             msg.get_srcSystem(), msg.get_srcComponent())
                elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                    for out in replay.params.handle(msg):
                        mav.send(out)
                    if kind == "PARAM_SET":
                        print(f"{PROG}: PARAM_SET {msg.param_id} = {msg.param_value:g}", flush=True)
            for out in replay.params.poll(20):
                mav.send(out)
            # sleep to the next sample (or the next poll of the link)
            if start is not None and not ended:
                wait = start + (index / replay.rate_hz) / args.speed - time.monotonic()
            else:
                wait = 0.02
            if replay.params.streaming:
                wait = min(wait, 0.002)
            if wait > 0.0:
                select.select([fd], [], [], min(wait, 0.05))
    except KeyboardInterrupt:
        return 0
    finally:
        conn.close()


if __name__ == "__main__":
    sys.exit(main())
