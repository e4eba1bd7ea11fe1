"""Screenshots of the TUI for the README: a live flight, saved as SVG (and PNG when possible).

    python -m tools.screenshots [DIR]      (default docs/screenshots)
    python -m tools.screenshots --autopilot [DIR]

Runs the sim (real time, so the plots look as a user sees them) and ``onboard --auto`` (arm, take off, calibrate, hover), shows them in
the headless app at 80x24, and after the calibration saves the overview, tracking and
parameter screens as ``arc-gcs-*.svg``; each is converted to PNG with ``rsvg-convert``
(Debian: librsvg2-bin) or ``cairosvg`` when one of them is installed.

With ``--autopilot`` it records a simulated hover as a PX4 ULog, plays it with arc-replay to
``arc-onboard --observe px4`` and saves the Autopilot tab, once the observer offers a
suggestion, as ``arc-gcs-autopilot.svg``.
"""
from __future__ import annotations

import asyncio
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path



def to_png(svg: Path) -> Path | None:
    png = svg.with_suffix(".png")
    if shutil.which("rsvg-convert"):
        subprocess.run(["rsvg-convert", str(svg), "-o", str(png)], check=True)
        return png
    try:
        import cairosvg
    except ImportError:
        return None
    cairosvg.svg2png(url=str(svg), write_to=str(png))
    return png


def capture(out_dir: Path, settle_s: float = 3.0) -> list[Path]:
    from groundstation.app import ArcGcsApp
    from groundstation.demo import Children, free_tcp_port, vehicle_file
    from groundstation.session import GroundStation

    out_dir.mkdir(parents=True, exist_ok=True)
    vehicle = vehicle_file("hummingbird")
    state = Path(tempfile.mkdtemp(prefix="arc-shots-"))
    station = GroundStation("udpin:127.0.0.1:0")
    gcs_port = station.conn.port.getsockname()[1]
    port = free_tcp_port()
    children = Children()
    children.spawn("sim", [sys.executable, "-m", "sim.cli", "--realtime", "--vehicle", str(vehicle), "--link",
                           f"tcpin:127.0.0.1:{port}"], state / "sim.log")
    children.spawn("onboard", [sys.executable, "-m", "onboard.node.cli", "--vehicle-link", f"tcp:127.0.0.1:{port}",
                               "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--airframe", str(vehicle),
                               "--state-dir", str(state), "--auto"], state / "onboard.log")
    app = ArcGcsApp(station, blink=False)
    saved: list[Path] = []

    def said(text: str) -> bool:
        v = station.fleet.vehicles.get(1)
        return v is not None and any(text in m.text for m in v.messages)

    async def wait_for(predicate, timeout: float = 240.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError("the flight did not get there: see the onboard log")
            await pilot_ref[0].pause(0.05)

    async def shoot(name: str, key: str) -> None:
        await pilot_ref[0].press(key)
        await pilot_ref[0].pause(0.3)
        saved.append(Path(app.save_screenshot(f"arc-gcs-{name}.svg", path=str(out_dir))))

    pilot_ref: list = []

    async def run() -> None:
        async with app.run_test(size=(80, 24)) as pilot:
            pilot_ref.append(pilot)
            await wait_for(lambda: said("calibration manoeuvre started"))
            t0 = station.fleet.vehicles[1].t_vehicle
            await wait_for(lambda: station.fleet.vehicles[1].t_vehicle >= t0 + 5.0)
            await shoot("tracking", "2")  # the roll excitation: desired, reference and measured rate
            await wait_for(lambda: said("calibration done"))
            t1 = station.fleet.vehicles[1].t_vehicle
            await wait_for(lambda: station.fleet.vehicles[1].t_vehicle >= t1 + settle_s)
            await shoot("overview", "1")
            await shoot("params", "3")
            await pilot.press("q")

    try:
        asyncio.run(run())
    finally:
        children.stop()
        station.stop()
        shutil.rmtree(state, ignore_errors=True)
    return saved


def capture_autopilot(out_dir: Path, timeout: float = 120.0) -> list[Path]:
    from groundstation.app import ArcGcsApp
    from groundstation.demo import Children, vehicle_file
    from groundstation.session import GroundStation
    from harness.logwrite import record_flight, write_log

    out_dir.mkdir(parents=True, exist_ok=True)
    vehicle = vehicle_file("hummingbird")
    state = Path(tempfile.mkdtemp(prefix="arc-shots-"))
    log = state / "hover.ulg"
    write_log(record_flight("hover", duration=20.0, log_rate_hz=250.0), log)
    station = GroundStation("udpin:127.0.0.1:0")
    gcs_port = station.conn.port.getsockname()[1]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        vehicle_port = s.getsockname()[1]
    children = Children()
    children.spawn("observer", [sys.executable, "-m", "observe.entry", "--observe", "px4", "--vehicle-link",
                                f"udpin:127.0.0.1:{vehicle_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                                "--airframe", str(vehicle)], state / "observer.log")
    children.spawn("replay", [sys.executable, "-m", "observe.replay_cli", str(log), "--as", "px4", "--to",
                              f"udpout:127.0.0.1:{vehicle_port}", "--speed", "3"], state / "replay.log")
    app = ArcGcsApp(station, blink=False)
    saved: list[Path] = []

    def offered() -> bool:
        with station.lock:
            ap = station.fleet.autopilot()
            return ap is not None and ap.complete and any(r.suggested is not None for r in ap.gains.values())

    async def run() -> None:
        async with app.run_test(size=(80, 24)) as pilot:
            deadline = time.monotonic() + timeout
            while not offered():
                if time.monotonic() > deadline:
                    raise TimeoutError("no suggestion from the observer: see its log")
                await pilot.pause(0.1)
            await pilot.press("5")
            await pilot.pause(1.0)
            saved.append(Path(app.save_screenshot("arc-gcs-autopilot.svg", path=str(out_dir))))
            await pilot.press("q")

    try:
        asyncio.run(run())
    finally:
        children.stop()
        station.stop()
        shutil.rmtree(state, ignore_errors=True)
    return saved


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    autopilot = "--autopilot" in argv
    argv = [a for a in argv if a != "--autopilot"]
    out_dir = Path(argv[0]) if argv else Path("docs/screenshots")
    for svg in (capture_autopilot if autopilot else capture)(out_dir):
        png = to_png(svg)
        print(f"{svg}" + (f" -> {png}" if png else " (no rsvg-convert or cairosvg: SVG only)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
