"""SVG snapshots of the main screens at 80x24 (pytest-textual-snapshot).

The feed is a deterministic replay (a scripted flight, fixed seed) taken in its own time, then
the clock is frozen; the link thread is not started and the cursor does not blink, so the
screens are the same on every run. Update with ``pytest --snapshot-update`` after checking them.
"""
from groundstation.app import ArcGcsApp
from groundstation.replay import replayed_station, synthetic_flight

SIZE = (80, 24)


async def settle(pilot, ticks=2, timeout=20.0):
    """Wait for ``ticks`` redraw-timer ticks (however loaded the machine is)."""
    target = pilot.app.ticks + ticks
    for _ in range(int(timeout / 0.02)):
        if pilot.app.ticks >= target:
            break
        await pilot.pause(0.02)
    await pilot.pause()


def keys(*pressed):
    """Press each key once the app has redrawn after the previous one, then let the plots settle."""
    async def run_before(pilot):
        await settle(pilot)
        for key in pressed:
            await pilot.press(key)
            await settle(pilot)
        await pilot.wait_for_scheduled_animations()
        await pilot.pause(0.3)  # a dialog opened by the last key stops the redraw ticks: let it render
    return run_before


def app(scenario="converged"):
    records = None if scenario == "converged" else synthetic_flight(30.0, scenario=scenario)
    station, _clock = replayed_station(records)
    return ArcGcsApp(station, start_link=False, blink=False)


def test_overview(snap_compare):
    """The estimates converged after the calibration: green."""
    assert snap_compare(app(), terminal_size=SIZE, run_before=keys())


def test_overview_frozen(snap_compare):
    """The monitor froze adaptation: every axis says so, and a row says how it comes back."""
    assert snap_compare(app("frozen"), terminal_size=SIZE, run_before=keys())


def test_overview_zero(snap_compare):
    """No calibration flown: the estimate is zero, the rate loop on feedback alone."""
    assert snap_compare(app("zero"), terminal_size=SIZE, run_before=keys())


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


def autopilot_app():
    """A PX4 autopilot and the observer's report about it (tests/px4_standin.py), replayed."""
    from groundstation.replay import FakeVehicle
    from tests.px4_standin import px4_table, records

    station, _clock = replayed_station(records(), vehicle=FakeVehicle(1, table=px4_table(0.22)))
    return ArcGcsApp(station, start_link=False, blink=False)


def test_autopilot(snap_compare):
    """The autopilot's gains beside ARC's suggestion, the predicted figures, yaw without a suggestion."""
    assert snap_compare(autopilot_app(), terminal_size=SIZE, run_before=keys("5"))


def test_autopilot_confirm(snap_compare):
    """Apply asks first, listing every change."""
    assert snap_compare(autopilot_app(), terminal_size=SIZE, run_before=keys("5", "g"))
