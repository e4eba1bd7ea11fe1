"""ARC ground station: a vehicle-state model fed by MAVLink, a Textual TUI on it, and a scriptable CLI.

Without Textual (usable from scripts and tests):

- ``groundstation.model``: ``Fleet`` / ``VehicleState`` / ``LinkStats`` (one model per system id;
  ``VehicleState`` lives in ``groundstation.vehicle``, ``LinkStats`` in ``groundstation.link_stats``,
  the ``Series`` ring buffer in ``groundstation.series``)
- ``groundstation.params``: ``ParamSync`` (fetch with gap-filling, validated edits, files)
- ``groundstation.commands``: ``ACTIONS`` (the command registry) and ``CommandTracker``
- ``groundstation.session``: ``GroundStation`` (one link, its reader thread, tlog, actions)
- ``groundstation.views``: what the screens and ``arc-gcs watch`` show
- ``groundstation.replay``: synthetic and recorded telemetry, ``ReplayConnection``, ``FakeVehicle``
- ``groundstation.cli`` (``arc-gcs``), ``groundstation.demo`` (``arc-demo``), ``harness.bench.gcs``

With Textual: ``groundstation.app`` (``ArcGcsApp``: links, top bar, global keys, palette, help),
``groundstation.tabs`` (one module per tab: overview, tracking, params, messages, each with its own
keys and actions), ``groundstation.widgets`` (panels and plots the tabs share) and
``groundstation.screens`` (the dialogs).
"""
