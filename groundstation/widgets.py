"""Display widgets shared by the ground station's tabs: text that repaints only when it changes,
bordered panels of :class:`~groundstation.views.Line` rows, and braille line plots."""
from __future__ import annotations

import math

from rich.text import Text
from textual.widgets import Static
from textual_plot import HiResMode, NumericAxisFormatter, PlotWidget

from groundstation import views

__all__ = ["CompactFormatter", "LEVEL_STYLES", "Panel", "Plot", "TextView", "limits", "render_lines"]

LEVEL_STYLES = {"ok": "green", "warn": "yellow", "alert": "bold black on yellow", "bad": "bold red",
                "info": "bold blue", "dim": "dim", "": ""}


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

    def points(self) -> int:
        """Points worth drawing: two per column (braille), 0 while the plot has no size yet."""
        return 2 * self.size.width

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


class TextView(Static):
    """A Static that only repaints when the text it is given changes (an update costs a layout pass)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__("", *args, **kwargs)
        self._shown = None

    def show(self, text: Text) -> None:
        key = (text.plain, tuple((s.start, s.end, str(s.style)) for s in text.spans))
        if key != self._shown:
            self._shown = key
            self.update(text)


class Panel(TextView):
    """A bordered text panel (its border title set once) that only repaints when its text changes."""

    def __init__(self, title: str, **kwargs) -> None:
        super().__init__(**kwargs)
        self.border_title = title
