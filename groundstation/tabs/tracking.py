"""Tab 2, Tracking: reference vs measured rate of one axis (thesis fig. 5.14 bottom), and the mass
estimate with its 2-sigma band. ``x`` (an app key: it also picks the overview's e_x) cycles the axis."""
from __future__ import annotations

import math

from rich.text import Text
from textual.app import ComposeResult

from groundstation import views
from groundstation.tabs.base import ArcTab
from groundstation.vehicle import AXES, VehicleState
from groundstation.widgets import Plot, TextView, limits

__all__ = ["TrackingTab"]

PLOT_WINDOW_S = 60.0
RATE_WINDOW_S = 8.0
RATE_STYLES = (("desired", "dim white"), ("reference", "bright_green"), ("measured", "bright_magenta"))


class TrackingTab(ArcTab):
    TAB_ID = "tracking"
    TITLE = "2 Tracking"

    def compose(self) -> ComposeResult:
        yield TextView(id="rate-title", classes="plot-title")
        yield Plot(id="rate-plot")
        yield TextView(id="mass-title", classes="plot-title")
        yield Plot(id="mass-plot")

    def collect(self, v: VehicleState | None) -> dict:
        if v is None:
            return {}
        last_r, last_m = v.rate_history.last, v.mass_history.last
        n_r, n_m = self.query_one("#rate-plot", Plot).points(), self.query_one("#mass-plot", Plot).points()
        if not (n_r and n_m):
            return {}
        return {"rates": v.rate_history.columns(RATE_WINDOW_S, n_r),
                "rates_key": (v.sysid, self.gcs.axis, last_r[0] if last_r else None, n_r),
                "mass": v.mass_history.columns(PLOT_WINDOW_S, n_m),
                "mass_key": (v.sysid, last_m[0] if last_m else None, n_m)}

    def draw(self, view: views.OverviewView, data: dict) -> None:
        axis = self.gcs.axis
        title = Text(f"{views.AXIS_NAMES[axis].title()} rate ({AXES[axis]}: next axis), rad/s  ", style="bold")
        for label, style in RATE_STYLES:
            title.append(f"── {label} ", style=style)
        self.query_one("#rate-title", TextView).show(title)
        mtitle = Text("Mass estimate, kg  ", style="bold")
        mtitle.append("── mass ", style="bright_cyan")
        mtitle.append("── ±2σ", style="blue")
        self.query_one("#mass-title", TextView).show(mtitle)
        if not data:
            return
        t, *c = data["rates"]
        shown = [c[axis], c[3 + axis], c[6 + axis]] if c[0] else [[], [], []]
        self.query_one("#rate-plot", Plot).show(
            data["rates_key"], t, list(zip(shown, (style for _, style in RATE_STYLES))),
            limits([y for col in shown for y in col], min_span=0.2))
        t, mass, var = data["mass"]
        two_sigma = [2.0 * math.sqrt(x) if x == x and x >= 0 else float("nan") for x in var]
        upper = [m + s for m, s in zip(mass, two_sigma)]
        lower = [m - s for m, s in zip(mass, two_sigma)]
        band = max([s for s in two_sigma[-1:] if s == s] + [0.02 * abs(mass[-1]) if mass else 0.0])
        ylim = limits(list(mass), min_span=4.0 * band)
        self.query_one("#mass-plot", Plot).show(
            data["mass_key"], t, [(upper, "blue"), (lower, "blue"), (mass, "bright_cyan")], ylim)
