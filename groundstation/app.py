"""The ground-station TUI (Textual) on top of :class:`~groundstation.session.GroundStation`.

Screens (tabs): 1 Overview (estimates, vehicle, link, inertia plot), 2 Tracking (reference
vs measured rate of one axis, thesis fig. 5.14 bottom, and the mass estimate with its 2-sigma
band), 3 Params (the vehicle's parameters: filter, edit with validation, files, defaults),
4 Messages (STATUSTEXT and command results). ``?`` lists every key.

The link thread never touches a widget: it updates the model, and its discrete events reach
the app through ``post_message``. A timer redraws the visible tab at ``redraw_hz`` from the
model, inside ``batch_update``; nothing is redrawn while a modal is open.
"""
from __future__ import annotations

import math
import time
from functools import partial

from rich.text import Text
from textual import on
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.css.query import NoMatches
from textual.widgets import DataTable, Footer, Input, RichLog, Sparkline, Static, TabbedContent, Tabs, TabPane
from textual_plot import HiResMode, NumericAxisFormatter, PlotWidget

from groundstation import views
from groundstation.commands import ACTIONS, Action, CommandEvent, result_name
from groundstation.model import AXES, StatusText, VehicleAdded, VehicleState
from groundstation.params import FAILED, FetchEvent, ParamEvent
from groundstation.screens import ChoiceScreen, ConfirmScreen, HelpScreen, ParamEditScreen, PathScreen, PromptScreen
from groundstation.session import GroundStation, LinkEvent
from protocol.param_client import format_value

__all__ = ["ArcGcsApp", "StationEvent"]

LEVEL_STYLES = {"ok": "green", "warn": "yellow", "bad": "bold red", "dim": "dim", "": ""}
SEVERITY_STYLES = {0: "bold white on red", 1: "bold red", 2: "bold red", 3: "red", 4: "yellow", 5: "cyan", 6: "", 7: "dim"}
TABS = (("overview", "1 Overview"), ("tracking", "2 Tracking"), ("params", "3 Params"), ("messages", "4 Messages"))
PLOT_WINDOW_S = 60.0
RATE_WINDOW_S = 8.0
J_STYLES = ("bright_red", "bright_green", "bright_cyan")
SHOWN_ACTIONS = ("arm", "takeoff", "calibrate", "land")  # in the footer; the help screen lists all


class StationEvent(Message):
    """A discrete event from a link thread (StatusText, ParamEvent, CommandEvent, ...); ``link`` is its index."""

    def __init__(self, event, link: int = 0) -> None:
        super().__init__()
        self.event = event
        self.link = link


def render_lines(lines: list[views.Line], label_width: int = 8) -> Text:
    text = Text(no_wrap=True, overflow="ellipsis")
    for i, line in enumerate(lines):
        if i:
            text.append("\n")
        text.append(f"{line.label:<{label_width}}", style="bold")
        text.append(line.value, style=LEVEL_STYLES.get(line.level, ""))
        if line.note:
            text.append("  ")
            text.append(line.note, style=LEVEL_STYLES.get(line.note_level, ""))
    return text


class CompactFormatter(NumericAxisFormatter):
    """Tick labels in 3 significant digits (5.6e-03, 0.25, 120), few enough not to overlap."""

    max_ticks = 8

    def get_ticks_and_labels(self, min_, max_, max_ticks=8):
        return super().get_ticks_and_labels(min_, max_, min(max_ticks, self.max_ticks))

    def get_labels_for_ticks(self, ticks):
        return [f"{t:.3g}" if abs(t) >= 1e-3 or t == 0 else f"{t:.1e}" for t in ticks]


def limits(values, *, floor: float | None = None, min_span: float = 0.0, pad: float = 0.1) -> tuple[float, float]:
    """y limits around the finite ``values``: padded, at least ``min_span`` wide, not below ``floor``."""
    finite = [v for v in values if v == v and abs(v) != math.inf]
    if not finite:
        return (0.0, 1.0) if floor is None else (floor, floor + max(min_span, 1.0))
    lo, hi = min(finite), max(finite)
    span = hi - lo
    lo, hi = lo - pad * span, hi + pad * span
    if hi - lo < min_span:
        mid = 0.5 * (hi + lo)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    if floor is not None and lo < floor <= min(finite):
        lo = floor
    return lo, hi


class Plot(PlotWidget, can_focus=False):
    """A textual-plot PlotWidget that redraws only when its data changed."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, allow_pan_and_zoom=False, **kwargs)
        self._key = None

    def on_mount(self) -> None:
        super().on_mount()
        self.margin_top = 0
        self.margin_bottom = 2
        self.margin_left = 9
        self.y_ticks = CompactFormatter()
        self.set_y_formatter(self.y_ticks)

    def show(self, key, x, series, ylim: tuple[float, float] | None = None) -> None:
        """Plot ``series`` [(ys, style)] against ``x`` unless ``key`` says nothing changed."""
        if key == self._key:
            return
        self._key = key
        self.clear()
        if len(x) < 2:
            return
        rows = self.size.height - self.margin_top - self.margin_bottom - 2  # inside the axis box
        self.y_ticks.max_ticks = max(2, rows // 2 + 1)  # a label every other row at most
        if ylim is not None:
            self.set_ylimits(*ylim)
        for ys, style in series:
            self.plot(x, ys, line_style=style, hires_mode=HiResMode.BRAILLE)


class Panel(Static):
    """A bordered text panel that only repaints when its text changes."""

    def __init__(self, title: str, **kwargs) -> None:
        super().__init__("", **kwargs)
        self.border_title = title
        self._plain = None

    def show(self, text: Text) -> None:
        key = (text.plain, tuple((s.start, s.end, str(s.style)) for s in text.spans))
        if key != self._plain:
            self._plain = key
            self.update(text)


class ArcGcsApp(App):
    """``ArcGcsApp(station)``: a GroundStation, or a list of them (several links), started here unless
    ``start_link`` is False. A vehicle is (link index, system id); ``v`` cycles through all of them."""

    TITLE = "ARC ground station"
    CSS = """
    Screen { layout: vertical; }
    #topbar { height: 1; background: $primary-background; color: $text; padding: 0 1; }
    TabbedContent { height: 1fr; }
    TabPane { padding: 0; }
    #overview-top { height: 11; }
    TabbedContent Underline { display: none; }
    TabbedContent Tabs { height: 1; }
    #estimates { width: 1fr; }
    #right { width: 1fr; }
    Panel { border: round $secondary; border-title-color: $accent; padding: 0 1; height: 1fr; }
    #vehicle-box { border: round $secondary; border-title-color: $accent; padding: 0 1; height: 7; }
    #vehicle-box Horizontal { height: 1; }
    #vehicle-box Static.row { width: 1fr; }
    #vehicle-box Sparkline { width: 8; height: 1; margin-left: 1; }
    #link { height: 4; }
    .plot-title { height: 1; padding: 0 1; }
    Plot { height: 1fr; }
    #param-filter { height: 1; border: none; padding: 0 1; margin: 0; }
    #param-table { height: 1fr; }
    #param-help { height: 2; padding: 0 1; color: $text-muted; }
    #log { height: 1fr; }
    """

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
        self._t0 = self.stations[0].clock()
        self._param_rows: dict[str, tuple] = {}
        self._param_filter = ""
        self._log_sysid: tuple[int, int] | None = None
        self._shown: dict[str, tuple] = {}
        self._params_label = ""

    # ------------------------------------------------------------ bindings

    GLOBAL_BINDINGS = (
        Binding("question_mark", "help", "Help", key_display="?"),
        Binding("f1", "help", "Help", show=False),
        Binding("q", "quit", "Quit"),
        Binding("ctrl+c", "quit", "Quit", show=False, priority=True),
        Binding("1", "tab('overview')", "Overview", show=False),
        Binding("2", "tab('tracking')", "Tracking", show=False),
        Binding("3", "tab('params')", "Params", show=False),
        Binding("4", "tab('messages')", "Messages", show=False),
        Binding("v", "next_vehicle", "Next vehicle", show=False),
        Binding("x", "next_axis", "Next axis (tracking plot, e_x)", show=False),
        Binding("ctrl+p", "command_palette", "Command palette", show=False),
    )
    PARAM_BINDINGS = (
        Binding("slash", "param_filter", "Filter", key_display="/", tooltip="Filter parameters by name", show=False),
        Binding("e", "param_edit", "Edit", tooltip="Edit the selected parameter"),
        Binding("f", "param_fetch", "Fetch", tooltip="Fetch the parameter list again"),
        Binding("D", "param_default", "Default", tooltip="Set the selected parameter to its default"),
        Binding("R", "param_revert_all", "Revert all", tooltip="Revert all parameters to defaults (asks first)"),
        Binding("ctrl+s", "param_save", "Save", tooltip="Save parameters to a file (MAVProxy format)"),
        Binding("ctrl+o", "param_load", "Load", tooltip="Load parameters from a file and send the changes"),
        Binding("escape", "param_table", "Leave the filter", show=False),
    )
    BINDINGS = [
        *GLOBAL_BINDINGS,
        *PARAM_BINDINGS,
        *(Binding(a.key, f"run('{a.id}')", a.title, show=a.id in SHOWN_ACTIONS) for a in ACTIONS),
    ]


    def help_groups(self) -> list[tuple[str, list[tuple[str, str]]]]:
        """The help screen's content: every binding of the app, the commands and the parameter tab."""
        def keys(b: Binding) -> str:
            return b.key_display or b.key.replace("question_mark", "?").replace("slash", "/")

        glob: list[tuple[str, str]] = []
        for b in self.GLOBAL_BINDINGS:  # one row per description: "? / f1  Help"
            if glob and glob[-1][1] == b.description:
                glob[-1] = (f"{glob[-1][0]} / {keys(b)}", b.description)
            else:
                glob.append((keys(b), b.description))
        glob.insert(0, ("Tab / ←→", "Move between tabs (mouse: click a tab)"))
        cmds = [(a.key, f"{a.title}: {a.help}") for a in ACTIONS]
        params = [(keys(b), b.tooltip or b.description) for b in self.PARAM_BINDINGS]
        params[1:1] = [("↑↓ PgUp PgDn", "Move in the parameter list"),
                       ("Enter", "Edit the selected parameter (mouse: click the row twice)")]
        dialogs = [("Enter", "Accept (send)"), ("Esc", "Cancel"), ("y / n", "Answer a confirmation")]
        return [("Global", glob), ("Vehicle commands", cmds), ("Parameters tab (3)", params), ("Dialogs", dialogs)]

    def get_system_commands(self, screen):
        yield from super().get_system_commands(screen)
        for act in ACTIONS:
            yield SystemCommand(act.title, act.help, partial(self.action_run, act.id))
        for tab_id, title in TABS:
            yield SystemCommand(f"Show {title[2:]}", f"Switch to the {title[2:]} tab", partial(self.action_tab, tab_id))
        yield SystemCommand("Fetch parameters", "Request the full parameter list again", self.action_param_fetch)
        yield SystemCommand("Save parameters", "Write the parameters to a MAVProxy-format file", self.action_param_save)
        yield SystemCommand("Load parameters", "Read a parameter file and send its values", self.action_param_load)
        yield SystemCommand("Revert parameters to defaults", "Set every parameter to its default",
                            self.action_param_revert_all)
        for link, sysid in self.targets():
            where = f" on {self.stations[link].description}" if len(self.stations) > 1 else ""
            yield SystemCommand(f"Select vehicle {sysid}{where}", f"Show vehicle {sysid}{where}",
                                partial(self.select_vehicle, sysid, link))

    # ------------------------------------------------------------ layout

    def compose(self) -> ComposeResult:
        yield Static("", id="topbar")
        with TabbedContent(initial="overview"):
            with TabPane(TABS[0][1], id="overview"):
                with Horizontal(id="overview-top"):
                    yield Panel("Estimates", id="estimates")
                    with Vertical(id="right"):
                        with Vertical(id="vehicle-box") as box:
                            box.border_title = "Vehicle"
                            for i in range(5):
                                with Horizontal():
                                    yield Static("", id=f"veh-{i}", classes="row")
                                    if i == 2:
                                        yield Sparkline([], id="cpu-trend")
                                    elif i == 3:
                                        yield Sparkline([], id="battery-trend")
                        yield Panel("Link", id="link")
                yield Static("", id="inertia-title", classes="plot-title")
                yield Plot(id="inertia-plot")
            with TabPane(TABS[1][1], id="tracking"):
                yield Static("", id="rate-title", classes="plot-title")
                yield Plot(id="rate-plot")
                yield Static("", id="mass-title", classes="plot-title")
                yield Plot(id="mass-plot")
            with TabPane(TABS[2][1], id="params"):
                yield Input(placeholder="/ filter by name", id="param-filter")
                yield DataTable(id="param-table", cursor_type="row", zebra_stripes=True)
                yield Static("", id="param-help")
            with TabPane(TABS[3][1], id="messages"):
                yield RichLog(id="log", wrap=True, markup=False, max_lines=2000)
        yield Footer()

    def on_mount(self) -> None:
        table = self.query_one("#param-table", DataTable)
        for key, label, width in (("name", "name", 16), ("value", "value", 10), ("unit", "unit", 10),
                                  ("range", "range", 12), ("status", "status", 19)):
            table.add_column(label, key=key, width=width)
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

    # ------------------------------------------------------------ link events

    @property
    def station(self) -> GroundStation:
        """The station (link) of the selected vehicle."""
        return self.stations[self.link]

    def targets(self) -> list[tuple[int, int]]:
        """Every vehicle seen, as (link index, system id)."""
        out = []
        for i, station in enumerate(self.stations):
            with station.lock:
                out += [(i, sysid) for sysid in station.fleet.sysids]
        return out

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
        elif isinstance(event, StatusText):
            self._log_status(event)
            if event.severity <= 4 and event.sysid == self.sysid:
                self.notify(event.text, title=event.severity_name.title(),
                            severity="error" if event.severity <= 3 else "warning")
        elif isinstance(event, CommandEvent):
            state = event.state
            if state.done:
                ok = state.ok
                self._log(event.sysid, Text(f"{state.action}: {state.status}", style="green" if ok else "red"))
                self.notify(f"{state.action}: {state.status}", severity="information" if ok else "error")
            elif state.status == "in progress":
                pct = "" if state.progress is None else f" {state.progress} %"
                self._log(event.sysid, Text(f"{state.action}: in progress{pct}", style="cyan"))
        elif isinstance(event, ParamEvent):
            if event.status == FAILED:
                self.notify(f"{event.name}: {event.reason}", title="Parameter", severity="error")
                self._log(event.sysid, Text(f"{event.name}: {event.reason}", style="red"))
            elif event.status == "confirmed":
                self._log(event.sysid, Text(f"{event.name} = {format_value(event.value)} confirmed", style="green"))
        elif isinstance(event, FetchEvent):
            if event.status == FAILED:
                self.notify(f"parameter fetch: {event.reason}", severity="error")
        elif isinstance(event, LinkEvent):
            self.notify(f"link {'up' if event.up else 'down'}: {event.description}",
                        severity="information" if event.up else "warning")

    def _stamp(self, t: float) -> Text:
        """mm:ss.s since the first frame on the link."""
        first = self.station.fleet.link.first_t
        dt = max(0.0, t - (first if first is not None else self._t0))
        return Text(f"{int(dt // 60):02d}:{dt % 60:04.1f}  ", style="dim")

    def _log(self, sysid: int, text: Text) -> None:
        if sysid != self.sysid:
            return
        self.query_one("#log", RichLog).write(self._stamp(self.station.clock()) + text)

    def _log_status(self, entry: StatusText) -> None:
        if entry.sysid != self.sysid:
            return
        line = self._stamp(entry.t)
        line.append(f"{entry.severity_name:<9}", style=SEVERITY_STYLES.get(entry.severity, ""))
        line.append(entry.text, style=SEVERITY_STYLES.get(entry.severity, ""))
        self.query_one("#log", RichLog).write(line)

    # ------------------------------------------------------------ redraw

    @property
    def vehicle(self) -> VehicleState | None:
        return self.station.fleet.vehicles.get(self.sysid) if self.sysid is not None else None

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
        tab = self.query_one(TabbedContent).active
        with self.station.lock:
            v = self.vehicle
            fleet = self.station.fleet
            view = views.overview(v, fleet.link, now, axis=self.axis, signing=self.station.signing,
                                  n_vehicles=sum(len(st.fleet.vehicles) for st in self.stations))
            if len(self.stations) > 1 and v is not None:
                view.title += f" on {self.station.description}"
            data = self._collect(tab, v)
        with self.batch_update():
            self._draw_topbar(v, view, now)
            if tab == "overview":
                self._draw_overview(view, data)
            elif tab == "tracking":
                self._draw_tracking(data)
            elif tab == "params":
                self._draw_params(data)
        self.frames += 1
        self.redraw_s += time.perf_counter() - start

    def _set(self, selector: str, text: Text) -> None:
        """Update a Static only when what it shows changed (an update costs a layout pass)."""
        key = (text.plain, tuple((span.start, span.end, str(span.style)) for span in text.spans))
        if self._shown.get(selector) != key:
            self._shown[selector] = key
            self.query_one(selector, Static).update(text)

    def _plot_points(self, plot_id: str) -> int:
        """Points worth drawing: two per column (braille), 0 while the plot has no size yet."""
        try:
            return 2 * self.query_one(plot_id).size.width
        except NoMatches:
            return 0

    def _collect(self, tab: str, v: VehicleState | None) -> dict:
        """Copy what the visible tab draws out of the model (called with the lock held)."""
        if v is None:
            return {}
        if tab == "overview":
            last, n = v.inertia_history.last, self._plot_points("#inertia-plot")
            return {"inertia": v.inertia_history.columns(PLOT_WINDOW_S, n),
                    "inertia_key": (v.sysid, last[0] if last else None, len(v.inertia_history), n)} if n else {}
        if tab == "tracking":
            last_r, last_m = v.rate_history.last, v.mass_history.last
            n_r, n_m = self._plot_points("#rate-plot"), self._plot_points("#mass-plot")
            if not (n_r and n_m):
                return {}
            return {"rates": v.rate_history.columns(RATE_WINDOW_S, n_r),
                    "rates_key": (v.sysid, self.axis, last_r[0] if last_r else None, n_r),
                    "mass": v.mass_history.columns(PLOT_WINDOW_S, n_m),
                    "mass_key": (v.sysid, last_m[0] if last_m else None, n_m)}
        if tab == "params":
            p = v.params
            return {"rows": p.rows(self._param_filter), "status": p.fetch_status, "received": p.received,
                    "count": p.count, "reason": p.fetch_reason}
        return {}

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
        self._set("#topbar", text)

    def _draw_overview(self, view: views.OverviewView, data: dict) -> None:
        self.query_one("#estimates", Panel).show(render_lines(view.estimates, 6))
        for i in range(5):
            line = view.vehicle[i] if i < len(view.vehicle) else views.Line("", "")
            self._set(f"#veh-{i}", render_lines([line], 8))
        cpu, bat = self.query_one("#cpu-trend", Sparkline), self.query_one("#battery-trend", Sparkline)
        if list(cpu.data or []) != view.cpu_trend:
            cpu.data = list(view.cpu_trend)
        if list(bat.data or []) != view.battery_trend:
            bat.data = list(view.battery_trend)
        self.query_one("#link", Panel).show(render_lines(view.link, 5))
        title = Text("Inertia estimates, kg·m²  ", style="bold")
        for label, style in zip(views.INERTIA_LABELS, J_STYLES):
            title.append(f"── {label} ", style=style)
        self._set("#inertia-title", title)
        if data:
            t, *cols = data["inertia"]
            ylim = limits([y for col in cols[:3] for y in col], floor=0.0, min_span=1e-3)
            self.query_one("#inertia-plot", Plot).show(data["inertia_key"], t, list(zip(cols[:3], J_STYLES)), ylim)

    def _draw_tracking(self, data: dict) -> None:
        axis = self.axis
        title = Text(f"{views.AXIS_NAMES[axis].title()} rate ({AXES[axis]}: next axis), rad/s  ", style="bold")
        for label, style in (("desired", "dim white"), ("reference", "bright_green"), ("measured", "bright_magenta")):
            title.append(f"── {label} ", style=style)
        self._set("#rate-title", title)
        mtitle = Text("Mass estimate, kg  ", style="bold")
        mtitle.append("── mass ", style="bright_cyan")
        mtitle.append("── ±2σ", style="blue")
        self._set("#mass-title", mtitle)
        if not data:
            return
        t, *c = data["rates"]
        shown = [c[axis], c[3 + axis], c[6 + axis]] if c[0] else [[], [], []]
        self.query_one("#rate-plot", Plot).show(
            data["rates_key"], t, list(zip(shown, ("dim white", "bright_green", "bright_magenta"))),
            limits([y for col in shown for y in col], min_span=0.2))
        t, mass, var = data["mass"]
        two_sigma = [2.0 * math.sqrt(x) if x == x and x >= 0 else float("nan") for x in var]
        upper = [m + s for m, s in zip(mass, two_sigma)]
        lower = [m - s for m, s in zip(mass, two_sigma)]
        band = max([s for s in two_sigma[-1:] if s == s] + [0.02 * abs(mass[-1]) if mass else 0.0])
        ylim = limits(list(mass), min_span=4.0 * band)
        self.query_one("#mass-plot", Plot).show(
            data["mass_key"], t, [(upper, "blue"), (lower, "blue"), (mass, "bright_cyan")], ylim)

    def _draw_params(self, data: dict) -> None:
        table = self.query_one("#param-table", DataTable)
        rows = data.get("rows", [])
        wanted = {}
        for row in rows:
            d = row.defn
            rng = f"{d.min:g}..{d.max:g}" if d is not None else ""
            value = Text(format_value(row.value) if row.value is not None else "?",
                         style="" if row.is_default or d is None else "bold")
            status = Text(row.status if not row.reason else f"{row.status}: {row.reason}",
                          style={"pending": "yellow", "confirmed": "green", "failed": "red"}.get(row.status, ""))
            wanted[row.name] = (row.name, value, row.unit, rng, status)
        if list(wanted) != list(self._param_rows):
            cursor = table.cursor_row
            table.clear()
            for name, cells in wanted.items():
                table.add_row(*cells, key=name)
            if rows:
                table.move_cursor(row=min(cursor, len(rows) - 1))
        else:
            for name, cells in wanted.items():
                old = self._param_rows[name]
                for key, new, before in zip(("name", "value", "unit", "range", "status"), cells, old):
                    if str(new) != str(before) or (isinstance(new, Text) and new.style != before.style):
                        table.update_cell(name, key, new)
        self._param_rows = wanted
        status = data.get("status")
        label = f"3 Params {data.get('received', 0)}/{data.get('count') or '?'}" if status == "fetching" else "3 Params"
        if label != self._params_label:
            self._params_label = label
            self.query_one(TabbedContent).get_tab("params").label = label
        self._show_param_help()

    def _selected_param(self) -> str | None:
        table = self.query_one("#param-table", DataTable)
        if table.row_count == 0:
            return None
        try:
            return table.coordinate_to_cell_key((table.cursor_row, 0)).row_key.value
        except Exception:  # noqa: BLE001 - cursor outside the table
            return None

    def _show_param_help(self) -> None:
        name = self._selected_param()
        v = self.vehicle
        text = Text()
        if v is None:
            text.append("waiting for a vehicle")
        elif name is None:
            p = v.params
            text.append("no parameters yet" if p.fetch_status != "failed" else f"fetch failed: {p.fetch_reason}")
            text.append("  (f: fetch)")
        else:
            d = v.params.definition(name)
            text.append(f"{name}: ", style="bold")
            if d is not None:
                text.append(f"{d.description}. Default {format_value(d.default)}{' ' + d.unit if d.unit else ''}")
                if d.choices:
                    text.append("; " + ", ".join(f"{c}={label}" for c, label in d.choices))
            else:
                text.append("not in the ARC parameter table")
        self._set("#param-help", text)

    # ------------------------------------------------------------ actions

    def select_vehicle(self, sysid: int, link: int | None = None) -> None:
        if link is not None:
            self.link = link
        self.sysid = sysid
        self._shown.clear()
        if self._log_sysid != (self.link, sysid):
            self._log_sysid = (self.link, sysid)
            log = self.query_one("#log", RichLog)
            log.clear()
            v = self.station.fleet.vehicles.get(sysid)
            for entry in list(v.messages) if v is not None else []:
                self._log_status(entry)
        self._param_rows = {}
        self.query_one("#param-table", DataTable).clear()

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
        if tab == "params":
            self.query_one("#param-table", DataTable).focus()
        elif tab == "messages":
            self.query_one("#log", RichLog).focus()
        else:
            self.query_one(Tabs).focus()

    @on(TabbedContent.TabActivated)
    def _tab_activated(self, event: TabbedContent.TabActivated) -> None:
        focused = self.focused
        if focused is None or isinstance(focused, Tabs):
            self._focus_pane(event.pane.id or "")

    def action_help(self) -> None:
        self.push_screen(HelpScreen(self.help_groups()))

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

    # parameters tab
    def _params_visible(self) -> bool:
        return self.query_one(TabbedContent).active == "params"

    def check_action(self, action: str, parameters) -> bool | None:
        if action.startswith("param_") and action != "param_filter":
            return self._params_visible()  # the palette still offers fetch, save, load and revert everywhere
        return True

    def action_param_filter(self) -> None:
        self.action_tab("params")
        self.query_one("#param-filter", Input).focus()

    def action_param_table(self) -> None:
        self.query_one("#param-table", DataTable).focus()

    @on(Input.Changed, "#param-filter")
    def _filter_changed(self, event: Input.Changed) -> None:
        self._param_filter = event.value
        self.redraw()

    @on(Input.Submitted, "#param-filter")
    def _filter_done(self, event: Input.Submitted) -> None:
        self.action_param_table()

    @on(DataTable.RowHighlighted, "#param-table")
    def _row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self._show_param_help()

    @on(DataTable.RowSelected, "#param-table")
    def _row_selected(self, event: DataTable.RowSelected) -> None:
        self.action_param_edit()

    def action_param_edit(self) -> None:
        v, name = self.vehicle, self._selected_param()
        if v is None or name is None:
            return
        sysid = v.sysid
        with self.station.lock:
            defn, current = v.params.definition(name), v.params.values.get(name)

        def done(value) -> None:
            if value is None:
                return
            ok, reason = self.station.set_param(sysid, name, value)
            if not ok:
                self.notify(reason, severity="error")

        self.push_screen(ParamEditScreen(name, defn, current), done)

    def action_param_fetch(self) -> None:
        if self.sysid is not None:
            self.station.fetch_params(self.sysid)
            self.notify("fetching parameters")

    def action_param_default(self) -> None:
        v, name = self.vehicle, self._selected_param()
        if v is None or name is None:
            return
        defn = v.params.definition(name)
        if defn is None:
            self.notify(f"{name} has no default in the ARC table", severity="warning")
            return
        ok, reason = self.station.set_param(v.sysid, name, defn.default)
        if not ok:
            self.notify(reason, severity="error")

    def action_param_revert_all(self) -> None:
        v = self.vehicle
        if v is None:
            return
        sysid = v.sysid

        def go(ok) -> None:
            if ok:
                with self.station.lock:
                    sent = self.station.fleet.vehicles[sysid].params.revert_to_defaults(self.station.clock())
                self.notify(f"{len(sent)} parameter(s) sent back to their defaults" if sent else "all at defaults")

        self.push_screen(ConfirmScreen(f"Set every parameter of vehicle {sysid} to its default?"), go)

    def action_param_save(self) -> None:
        v = self.vehicle
        if v is None:
            return

        def go(path) -> None:
            if not path:
                return
            try:
                with self.station.lock:
                    n = v.params.save(path)
            except OSError as e:
                self.notify(f"cannot save {path}: {e}", severity="error")
                return
            self.notify(f"saved {n} parameters to {path}")

        self.push_screen(PathScreen("Save parameters to", f"arc-params-{v.sysid}.parm"), go)

    def action_param_load(self) -> None:
        v = self.vehicle
        if v is None:
            return

        def go(path) -> None:
            if not path:
                return
            try:
                with self.station.lock:
                    sent, refused = v.params.load(path, self.station.clock())
            except (OSError, ValueError) as e:
                self.notify(f"cannot load {path}: {e}", severity="error")
                return
            msg = f"{path}: sent {len(sent)} change(s)"
            if refused:
                msg += f", refused {len(refused)}: " + "; ".join(reason for _, reason in refused[:3])
            self.notify(msg, severity="warning" if refused else "information")

        self.push_screen(PathScreen("Load parameters from", f"arc-params-{v.sysid}.parm"), go)

    async def action_quit(self) -> None:
        self.exit()

    def command_result_text(self) -> str:
        """The latest command of the selected vehicle as shown in the top bar (for tests)."""
        v = self.vehicle
        latest = v.commands.latest() if v is not None else None
        return "" if latest is None else f"{latest.action}: {result_name(latest.result)}"
