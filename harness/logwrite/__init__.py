"""Our simulated flights as the logs autopilots write: PX4 ULog (.ulg), ArduPilot DataFlash (.bin)
and a ground station's tlog (.tlog), at a chosen rate, so that every log reader has cases with a
known truth.

``record_log(scenario, path, log_rate_hz)`` flies the scenario in this process
(``harness.logwrite.flight``) and writes the file its extension names.  The quantities are mapped
the way the autopilots log them (each writer's docstring lists its messages); the one definition
they share is the normalised torque command, u = torque command / torque authority per axis,
with the authority of ``identify.authority`` (one side's rotors at full thrust, the other's off),
which the rotor geometry the log carries reproduces, so that J = authority / effectiveness.
"""

from __future__ import annotations

from pathlib import Path

from harness.logwrite.flight import FlightLog, record_flight

__all__ = ["FORMATS", "FlightLog", "record_flight", "record_log", "write_log"]

FORMATS = (".ulg", ".bin", ".tlog")


def write_log(flight: FlightLog, path) -> int:
    """Write ``flight`` in the format of ``path``'s extension; returns the number of messages."""
    suffix = Path(path).suffix.lower()
    if suffix == ".ulg":
        from harness.logwrite.ulog import write_ulog
        return write_ulog(flight, path)
    if suffix == ".bin":
        from harness.logwrite.dataflash import write_dataflash
        return write_dataflash(flight, path)
    if suffix == ".tlog":
        from harness.logwrite.tlog import write_tlog
        return write_tlog(flight, path)
    raise ValueError(f"{path}: a log is .ulg (PX4), .bin (ArduPilot DataFlash) or .tlog, not {suffix or 'no extension'!r}")


def record_log(scenario: str, path, log_rate_hz: float = 250.0, **flight_args) -> dict:
    """Fly ``scenario`` in process, write its log to ``path``; a summary dict."""
    if Path(path).suffix.lower() not in FORMATS:
        write_log(None, path)  # raises the ValueError naming the formats
    flight = record_flight(scenario, log_rate_hz=log_rate_hz, **flight_args)
    messages = write_log(flight, path)
    t = flight.data["t_us"]
    return {"scenario": scenario, "vehicle": flight.vehicle, "log": str(path), "log_rate_hz": log_rate_hz,
            "samples": int(len(t)), "messages": messages, "sim_time_s": float(t[-1] * 1e-6) if len(t) else 0.0,
            "torque_authority_nm": list(flight.authority)}
