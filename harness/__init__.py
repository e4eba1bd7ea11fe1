"""The experiment harness: what couples the simulator and the onboard in one process, or measures both.

``sim/`` must never import ``onboard/`` and vice versa (docs/architecture.md sec. 3): the plant must stay
independent of the model the controller holds.  A batch sweep and a whole-system benchmark need
both at once, so they live here, one layer above them, like the tests: ``harness`` may import
``sim``, ``onboard`` and ``protocol``; nothing imports ``harness``.

* ``harness.bench.cli``  ``arc-bench``: the speed and memory figures against their targets (hot paths, lockstep, batch, memory).
* ``harness.sweep``  ``arc-sweep``: Monte-Carlo / grid sweeps of many vehicles at once, vectorised
  over numpy arrays (plant ``sim.batch_plant``, controller ``onboard.control.batch_controller``), locally,
  over processes, or on a dask.distributed cluster.
"""
