"""Tab 1, Overview: the estimates, the vehicle, the link, and the inertia estimates over time."""
from __future__ import annotations

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Sparkline

from groundstation import views
from groundstation.tabs.base import ArcTab
from groundstation.vehicle import VehicleState
from groundstation.widgets import Panel, Plot, TextView, limits, render_lines

__all__ = ["OverviewTab"]

PLOT_WINDOW_S = 60.0
J_STYLES = ("bright_red", "bright_green", "bright_cyan")


class OverviewTab(ArcTab):
    TAB_ID = "overview"
    TITLE = "1 Overview"
    TAB_CSS = """
    #overview-top { height: 11; }
    #estimates { width: 1fr; }
    #right { width: 1fr; }
    #vehicle-box { border: round $secondary; border-title-color: $accent; padding: 0 1; height: 7; }
    #vehicle-box Horizontal { height: 1; }
    #vehicle-box Static.row { width: 1fr; }
    #vehicle-box Sparkline { width: 8; height: 1; margin-left: 1; }
    #link { height: 4; }
    #inertia-status { height: 1; padding: 0 1; display: none; }
    """

    def compose(self) -> ComposeResult:
        with Horizontal(id="overview-top"):
            yield Panel("Estimates", id="estimates")
            with Vertical(id="right"):
                with Vertical(id="vehicle-box") as box:
                    box.border_title = "Vehicle"
                    for i in range(5):
                        with Horizontal():
                            yield TextView(id=f"veh-{i}", classes="row")
                            if i == 2:
                                yield Sparkline([], id="cpu-trend")
                            elif i == 3:
                                yield Sparkline([], id="battery-trend")
                yield Panel("Link", id="link")
        yield TextView(id="inertia-status")
        yield TextView(id="inertia-title", classes="plot-title")
        yield Plot(id="inertia-plot")

    def collect(self, v: VehicleState | None) -> dict:
        if v is None:
            return {}
        last, n = v.inertia_history.last, self.query_one("#inertia-plot", Plot).points()
        if not n:
            return {}
        return {"inertia": v.inertia_history.columns(PLOT_WINDOW_S, n),
                "inertia_key": (v.sysid, last[0] if last else None, len(v.inertia_history), n)}

    def draw(self, view: views.OverviewView, data: dict) -> None:
        self.query_one("#estimates", Panel).show(render_lines(view.estimates, 6))
        for i in range(5):
            line = view.vehicle[i] if i < len(view.vehicle) else views.Line("", "")
            self.query_one(f"#veh-{i}", TextView).show(render_lines([line], 8))
        cpu, bat = self.query_one("#cpu-trend", Sparkline), self.query_one("#battery-trend", Sparkline)
        if list(cpu.data or []) != view.cpu_trend:
            cpu.data = list(view.cpu_trend)
        if list(bat.data or []) != view.battery_trend:
            bat.data = list(view.battery_trend)
        self.query_one("#link", Panel).show(render_lines(view.link, 5))
        status = self.query_one("#inertia-status", TextView)
        status.display = view.inertia_status is not None
        if view.inertia_status is not None:
            status.show(render_lines([view.inertia_status], 0))
        title = Text("Inertia estimates, kg·m²  ", style="bold")
        for label, style in zip(views.INERTIA_LABELS, J_STYLES):
            title.append(f"── {label} ", style=style)
        self.query_one("#inertia-title", TextView).show(title)
        if data:
            t, *cols = data["inertia"]
            ylim = limits([y for col in cols[:3] for y in col], floor=0.0, min_span=1e-3)
            self.query_one("#inertia-plot", Plot).show(data["inertia_key"], t, list(zip(cols[:3], J_STYLES)), ylim)
