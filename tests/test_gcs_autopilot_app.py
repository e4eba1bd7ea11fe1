"""The Autopilot tab driven by the Textual pilot: the observer's report replayed, the autopilot a
stand-in answering the parameter protocol for a PX4 table (ARC's ParamServer)."""
import asyncio
import io

from rich.console import Console
from textual.widgets import Checkbox, Static

from groundstation.app import ArcGcsApp
from groundstation.replay import FakeVehicle, replayed_station
from groundstation.screens import ConfirmScreen
from tests.px4_standin import SUGGESTED, px4_table, records

OFFERED = [n for n, v in SUGGESTED.items() if v == v]


def make_app(in_air=False, p_max=0.6):
    stand_in = FakeVehicle(1, table=px4_table(p_max))
    station, _clock = replayed_station(records(in_air=in_air), vehicle=stand_in)
    return ArcGcsApp(station, blink=False), station, stand_in


async def until(pilot, predicate, timeout=5.0):
    for _ in range(int(timeout / 0.05)):
        if predicate():
            return True
        await pilot.pause(0.05)
    return predicate()


def sets(station):
    return [m for m in station.conn.sent if m.get_type() == "PARAM_SET"]


def shown(app, widget_id) -> str:
    widget = app.query_one(widget_id, Static)
    console = Console(file=io.StringIO(), width=widget.content_size.width, record=True)
    console.print(widget.content)
    return console.export_text()


def row(text, name):
    return next(line for line in text.splitlines() if line.strip().startswith(name)).split()


def test_apply_asks_first_then_sets_the_autopilot_and_shows_what_it_read_back():
    async def go():
        app, station, stand_in = make_app()
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("5")
            assert await until(pilot, lambda: "MC_ROLLRATE_P" in shown(app, "#ap-gains"))
            gains = shown(app, "#ap-gains")
            assert row(gains, "MC_ROLLRATE_P")[1:6] == ["roll", "0.15", "0.21", "+40.0%", "-"]
            assert row(gains, "MC_YAWRATE_P")[1:6] == ["yaw", "0.2", "-", "-", "-"]
            axes = shown(app, "#ap-axes")
            assert "0.082 -> 0.055" in axes and "yaw not excited enough" in axes
            await pilot.press("g")
            assert await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
            assert "Send 6 change(s) to PX4 1/1?" in app.screen.question and "MC_ROLLRATE_P" in app.screen.question
            await pilot.press("n")
            await pilot.pause(0.3)
            assert not isinstance(app.screen, ConfirmScreen) and sets(station) == []
            await pilot.click("#ap-apply")  # the button asks too
            assert await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
            await pilot.press("y")
            assert await until(pilot, lambda: row(shown(app, "#ap-gains"), "MC_PITCHRATE_D")[-1] == "applied")
            gains = shown(app, "#ap-gains")
            assert row(gains, "MC_ROLLRATE_P")[5:] == ["0.21", "applied"]
            assert [m.param_id for m in sets(station)] == OFFERED
            assert {(m.target_system, m.target_component) for m in sets(station)} == {(1, 1)}
            assert abs(stand_in.params.values["MC_ROLLRATE_P"] - 0.21) < 1e-6
            assert abs(stand_in.params.values["MC_YAWRATE_P"] - 0.2) < 1e-6  # no suggestion: untouched

    asyncio.run(go())


def test_airborne_refuses_until_the_override_is_ticked():
    async def go():
        app, station, _ = make_app(in_air=True)
        notes = []
        app.notify = lambda message, **kw: notes.append(message)
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("5")
            assert await until(pilot, lambda: "not landed (in air)" in str(app.query_one("#ap-title").render()))
            await pilot.press("g")
            await pilot.pause(0.3)
            assert not isinstance(app.screen, ConfirmScreen) and sets(station) == []
            assert any("not known to be landed (in air)" in n and "override" in n for n in notes)
            await pilot.press("o")
            assert app.query_one("#ap-override", Checkbox).value
            await pilot.press("g")
            assert await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
            assert "(landed state: in air)" in app.screen.question
            await pilot.press("y")
            assert await until(pilot, lambda: len(sets(station)) == 6)

    asyncio.run(go())


def test_a_refused_set_is_shown_with_its_reason():
    async def go():
        app, station, stand_in = make_app(p_max=0.22)
        async with app.run_test(size=(120, 24)) as pilot:
            await pilot.press("5")
            assert await until(pilot, lambda: "MC_ROLLRATE_P" in shown(app, "#ap-gains"))
            await pilot.press("g")
            assert await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
            await pilot.press("y")
            assert await until(pilot, lambda: "refused" in shown(app, "#ap-gains"))
            line = " ".join(row(shown(app, "#ap-gains"), "MC_PITCHRATE_P"))
            assert "0.15 refused: refused by the autopilot (VALUE_OUT_OF_RANGE)" in line
            assert abs(stand_in.params.values["MC_PITCHRATE_P"] - 0.15) < 1e-6

    asyncio.run(go())
