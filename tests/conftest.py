"""The order the tests run in: the longest first, then the other slow ones, then the rest.

With pytest-xdist (``-n auto --dist worksteal``) each worker takes a contiguous share of the
collection and an idle worker steals from the end of the busiest one's queue, so a long test
collected late starts late and the whole run waits for it.  Run first, the long tests overlap with
everything else.  Only the order changes: every test runs, in every selection (``-m "not slow"``
included).
"""

# The tests that take longest (a minute or more of a loaded 2-core machine), longest first.  A name
# missing here only runs later; a name of a test that is gone matches nothing.
LONGEST = (
    "test_robust_scenarios.py::test_dead_zone_learns_jzz_and_leaves_the_unexcited_axes_alone_over_600_s",
    "test_bench.py::test_lockstep_soak_memory_does_not_grow",
    "test_closed_loop.py::",
    "test_gain_update_live.py::",
    "test_adaptation_normalised.py::test_fifty_random_gain_updates_in_flight_stay_within_2_percent",
    "test_gcs_live.py::test_tui_shows_converged_estimates_and_edits_reach_the_onboard",
    "test_bench.py::test_quick_bench_json_has_every_key",
    "test_packaging.py::",
)


def _rank(item) -> tuple[int, int]:
    for k, name in enumerate(LONGEST):
        if name in item.nodeid:
            return (0, k)
    return (1, 0) if item.get_closest_marker("slow") is not None else (2, 0)


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=_rank)  # stable: collection order within each rank
