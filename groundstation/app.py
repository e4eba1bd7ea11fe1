"""The ground-station TUI (Textual) on top of :class:`~groundstation.session.GroundStation`.

Screens (tabs, one module each in :mod:`groundstation.tabs`): 1 Overview (estimates, vehicle,
link, inertia plot), 2 Tracking (reference vs measured rate of one axis, thesis fig. 5.14 bottom,
and the mass estimate with its 2-sigma band), 3 Params (the vehicle's parameters: filter, edit
with validation, files, defaults), 4 Messages (STATUSTEXT and command results), 5 Autopilot (a
stock autopilot's rate gains beside ARC's suggestion from the observer, applied after a
confirmation). ``?`` lists every key.

This module wires them: the links and their events, the selected vehicle, the top bar, the
keys that work on every tab, the command palette and the help screen. The link thread never
touches a widget: it updates the model, and its discrete events reach the app through
``post_message``. A timer redraws the visible tab at ``redraw_hz`` from the model, inside
``batch_update``; nothing is redrawn while a modal is open.
"""
from __future__ import annotations

import time
from functools import partial

from rich.text import Text
from textual import on
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.css.query import NoMatches
from textual.message import Message
from textual.widgets import Footer, Input, TabbedContent, Tabs

from groundstation import views
from groundstation.autopilot import APPLIED, REFUSED, ApplyEvent
from groundstation.commands import ACTIONS, Action, CommandEvent, result_name
from groundstation.model import StatusText, VehicleAdded, VehicleState
from groundstation.params import FAILED, FetchEvent, ParamEvent
from groundstation.screens import ChoiceScreen, ConfirmScreen, HelpScreen, PromptScreen
from groundstation.session import GroundStation, LinkEvent
from groundstation.tabs import TAB_CLASSES, ArcTab, MessagesTab, ParamsTab
from groundstation.tabs.base import key_label
from groundstation.tabs.params import FILTER_BINDING
from groundstation.widgets import TextView

__all__ = ["ArcGcsApp", "StationEvent"]

SHOWN_ACTIONS = ("arm", "takeoff", "calibrate", "land")  # in the footer; the help screen lists all
APP_CSS = """
Screen { layout: vertical; }
#topbar { height: 1; background: $primary-background; color: $text; padding: 0 1; }
TabbedContent { height: 1fr; }
TabPane { padding: 0; }
TabbedContent Underline { display: none; }
TabbedContent Tabs { height: 1; }
Panel { border: round $secondary; border-title-color: $accent; padding: 0 1; height: 1fr; }
.plot-title { height: 1; padding: 0 1; }
Plot { height: 1fr; }
"""


class StationEvent(Message):
    """A discrete event from a link thread (StatusText, ParamEvent, CommandEvent, ...); ``link`` is its index."""

    def __init__(self, event, link: int = 0) -> None:
        super().__init__()
        self.event = event
        self.link = link


class ArcGcsApp(App):
    """``ArcGcsApp(station)``: a GroundStation, or a list of them (several links), started here unless
    ``start_link`` is False. A vehicle is (link index, system id); ``v`` cycles through all of them."""

    TITLE = "ARC ground station"
    CSS = APP_CSS + "".join(tab.TAB_CSS for tab in TAB_CLASSES)

    GLOBAL_BINDINGS = (
        Binding("question_mark", "help", "Help", key_display="?"),
        Binding("f1", "help", "Help", show=False),
        Binding("q", "quit", "Quit"),
        Binding("ctrl+c", "quit", "Quit", show=False, priority=True),
        *(Binding(str(i), f"tab('{tab.TAB_ID}')", tab.TITLE[2:], show=False) for i, tab in enumerate(TAB_CLASSES, 1)),
        Binding("v", "next_vehicle", "Next vehicle", show=False),
        Binding("x", "next_axis", "Next axis (tracking plot, e_x)", show=False),
        Binding("ctrl+p", "command_palette", "Command palette", show=False),
    )
    BINDINGS = [
        *GLOBAL_BINDINGS,
        FILTER_BINDING,
        *(Binding(a.key, f"run('{a.id}')", a.title, show=a.id in SHOWN_ACTIONS) for a in ACTIONS),
    ]

    def __init__(
        self,
        station: GroundStation | list[GroundStation],
        *,
        redraw_hz: float = 10.0,
        start_link: bool = True,
        fetch_params: bool = True,
        blink: bool = True,
    ) -> None:
        super().__init__()
        self.stations = list(station) if isinstance(station, (list, tuple)) else [station]
        self.link = 0             # index of the selected vehicle's link
        self.redraw_hz = redraw_hz
        self.start_link = start_link
        self.auto_fetch = fetch_params
        self.blink = blink
        self.sysid: int | None = None
        self.axis = 0
        self.frames = 0           # redraws done (the benchmark counts them)
        self.ticks = 0            # redraw timer ticks, including those skipped under a modal
        self.redraw_s = 0.0       # time spent redrawing
        self.events_seen = 0
        self.t0 = self.stations[0].clock()
        self.tabs: dict[str, ArcTab] = {}

    # ------------------------------------------------------------ help and palette

    def help_groups(self) -> list[tuple[str, list[tuple[str, str]]]]:
        """The help screen's content: every binding of the app, the commands and each tab's keys."""
        glob: list[tuple[str, str]] = []
        for b in self.GLOBAL_BINDINGS:  # one row per description: "? / f1  Help"
            if glob and glob[-1][1] == b.description:
                glob[-1] = (f"{glob[-1][0]} / {key_label(b)}", b.description)
            else:
                glob.append((key_label(b), b.description))
        glob.insert(0, ("Tab / ←→", "Move between tabs (mouse: click a tab)"))
        cmds = [(a.key, f"{a.title}: {a.help}") for a in ACTIONS]
        tabs = [group for tab in self.tabs.values() if (group := tab.help_group()) is not None]
        dialogs = [("Enter", "Accept (send)"), ("Esc", "Cancel"), ("y / n", "Answer a confirmation")]
        return [("Global", glob), ("Vehicle commands", cmds), *tabs, ("Dialogs", dialogs)]

    def get_system_commands(self, screen):
        yield from super().get_system_commands(screen)
        for act in ACTIONS:
            yield SystemCommand(act.title, act.help, partial(self.action_run, act.id))
        for tab_id, tab in self.tabs.items():
            name = tab.TITLE[2:]
            yield SystemCommand(f"Show {name}", f"Switch to the {name} tab", partial(self.action_tab, tab_id))
        for tab in self.tabs.values():
            for title, help_text, callback in tab.palette_commands():
                yield SystemCommand(title, help_text, callback)
        for link, sysid in self.targets():
            where = f" on {self.stations[link].description}" if len(self.stations) > 1 else ""
            yield SystemCommand(f"Select vehicle {sysid}{where}", f"Show vehicle {sysid}{where}",
                                partial(self.select_vehicle, sysid, link))

    # ------------------------------------------------------------ layout

    def compose(self) -> ComposeResult:
        self.tabs = {tab.TAB_ID: tab() for tab in TAB_CLASSES}
        yield TextView(id="topbar")
        with TabbedContent(initial="overview"):
            yield from self.tabs.values()
        yield Footer()

    @property
    def params_tab(self) -> ParamsTab:
        return self.tabs["params"]  # type: ignore[return-value]

    @property
    def messages_tab(self) -> MessagesTab:
        return self.tabs["messages"]  # type: ignore[return-value]

    def on_mount(self) -> None:
        if not self.blink:
            for widget in self.query(Input):
                widget.cursor_blink = False
        self._listeners = []
        for i, station in enumerate(self.stations):
            listener = partial(self._from_link, link=i)
            self._listeners.append((station, listener))
            station.listeners.append(listener)
        targets = self.targets()
        if targets:
            self.select_vehicle(targets[0][1], targets[0][0])
        if self.start_link:
            for station in self.stations:
                station.start()
        self.redraw()
        self.set_interval(1.0 / self.redraw_hz, self.redraw)

    def on_unmount(self) -> None:
        for station, listener in self._listeners:
            if listener in station.listeners:
                station.listeners.remove(listener)

    # ------------------------------------------------------------ links and vehicles

    @property
    def station(self) -> GroundStation:
        """The station (link) of the selected vehicle."""
        return self.stations[self.link]

    @property
    def vehicle(self) -> VehicleState | None:
        return self.station.fleet.vehicles.get(self.sysid) if self.sysid is not None else None

    def targets(self) -> list[tuple[int, int]]:
        """Every vehicle seen, as (link index, system id)."""
        out = []
        for i, station in enumerate(self.stations):
            with station.lock:
                out += [(i, sysid) for sysid in station.fleet.sysids]
        return out

    def select_vehicle(self, sysid: int, link: int | None = None) -> None:
        if link is not None:
            self.link = link
        self.sysid = sysid
        for tab in self.tabs.values():
            tab.vehicle_selected()

    def _from_link(self, event, link: int = 0) -> None:
        self.post_message(StationEvent(event, link))  # called in a link thread: post_message is thread-safe

    def on_station_event(self, message: StationEvent) -> None:
        self.events_seen += 1
        event = message.event
        if isinstance(event, VehicleAdded):
            if self.sysid is None:
                self.select_vehicle(event.sysid, message.link)
            if self.auto_fetch:
                self.stations[message.link].fetch_params(event.sysid)
            if len(self.targets()) > 1:
                self.notify(f"vehicle {event.sysid} seen: v switches vehicles", title="Vehicles")
            return
        if message.link != self.link:
            return  # about a vehicle on another link: shown when that vehicle is selected
        self.messages_tab.record(event)
        if isinstance(event, StatusText):
            if event.severity <= 4 and event.sysid == self.sysid:
                self.notify(event.text, title=event.severity_name.title(),
                            severity="error" if event.severity <= 3 else "warning")
        elif isinstance(event, CommandEvent):
            state = event.state
            if state.done:
                self.notify(f"{state.action}: {state.status}", severity="information" if state.ok else "error")
        elif isinstance(event, ParamEvent):
            if event.status == FAILED:
                self.notify(f"{event.name}: {event.reason}", title="Parameter", severity="error")
        elif isinstance(event, FetchEvent):
            if event.status == FAILED:
                self.notify(f"parameter fetch: {event.reason}", severity="error")
        elif isinstance(event, ApplyEvent):
            if event.status in (APPLIED, REFUSED):
                back = "" if event.value is None else f" = {event.value:g}"
                self.notify(f"{event.name}{back} {event.status}" + (f": {event.reason}" if event.reason else ""),
                            title="Autopilot", severity="information" if event.status == APPLIED else "error")
        elif isinstance(event, LinkEvent):
            self.notify(f"link {'up' if event.up else 'down'}: {event.description}",
                        severity="information" if event.up else "warning")

    # ------------------------------------------------------------ redraw

    def redraw(self) -> None:
        self.ticks += 1
        try:
            self._redraw()
        except NoMatches:  # shutting down: the widgets are gone
            pass

    def _redraw(self) -> None:
        if not self.screen_stack or self.screen is not self.screen_stack[0]:
            return  # a modal is open: nothing behind it needs to move (dolphie does the same)
        start = time.perf_counter()
        now = self.station.clock()
        tab = self.tabs[self.query_one(TabbedContent).active]
        with self.station.lock:
            v = self.vehicle
            view = views.overview(v, self.station.fleet.link, now, axis=self.axis, signing=self.station.signing,
                                  n_vehicles=sum(len(st.fleet.vehicles) for st in self.stations))
            if len(self.stations) > 1 and v is not None:
                view.title += f" on {self.station.description}"
            data = tab.collect(v)
        with self.batch_update():
            self._draw_topbar(v, view, now)
            tab.draw(view, data)
        self.frames += 1
        self.redraw_s += time.perf_counter() - start

    def _draw_topbar(self, v: VehicleState | None, view: views.OverviewView, now: float) -> None:
        text = Text(no_wrap=True, overflow="ellipsis")
        text.append("ARC ", style="bold")
        if v is None:
            text.append(f"· {view.title} on {self.station.description}", style="yellow")
        else:
            text.append(f"· {view.title} · ")
            text.append(v.mode_name, style="bold")
            text.append(" · ")
            text.append("ARMED" if v.armed else "disarmed", style="bold yellow" if v.armed else "")
            latest = v.commands.latest()
            if latest is not None:
                pct = f" {latest.progress} %" if latest.status == "in progress" and latest.progress is not None else ""
                style = "green" if latest.ok else ("cyan" if not latest.done else "red")
                text.append(" · ")
                text.append(f"{latest.action}: {latest.status}{pct}", style=style)
            if not v.alive(now):
                text.append(" · no heartbeat", style="bold red")
        self.query_one("#topbar", TextView).show(text)

    # ------------------------------------------------------------ actions on every tab

    def action_next_vehicle(self) -> None:
        targets = self.targets()
        if not targets:
            self.notify("no vehicle yet", severity="warning")
            return
        here = (self.link, self.sysid)
        link, sysid = targets[(targets.index(here) + 1) % len(targets)] if here in targets else targets[0]
        self.select_vehicle(sysid, link)
        self.notify(f"vehicle {sysid}" + (f" on {self.station.description}" if len(self.stations) > 1 else ""))

    def action_next_axis(self) -> None:
        self.axis = (self.axis + 1) % 3

    def action_tab(self, tab: str) -> None:
        # Blur first: TabbedContent re-activates the pane that holds the focused widget.
        self.screen.set_focus(None)
        self.query_one(TabbedContent).active = tab
        self._focus_pane(tab)

    def _focus_pane(self, tab: str) -> None:
        pane = self.tabs.get(tab)
        if pane is None or not pane.focus_content():
            self.query_one(Tabs).focus()

    @on(TabbedContent.TabActivated)
    def _tab_activated(self, event: TabbedContent.TabActivated) -> None:
        focused = self.focused
        if focused is None or isinstance(focused, Tabs):
            self._focus_pane(event.pane.id or "")

    def action_help(self) -> None:
        self.push_screen(HelpScreen(self.help_groups()))

    def action_param_filter(self) -> None:
        self.action_tab("params")
        self.params_tab.focus_filter()

    def action_run(self, action_id: str) -> None:
        act = next(a for a in ACTIONS if a.id == action_id)
        sysid = self.sysid
        if sysid is None:
            self.notify("no vehicle yet", severity="warning")
            return
        title = f"{act.title} (vehicle {sysid})"

        def go(values: tuple[float, ...]) -> None:
            result = self.station.run(sysid, act, values)
            if isinstance(result, tuple) and not result[0]:
                self.notify(f"{act.title}: {result[1]}", severity="error")

        def with_value(value) -> None:
            if value is None:
                return
            if act.confirm:
                self.push_screen(ConfirmScreen(f"{title}: {value:g}?"), lambda ok: ok and go((value,)))
            else:
                go((value,))

        if act.args:
            arg = act.args[0]
            if arg.choices:
                current = self._current_param(act)
                self.push_screen(ChoiceScreen(title, arg.choices, current), with_value)
            else:
                self.push_screen(PromptScreen(title, arg), with_value)
        elif act.confirm:
            self.push_screen(ConfirmScreen(f"{title}?"), lambda ok: ok and go(()))
        else:
            go(())

    def _current_param(self, act: Action):
        """The vehicle's current choice for an action with choices (the controller: ARC_CTRL)."""
        v = self.vehicle
        if v is None:
            return None
        if act.param is not None:
            value = v.params.values.get(act.param)
        else:
            value = v.controller if act.id == "controller" else None
        return int(value) if value is not None else None

    async def action_quit(self) -> None:
        self.exit()

    def command_result_text(self) -> str:
        """The latest command of the selected vehicle as shown in the top bar (for tests)."""
        v = self.vehicle
        latest = v.commands.latest() if v is not None else None
        return "" if latest is None else f"{latest.action}: {result_name(latest.result)}"
