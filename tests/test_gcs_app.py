"""The Textual app driven by its pilot, on a deterministic replay feed with a stand-in vehicle."""
import asyncio

import pytest
from textual.widgets import DataTable, RichLog, Static, TabbedContent

from groundstation.app import ArcGcsApp, StationEvent
from groundstation.commands import ACTIONS, CommandEvent
from groundstation.replay import replayed_station, synthetic_flight
from groundstation.screens import ChoiceScreen, ConfirmScreen, HelpScreen, ParamEditScreen, PathScreen
from groundstation.tabs import TAB_CLASSES
from protocol.dialect import mavlink
from protocol.params import PARAMS


def make_app(records=None, **kw):
    station, clock = replayed_station(records)
    app = ArcGcsApp(station, blink=False, **kw)
    return app, station


async def until(pilot, predicate, timeout=3.0):
    for _ in range(int(timeout / 0.05)):
        if predicate():
            return True
        await pilot.pause(0.05)
    return predicate()


async def to_row(app, pilot, name):
    """Put the parameter table's cursor on ``name``'s row, as the arrow keys would."""
    table = app.query_one("#param-table", DataTable)
    table.move_cursor(row=table.get_row_index(name))
    await pilot.pause(0.1)


def sent(station, kind):
    return [m for m in station.conn.sent if m.get_type() == kind]


def text_of(widget) -> str:
    return str(widget.render())


def run(coro):
    asyncio.run(coro)


def test_number_keys_switch_tabs_and_each_screen_has_its_content():
    async def go():
        app, station = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause(0.2)
            tabs = app.query_one(TabbedContent)
            assert tabs.active == "overview"
            estimates = text_of(app.query_one("#estimates"))
            for label in ("Jxx", "Jyy", "Jzz", "mass", "kn"):
                assert label in estimates
            assert "5.6" in estimates  # Jxx ~ 5.6e-3 after the synthetic calibration
            assert "CPU" in text_of(app.query_one("#veh-2")) and "battery" in text_of(app.query_one("#veh-3"))
            for key, tab in (("2", "tracking"), ("3", "params"), ("4", "messages"), ("1", "overview")):
                await pilot.press(key)
                await pilot.pause(0.1)
                assert tabs.active == tab
            await pilot.press("3")
            await pilot.pause(0.2)
            assert app.query_one("#param-table", DataTable).row_count == len(PARAMS)
            log = app.query_one("#log", RichLog)
            assert any("calibration manoeuvre started" in str(line.text) for line in log.lines)

    run(go())


def test_help_screen_lists_every_key():
    async def go():
        app, _ = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("question_mark")
            await pilot.pause(0.2)
            assert isinstance(app.screen, HelpScreen)
            shown = "\n".join(f"{keys} {desc}" for _, rows in app.screen.groups for keys, desc in rows)
            for act in ACTIONS:
                assert f"{act.key} {act.title}" in shown
            for b in (*ArcGcsApp.BINDINGS, *(b for tab in TAB_CLASSES for b in tab.BINDINGS)):
                key = b.key_display or b.key
                assert key in shown, key
            await pilot.press("escape")
            await pilot.pause(0.1)
            assert not isinstance(app.screen, HelpScreen)

    run(go())


def test_a_valid_edit_is_sent_and_confirmed():
    async def go():
        app, station = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("3")
            await pilot.pause(0.2)
            await to_row(app, pilot, "ARC_GAMMA")
            await pilot.press("enter")
            await pilot.pause(0.2)
            assert isinstance(app.screen, ParamEditScreen) and app.screen.param == "ARC_GAMMA"
            await pilot.press("5", ".", "5", "enter")
            v = station.vehicle(1)
            assert await until(pilot, lambda: v.params.edits.get("ARC_GAMMA") and
                               v.params.edits["ARC_GAMMA"].status == "confirmed")
            await pilot.pause(0.3)
            assert station.conn.vehicle.params.values["ARC_GAMMA"] == pytest.approx(5.5)
            table = app.query_one("#param-table", DataTable)
            assert str(table.get_cell("ARC_GAMMA", "status")) == "confirmed"
            assert str(table.get_cell("ARC_GAMMA", "value")) == "5.5"

    run(go())


def test_an_invalid_edit_is_refused_in_the_ui_and_never_sent():
    async def go():
        app, station = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("3")
            await pilot.pause(0.2)
            await to_row(app, pilot, "ARC_GAMMA")
            await pilot.press("enter")
            await pilot.pause(0.2)
            await pilot.press("minus", "1", "enter")
            await pilot.pause(0.2)
            assert isinstance(app.screen, ParamEditScreen)  # still open
            error = str(app.screen.query_one("#error").render())
            assert "1000" in error
            assert sent(station, "PARAM_SET") == []
            await pilot.press("escape")
            await to_row(app, pilot, "ARC_CTRL")
            await pilot.press("enter")  # ARC_CTRL: an integer with choices
            await pilot.pause(0.2)
            await pilot.press("ctrl+a", "backspace", "1", ".", "5", "enter")
            await pilot.pause(0.1)
            assert isinstance(app.screen, ParamEditScreen) and sent(station, "PARAM_SET") == []

    run(go())


def test_arm_key_sends_the_command_and_shows_the_ack():
    events = []

    async def go():
        app, station = make_app()
        async with app.run_test(size=(80, 24), message_hook=events.append) as pilot:
            await pilot.press("a")
            v = station.vehicle(1)
            assert await until(pilot, lambda: v.commands.states.get(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
                               and v.commands.states[mavlink.MAV_CMD_COMPONENT_ARM_DISARM].done)
            await pilot.pause(0.3)
            assert "arm: accepted" in text_of(app.query_one("#topbar", Static))
            (cmd,) = sent(station, "COMMAND_LONG")
            assert (cmd.command, cmd.param1, cmd.target_system) == (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 1)

    run(go())
    acks = [m.event for m in events if isinstance(m, StationEvent) and isinstance(m.event, CommandEvent)]
    assert [e.state.status for e in acks][-1] == "accepted"


def test_disarm_asks_first_and_takeoff_asks_the_altitude():
    async def go():
        app, station = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("d")
            await pilot.pause(0.1)
            assert isinstance(app.screen, ConfirmScreen)
            await pilot.press("n")
            await pilot.pause(0.2)
            assert sent(station, "COMMAND_LONG") == []
            await pilot.press("d")
            await pilot.pause(0.1)
            await pilot.press("y")
            assert await until(pilot, lambda: len(sent(station, "COMMAND_LONG")) == 1)
            assert sent(station, "COMMAND_LONG")[0].param1 == 0.0
            await pilot.press("t")
            await pilot.pause(0.1)
            await pilot.press("2", ".", "5", "enter")  # replaces the selected default 1.5
            assert await until(pilot, lambda: len(sent(station, "COMMAND_LONG")) == 2)
            takeoff = sent(station, "COMMAND_LONG")[1]
            assert (takeoff.command, takeoff.param7) == (mavlink.MAV_CMD_NAV_TAKEOFF, 2.5)

    run(go())


def test_controller_switch_is_chosen_from_a_list():
    async def go():
        app, station = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("s")
            await pilot.pause(0.2)
            assert isinstance(app.screen, ChoiceScreen)
            await pilot.press("up", "enter")  # from MRAC (1, highlighted) to P baseline (0)
            assert await until(pilot, lambda: len(sent(station, "COMMAND_LONG")) == 1)
            cmd = sent(station, "COMMAND_LONG")[0]
            assert (cmd.command, cmd.param1) == (mavlink.MAV_CMD_ARC_SET_CONTROLLER, 0.0)

    run(go())


def test_filter_narrows_the_parameter_table():
    async def go():
        app, _ = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("slash")
            await pilot.pause(0.1)
            await pilot.press(*"MASS")
            await pilot.pause(0.3)
            table = app.query_one("#param-table", DataTable)
            names = [str(table.get_row_at(i)[0]) for i in range(table.row_count)]
            assert names and all("MASS" in n for n in names)
            assert len(names) == sum("MASS" in p.name for p in PARAMS)

    run(go())


def test_parameter_keys_act_on_their_tab_and_the_palette_offers_them_on_every_tab():
    async def go():
        app, station = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause(0.2)
            # GIVEN the overview tab: R (revert all) is a key of the parameters tab only
            await pilot.press("R")
            await pilot.pause(0.1)
            assert len(app.screen_stack) == 1
            # THEN the palette still offers the parameter commands, and they act from here
            commands = {c.title: c.callback for c in app.get_system_commands(app.screen)}
            assert {"Show Params", "Fetch parameters", "Save parameters", "Load parameters",
                    "Revert parameters to defaults"} <= set(commands)
            assert await until(pilot, lambda: sent(station, "PARAM_REQUEST_LIST"))
            before = len(sent(station, "PARAM_REQUEST_LIST"))
            commands["Fetch parameters"]()
            assert await until(pilot, lambda: len(sent(station, "PARAM_REQUEST_LIST")) > before)
            # WHEN the parameters tab is shown THEN R asks before reverting
            await pilot.press("3")
            await pilot.pause(0.1)
            await pilot.press("R")
            await pilot.pause(0.1)
            assert isinstance(app.screen, ConfirmScreen)

    run(go())


def test_save_writes_a_mavproxy_file(tmp_path):
    path = tmp_path / "saved.parm"

    async def go():
        app, _ = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("3")
            await pilot.pause(0.2)
            await pilot.press("ctrl+s")
            await pilot.pause(0.2)
            assert isinstance(app.screen, PathScreen)
            field = app.screen.query_one("#path")
            field.value = str(path)
            await pilot.press("enter")
            await pilot.pause(0.2)

    run(go())
    lines = [ln.split("#")[0].split() for ln in path.read_text().splitlines() if not ln.startswith("#")]
    assert {name for name, _ in lines} == {p.name for p in PARAMS}


def test_v_switches_between_vehicles():
    records = sorted(synthetic_flight(10.0, sysid=1) + synthetic_flight(10.0, sysid=7, seed=1), key=lambda r: r[0])

    async def go():
        app, station = make_app(records)
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause(0.2)
            assert station.fleet.sysids == [1, 7]
            assert "vehicle 1" in text_of(app.query_one("#topbar"))
            await pilot.press("v")
            await pilot.pause(0.2)
            assert app.sysid == 7 and "vehicle 7" in text_of(app.query_one("#topbar"))

    run(go())


def test_several_links_each_vehicle_is_commanded_on_its_own_link():
    # GIVEN two links, each with a vehicle that calls itself system 1
    (a, _), (b, _) = replayed_station(), replayed_station(synthetic_flight(10.0, seed=3))

    async def go():
        app = ArcGcsApp([a, b], blink=False)
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause(0.2)
            assert app.targets() == [(0, 1), (1, 1)] and app.link == 0
            await pilot.press("v")
            await pilot.pause(0.2)
            assert (app.link, app.sysid) == (1, 1)
            assert "on replay" in text_of(app.query_one("#topbar"))
            await pilot.press("l")  # land: goes out on the second link only
            assert await until(pilot, lambda: len(sent(b, "COMMAND_LONG")) == 1)
            assert sent(a, "COMMAND_LONG") == []

    run(go())


def test_q_quits():
    async def go():
        app, _ = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("q")
            await pilot.pause(0.2)
        assert app.return_code == 0

    run(go())
