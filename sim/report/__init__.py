"""arc-report: thesis-style figures and a summary table from scenario runs and recorded flights.

- ``sim.report.cli.main``: the ``arc-report`` command line.
- ``sim.report.build.build_report(names, tlogs, out, duration=None, seed=0) -> Report``.
- ``sim.report.catalogue.CATALOGUE``: the thesis figures, their runs and table rows.
- ``sim.report.telemetry.read_tlog(path) -> FlightTelemetry``: a tlog as the figures' input.
- ``sim.report.figures``: the panels and figures (matplotlib, Agg backend).
"""

from sim.report.cli import main

__all__ = ["main"]
