"""Ground-station ingest benchmark: real encoded telemetry through the link thread, the model and the TUI.

``measure_ingest(seconds)`` runs the Textual app headless (80x24) on a :class:`ReplayConnection`
that offers ``rate`` messages per second of the onboard's telemetry mix (pymavlink frames,
parsed on arrival), while the app redraws at ``redraw_hz``; it returns what was achieved.
``measure_model(n)`` is the model alone, as fast as it goes. ``python -m harness.bench.gcs``
prints both. These are figures for ``arc-bench``, never timed assertions.
"""
from __future__ import annotations

import asyncio
import json
import os
import time

from groundstation.replay import FakeVehicle, ReplayConnection, synthetic_flight

__all__ = ["measure_ingest", "measure_model"]

_BASE_RATE = 68.5  # messages/s of the onboard's telemetry mix (replay.PERIODS) at rate_scale 1


def _records(rate: float, seconds: float):
    scale = rate / _BASE_RATE
    return synthetic_flight(duration=min(seconds + 1.0, 30.0), rate_scale=scale)


def measure_ingest(seconds: float = 5.0, *, rate: float | None = 1000.0, redraw_hz: float = 10.0,
                   tab: str = "overview", size: tuple[int, int] = (80, 24)) -> dict:
    """Offer ``rate`` msgs/s (None: as fast as they can be taken) for ``seconds`` to the headless app.

    Returns ``msgs_per_s`` (received and applied to the model), ``offered_msgs_per_s``,
    ``redraw_fps`` (timer redraws done), ``redraw_ms`` (mean time of one redraw),
    ``cpu_share`` (process CPU time / wall time; 1.0 = one core busy) and ``seconds``.
    """
    from groundstation.app import ArcGcsApp
    from groundstation.session import GroundStation

    records = _records(rate or 5000.0, seconds)
    conn = ReplayConnection(records, speed=1.0 if rate else None, loop=True, vehicle=FakeVehicle())
    station = GroundStation(conn, heartbeat=False)
    app = ArcGcsApp(station, redraw_hz=redraw_hz, fetch_params=False)
    result: dict = {}

    async def run() -> None:
        async with app.run_test(size=size) as pilot:
            app.action_tab(tab)
            await pilot.pause(0.5)  # warm up: first layout, first plots
            n0, f0, r0 = station.fleet.link.received, app.frames, app.redraw_s
            c0, w0 = time.process_time(), time.perf_counter()
            await asyncio.sleep(seconds)
            n1, f1, r1 = station.fleet.link.received, app.frames, app.redraw_s
            c1, w1 = time.process_time(), time.perf_counter()
            wall = w1 - w0
            frames = f1 - f0
            result.update(
                msgs_per_s=round((n1 - n0) / wall, 1),
                offered_msgs_per_s=round(rate, 1) if rate else None,
                redraw_fps=round(frames / wall, 2),
                redraw_ms=round(1000.0 * (r1 - r0) / frames, 2) if frames else None,
                cpu_share=round((c1 - c0) / wall, 3),
                seconds=round(wall, 2),
                tab=tab,
            )
            await app.action_quit()

    try:
        asyncio.run(run())
    finally:
        station.stop()
    return result


def measure_model(n_messages: int = 20000) -> dict:
    """Parse and apply ``n_messages`` telemetry frames to the model alone (no app, no pacing)."""
    from groundstation.model import Fleet
    from protocol.dialect import mavlink

    records = _records(_BASE_RATE * 20, n_messages / (_BASE_RATE * 20))[:n_messages]
    parser = mavlink.MAVLink(None)
    fleet = Fleet()
    t0 = time.perf_counter()
    for t, frame in records:
        for msg in parser.parse_buffer(frame) or []:
            fleet.handle(msg, t)
    wall = time.perf_counter() - t0
    return {"msgs_per_s": round(len(records) / wall, 1), "us_per_msg": round(1e6 * wall / len(records), 2)}


def main() -> int:
    seconds = float(os.environ.get("ARC_BENCH_SECONDS", "5"))
    out = {"model": measure_model(), "app_1000": measure_ingest(seconds, rate=1000.0),
           "app_max": measure_ingest(seconds, rate=None)}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
