"""arc-report: thesis-style figures and a summary table from scenario runs and recorded flights.

- ``harness.report.cli.main``: the ``arc-report`` command line.
- ``harness.report.build.build_report(names, tlogs, out, duration=None, seed=0) -> Report``.
- ``harness.report.catalogue.CATALOGUE``: the thesis figures, their runs and table rows.
- ``harness.report.telemetry.read_tlog(path) -> FlightTelemetry``: a tlog as the figures' input.
- ``harness.report.figures``: the panels and figures (matplotlib, Agg backend).
"""

from harness.report.cli import main

__all__ = ["main"]
