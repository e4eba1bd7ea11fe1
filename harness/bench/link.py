"""Link benchmarks of the onboard process: real processes, real sockets, pty radios.

    arc-bench-link flood       # worst cycle latency, normal vs a 10,000 frame/s GCS flood
    arc-bench-link cost        # what one GCS datagram of each kind costs the loop (in process)
    arc-bench-link bandwidth   # GCS bytes per second on UDP, TCP and a 57600-baud serial link
    arc-bench-link all         # all three, one JSON object

The processes, the vehicle side, the pty radio and the flood are the rigs of harness.rigs.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import select
import socket
import subprocess
import sys
import tempfile
import time

from harness.rigs import (HUMMINGBIRD, PtyRadio, VehicleDriver, flood, flood_frames, free_port, start_onboard,
                          start_sim, stop)


# ====================================================================== benchmarks
def _percentiles(samples) -> dict:
    s = sorted(samples)
    n = len(s)
    if not n:
        return {}

    def pick(q):
        return s[min(n - 1, int(q * n))] * 1e6

    return {"n": n, "p50_us": pick(0.5), "p99_us": pick(0.99), "p999_us": pick(0.999), "max_us": s[-1] * 1e6}


def _paced_steps(driver: VehicleDriver, steps: int, rate_hz: float) -> list[float]:
    """``steps`` lockstep samples sent no faster than ``rate_hz`` (a real-time vehicle)."""
    period = 1.0 / rate_hz
    out = []
    nxt = time.perf_counter()
    for _ in range(steps):
        left = nxt - time.perf_counter()
        if left > 0:
            time.sleep(left)
        nxt += period
        out.append(driver.step())
    return out


def measure_flood_latency(steps: int = 3000, flood_rate: float = 10000.0, warmup_steps: int = 1000,
                          seed: int = 0, modes=("lockstep", "paced_1khz"), pin: bool = False) -> dict:
    """Cycle latency of the onboard process (HIL_SENSOR sent -> its HIL_ACTUATOR_CONTROLS back), measured
    from the vehicle side of the link, with a quiet GCS port and while another process floods the GCS
    port with ``flood_rate`` datagrams/s (:func:`flood_frames`: valid requests, NaN sets, garbage,
    truncated, bit-flipped, wrong-CRC, unknown-id frames and 60 kB datagrams).

    Two ways of driving the vehicle link: ``lockstep`` (next sample as soon as the answer is in: no
    idle time at all) and ``paced_1khz`` (a real-time vehicle at 1 kHz: the onboard serves the GCS
    between samples). Returns, per mode, ``{"normal": stats, "flood": stats, "ratio_p99",
    "ratio_max"}`` (stats: n, p50/p99/p99.9/max in us), plus ``"flood"`` (datagrams sent, answers
    received, rate) and ``"onboard_alive"``. With ``pin`` (and two CPUs or more) the onboard gets a
    CPU of its own and the vehicle side and the flood share another (less noise on a quiet machine,
    more on a busy one).
    """
    workdir = tempfile.mkdtemp(prefix="arc-flood-")
    driver = VehicleDriver()
    gcs_port = free_port(socket.SOCK_DGRAM)
    onboard = start_onboard(f"tcp:127.0.0.1:{driver.port}", f"udpin:127.0.0.1:{gcs_port}", "--auto",
                            "--state-dir", os.path.join(workdir, "state"), workdir=workdir)
    flooder = None
    result = {}
    flood_stats = {}
    pinned = pin and _pin(onboard.pid, 1)  # the onboard on its own core, the vehicle side and the flood on another
    own_affinity = os.sched_getaffinity(0) if pinned else None
    if pinned:
        os.sched_setaffinity(0, {0})
    try:
        driver.accept()
        for _ in range(warmup_steps):
            driver.step()

        def run(mode):
            if mode == "lockstep":
                return [driver.step() for _ in range(steps)]
            return _paced_steps(driver, steps, 1000.0)

        quiet = {mode: run(mode) for mode in modes}
        flooder = subprocess.Popen([sys.executable, "-m", "harness.bench.link", "_flood", str(gcs_port),
                                    str(flood_rate), "600", str(seed)], stdout=subprocess.PIPE, text=True,
                                   )
        if pinned:
            _pin(flooder.pid, 0)
        time.sleep(0.5)  # the flood is running
        start = time.monotonic()
        flooded = {mode: run(mode) for mode in modes}
        flood_seconds = time.monotonic() - start
        alive = onboard.poll() is None
    finally:
        if flooder is not None:
            flooder.terminate()
            try:
                out, _ = flooder.communicate(timeout=10)
                flood_stats = json.loads(out) if out.strip() else {}
            except (subprocess.TimeoutExpired, ValueError):
                flooder.kill()
        driver.close()
        stop(onboard)
        if own_affinity:
            os.sched_setaffinity(0, own_affinity)
    for mode in modes:
        a, b = _percentiles(quiet[mode]), _percentiles(flooded[mode])
        result[mode] = {"normal": a, "flood": b, "ratio_p99": round(b["p99_us"] / a["p99_us"], 3),
                        "ratio_max": round(b["max_us"] / a["max_us"], 3)}
    result["flood"] = {"rate_per_s": flood_rate, "seconds_measured": round(flood_seconds, 2), **flood_stats}
    result["onboard_alive"] = alive
    result["pinned"] = pinned
    result["workdir"] = workdir
    return result


def _pin(pid: int, cpu: int) -> bool:
    """Pin ``pid`` to one CPU when there are at least two (False when not possible)."""
    try:
        if len(os.sched_getaffinity(0)) < 2 or cpu not in os.sched_getaffinity(0):
            return False
        os.sched_setaffinity(pid, {cpu})
        return True
    except (AttributeError, OSError):
        return False


def measure_gcs_message_cost(repeats: int = 300, seed: int = 0) -> dict:
    """What one GCS datagram costs the onboard loop: read, cut into frames, decode, answer (in process).

    Each of :func:`flood_frames` (and a 60 kB datagram) is sent ``repeats`` times to a node's GCS
    port and served as the loop serves it between samples (one datagram per turn). The worst of
    these bounds what a flood can add to a cycle's latency (p99/max on a busy machine include the
    scheduler's preemptions; p50 is the code's). Returns per-kind p50/mean/p99/max in us.
    """
    from onboard.airframe import load_airframe
    from onboard.node.process import NodeConfig, OnboardNode

    port = free_port(socket.SOCK_DGRAM)
    node = OnboardNode(load_airframe(HUMMINGBIRD), NodeConfig(gcs=f"udpin:127.0.0.1:{port}"), log=lambda text: None)
    node.open_gcs()
    names = ["HEARTBEAT", "PARAM_REQUEST_READ", "PARAM_SET NaN", "PARAM_SET negative", "PARAM_SET unknown",
             "COMMAND_LONG unsupported", "COMMAND_LONG takeoff denied"]
    frames = flood_frames(seed)
    kinds = {name: frames[i] for i, name in enumerate(names)}
    kinds["truncated"] = frames[len(names)]
    kinds["bit-flipped"] = frames[len(names) + 1]
    kinds["wrong CRC"] = frames[len(names) + 2]
    kinds["random bytes"] = frames[-3]
    kinds["unknown id"] = frames[-2]
    kinds["oversized 60 kB"] = bytes(random.Random(seed).randrange(256) for _ in range(60000))
    out = {}
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for name, data in kinds.items():
            costs = []
            for _ in range(repeats):
                tx.sendto(data, ("127.0.0.1", port))
                select.select([node.gcs.fileno()], [], [], 1.0)
                node._answer_texts.tokens = node._answer_texts.burst  # measure the full answer every time
                start = time.perf_counter()
                node.service_gcs(max_messages=1)
                while node.gcs.buffered:
                    node.service_gcs(max_messages=1)
                costs.append(time.perf_counter() - start)
                node._gcs_cpu = 1.0  # the CPU share is not what is measured here
            costs.sort()
            out[name] = {"p50_us": round(costs[len(costs) // 2] * 1e6, 1),
                         "mean_us": round(sum(costs) / len(costs) * 1e6, 1),
                         "p99_us": round(costs[int(0.99 * len(costs))] * 1e6, 1),
                         "max_us": round(costs[-1] * 1e6, 1)}
    finally:
        tx.close()
        node.gcs.close()
    return out


def _count_bytes(sock_or_fd, seconds: float) -> int:
    total = 0
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        ready, _, _ = select.select([sock_or_fd], [], [], left)
        if not ready:
            continue
        if isinstance(sock_or_fd, int):
            try:
                total += len(os.read(sock_or_fd, 65536))
            except OSError:
                break
        else:
            total += len(sock_or_fd.recv(65536))
    return total


def measure_link_bandwidth(seconds: float = 4.0, kinds=("udp", "tcp", "serial"), signed: bool = False) -> dict:
    """GCS bytes per second the onboard sends per link type, flying the simulated hummingbird in real time.

    UDP: the onboard sends to our UDP port; TCP: it connects to our TCP server; serial: a
    :class:`PtyRadio` at 57600 baud. Each link is also timed for a full parameter download
    (PARAM_REQUEST_LIST with gap filling, :class:`protocol.param_client.ParamClient`), started
    half-way through. Returns ``{kind: {"bytes_per_s", "capacity_bytes_per_s", "share",
    "param_fetch_s", "params"}}``.
    """
    from protocol.links import open_link
    from protocol.param_client import ParamClient

    results = {}
    for kind in kinds:
        workdir = tempfile.mkdtemp(prefix=f"arc-bw-{kind}-")
        port = free_port()
        sim = start_sim(port, "--realtime", workdir=workdir)
        radio = listener = gcs = None
        extra = ["--realtime", "--auto"] + (["--signing-passphrase", "bench"] if signed else [])
        key = None
        if signed:
            from protocol.signing import key_from_passphrase
            key = key_from_passphrase("bench")
        try:
            if kind == "udp":
                gcs = open_link("udpin:127.0.0.1:0", 255, 190, signing_key=key)
                gcs_conn = f"udpout:127.0.0.1:{gcs.port.getsockname()[1]}"
                capacity = None
            elif kind == "tcp":
                tport = free_port()
                gcs_conn = f"tcpin:127.0.0.1:{tport}"
                capacity = None
            else:
                radio = PtyRadio(workdir, 57600)
                gcs_conn = f"{radio.a}:57600"
                gcs = open_link(f"{radio.b}:57600", 255, 190, signing_key=key)
                capacity = 5760.0
            onboard = start_onboard(f"tcp:127.0.0.1:{port}", gcs_conn, *extra, workdir=workdir)
            if kind == "tcp":
                deadline = time.monotonic() + 20
                while gcs is None:
                    try:
                        with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints its retries
                            gcs = open_link(f"tcp:127.0.0.1:{tport}", 255, 190, signing_key=key)
                    except Exception:
                        if time.monotonic() > deadline:
                            raise
                        time.sleep(0.1)
            # Wait for the stream, then count every byte for ``seconds`` (telemetry only: no requests).
            gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
            time.sleep(1.0)
            while gcs.recv_msg() is not None:
                pass
            before = gcs.mav.total_bytes_received
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                gcs.recv_match(blocking=True, timeout=0.05)
            stream_bps = (gcs.mav.total_bytes_received - before) / seconds
            client = ParamClient(gcs.mav.send, 1, 1)
            t0 = time.monotonic()
            values = client.fetch_all(gcs, timeout=30)
            fetch_s = time.monotonic() - t0
            results[kind] = {"bytes_per_s": round(stream_bps, 1), "capacity_bytes_per_s": capacity,
                             "share": round(stream_bps / capacity, 3) if capacity else None,
                             "param_fetch_s": round(fetch_s, 3), "params": len(values), "signed": signed}
        finally:
            if gcs is not None:
                gcs.close()
            stop(locals().get("onboard"), sim)
            if radio is not None:
                radio.close()
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="arc-bench-link", description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["flood", "cost", "bandwidth", "all", "_flood"])
    ap.add_argument("rest", nargs="*")
    ap.add_argument("--signed", action="store_true", help="bandwidth with a signed GCS link")
    ap.add_argument("--pin", action="store_true", help="flood: pin the onboard to CPU 1, the rest to CPU 0")
    args = ap.parse_args(argv)
    if args.what == "_flood":  # internal: the flooding process
        if len(args.rest) != 4:
            ap.error("_flood takes PORT RATE SECONDS SEED")
        port, rate, seconds, seed = args.rest
        import signal

        stats = {}
        signal.signal(signal.SIGTERM, lambda *_: (print(json.dumps(stats), flush=True), os._exit(0)))
        flood("127.0.0.1", int(port), float(rate), float(seconds), int(seed), stats)
        print(json.dumps(stats))
        return 0
    if args.rest:
        ap.error(f"unexpected arguments: {' '.join(args.rest)}")
    out = {}
    if args.what in ("flood", "all"):
        out["flood_latency"] = measure_flood_latency(pin=args.pin)
    if args.what in ("cost", "all"):
        out["gcs_message_cost"] = measure_gcs_message_cost()
    if args.what in ("bandwidth", "all"):
        out["bandwidth"] = measure_link_bandwidth(signed=args.signed)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
