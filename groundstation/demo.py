"""arc-demo: the simulator in real time, the onboard process and the ground-station TUI, in one command.

    arc-demo [--vehicle hummingbird] [--auto] [--state-dir DIR]
    arc-demo --no-tui [--gcs-port 14550]     sim and onboard only, GCS link udpout:127.0.0.1:14550

The sim and the onboard process run as child processes (``sys.executable -m sim.cli`` and
``-m onboard.node.cli``), each in its own process group and set (on Linux) to receive SIGTERM if
this process dies. Quitting the TUI, Ctrl-C, SIGTERM or SIGHUP stop them: SIGTERM to each
group, SIGKILL after a grace period; an atexit hook does the same on any other exit.
With the TUI the children's output goes to log files in the state directory (printed at exit);
with ``--no-tui`` it goes to the terminal.
"""
from __future__ import annotations

import argparse
import atexit
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

__all__ = ["Children", "main"]

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: the process groups and atexit still apply


class Children:
    """Child processes started in their own process groups, stopped together."""

    def __init__(self, grace: float = 3.0) -> None:
        self.grace = grace
        self.procs: list[tuple[str, subprocess.Popen, Path | None]] = []
        self._lock = threading.Lock()
        atexit.register(self.stop)

    def spawn(self, name: str, cmd: list[str], log: Path | None = None) -> subprocess.Popen:
        out = open(log, "wb") if log is not None else None  # noqa: SIM115 - closed with the process
        try:
            proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT if out else None,
                start_new_session=True, preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )
        finally:
            if out is not None:
                out.close()
        with self._lock:
            self.procs.append((name, proc, log))
        return proc

    def exited(self) -> list[tuple[str, int, Path | None]]:
        """(name, return code, log) of every child that has stopped."""
        return [(name, p.returncode, log) for name, p, log in self.procs if p.poll() is not None]

    def stop(self) -> None:
        """SIGTERM every child's process group, then SIGKILL what is left after ``grace`` s."""
        with self._lock:
            procs = [p for _, p, _ in self.procs]
        for p in procs:
            if p.poll() is None:
                _signal_group(p, signal.SIGTERM)
        deadline = time.monotonic() + self.grace
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(p, signal.SIGKILL)
                p.wait()
        for p in procs:  # grandchildren, if any, share the group
            _signal_group(p, signal.SIGKILL)


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def vehicle_file(name: str) -> Path:
    from sim.vehicle_file import resolve_vehicle

    return Path(resolve_vehicle(name)).resolve()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-demo", description=__doc__.splitlines()[0])
    ap.add_argument("--no-tui", action="store_true",
                    help="run sim and onboard only, GCS link udpout:127.0.0.1:GCS_PORT (for arc-gcs, MAVProxy, QGC)")
    ap.add_argument("--gcs-port", type=int, default=None,
                    help="UDP port of the GCS link (default 14550 with --no-tui, a free port with the TUI)")
    ap.add_argument("--vehicle", default="hummingbird", help="shipped vehicle name or vehicle file (default hummingbird)")
    ap.add_argument("--auto", action="store_true", help="the onboard arms, takes off and calibrates by itself")
    ap.add_argument("--state-dir", default=None,
                    help="where the onboard keeps learned estimates and the children's logs (default: a fresh "
                         "temporary directory, removed at exit, so every demo starts from scratch)")
    ap.add_argument("--seed", type=int, default=0, help="simulator noise seed")
    return ap


def start_children(children: Children, args, gcs_port: int, state_dir: Path, *, log: bool) -> None:
    vehicle = vehicle_file(args.vehicle)
    port = free_tcp_port()
    py = sys.executable
    children.spawn("sim", [py, "-m", "sim.cli", "--realtime", "--vehicle", str(vehicle),
                           "--link", f"tcpin:127.0.0.1:{port}", "--seed", str(args.seed)],
                   state_dir / "sim.log" if log else None)
    onboard = [py, "-m", "onboard.node.cli", "--vehicle-link", f"tcp:127.0.0.1:{port}",
               "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--airframe", str(vehicle), "--state-dir", str(state_dir)]
    if args.auto:
        onboard.append("--auto")
    children.spawn("onboard", onboard, state_dir / "onboard.log" if log else None)


def _watch_children(children: Children, app, stop: threading.Event) -> None:
    reported: set[str] = set()
    while not stop.wait(1.0):
        for name, code, log in children.exited():
            if name not in reported:
                reported.add(name)
                text = f"{name} exited with code {code}" + (f"; see {log}" if log else "")
                try:
                    app.call_from_thread(app.notify, text, title="arc-demo", severity="error", timeout=30)
                except RuntimeError:
                    return  # the app has stopped


def run_tui(args, children: Children, state_dir: Path) -> int:
    from groundstation.app import ArcGcsApp
    from groundstation.session import GroundStation

    station = GroundStation(f"udpin:127.0.0.1:{args.gcs_port or 0}", tlog=True)
    gcs_port = station.conn.port.getsockname()[1]
    start_children(children, args, gcs_port, state_dir, log=True)
    app = ArcGcsApp(station)

    def on_signal(signum, frame) -> None:
        threading.Thread(target=_exit_app, args=(app,), daemon=True).start()

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_children, args=(children, app, stop), daemon=True)
    watcher.start()
    try:
        app.run()
    finally:
        stop.set()
        station.stop()
        children.stop()
    print(f"arc-demo: tlog {station.tlog_path}", file=sys.stderr)
    return 0


def _exit_app(app) -> None:
    try:
        app.call_from_thread(app.exit)
    except RuntimeError:
        pass


def run_headless(args, children: Children, state_dir: Path) -> int:
    gcs_port = args.gcs_port or 14550
    start_children(children, args, gcs_port, state_dir, log=False)
    print(f"arc-demo: sim (real time) and onboard running; GCS link udpout:127.0.0.1:{gcs_port}\n"
          f"arc-demo: connect with `arc-gcs udpin:0.0.0.0:{gcs_port}`, MAVProxy or QGroundControl; Ctrl-C stops",
          file=sys.stderr, flush=True)
    while True:
        gone = children.exited()
        if gone:
            name, code, _ = gone[0]
            print(f"arc-demo: {name} exited with code {code}; stopping", file=sys.stderr)
            return 1
        time.sleep(0.5)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from sim.vehicle_file import VehicleFileError, load_vehicle

    try:
        load_vehicle(vehicle_file(args.vehicle))  # refused here, in one line, rather than by the children
    except VehicleFileError as e:
        print(f"arc-demo: {e}", file=sys.stderr)
        return 2
    own_state = args.state_dir is None
    state_dir = Path(tempfile.mkdtemp(prefix="arc-demo-")) if own_state else Path(args.state_dir)
    state_dir.mkdir(parents=True, exist_ok=True)
    children = Children()

    def terminate(signum, frame) -> None:
        raise SystemExit(0)

    if args.no_tui:
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, terminate)
        signal.signal(signal.SIGINT, signal.default_int_handler)  # even when started with SIGINT ignored (`&`)
    code = 0
    try:
        code = run_headless(args, children, state_dir) if args.no_tui else run_tui(args, children, state_dir)
    except KeyboardInterrupt:
        code = 0
    finally:
        children.stop()
        failed = [c for c in children.exited() if c[1] not in (0, -signal.SIGTERM)]
        if own_state and not failed:
            shutil.rmtree(state_dir, ignore_errors=True)
        elif failed:
            print(f"arc-demo: logs and state kept in {state_dir}", file=sys.stderr)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
