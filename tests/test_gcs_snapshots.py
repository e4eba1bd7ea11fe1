"""SVG snapshots of the main screens at 80x24 (pytest-textual-snapshot).

The feed is a deterministic replay (a scripted flight, fixed seed) taken in its own time, then
the clock is frozen; the link thread is not started and the cursor does not blink, so the
screens are the same on every run. Update with ``pytest --snapshot-update`` after checking them.
"""
from groundstation.app import ArcGcsApp
from groundstation.replay import replayed_station

SIZE = (80, 24)


def keys(*pressed):
    """Press, then let two redraw ticks pass so the plots are drawn at their final size."""
    async def run_before(pilot):
        await pilot.pause(0.25)
        await pilot.press(*pressed)
        await pilot.pause(0.25)
    return run_before


def app():
    station, _clock = replayed_station()
    return ArcGcsApp(station, start_link=False, blink=False)


def test_overview(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys())


def test_tracking(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys("2"))


def test_tracking_pitch_axis(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys("2", "x"))


def test_parameters(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys("3"))


def test_parameter_edit(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys("3", "down", "enter"))


def test_messages(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys("4"))


def test_help(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys("question_mark"))


def test_takeoff_prompt(snap_compare):
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys("t"))
