"""Tab 4, Messages: the selected vehicle's STATUSTEXT, command results and parameter echoes,
stamped with the time since the link's first frame."""
from __future__ import annotations

from rich.text import Text
from textual.app import ComposeResult
from textual.widgets import RichLog

from groundstation.autopilot import APPLIED, REFUSED, ApplyEvent
from groundstation.commands import CommandEvent
from groundstation.params import FAILED, ParamEvent
from groundstation.tabs.base import ArcTab
from groundstation.vehicle import StatusText
from protocol.param_client import format_value

__all__ = ["MessagesTab", "SEVERITY_STYLES"]

SEVERITY_STYLES = {0: "bold white on red", 1: "bold red", 2: "bold red", 3: "red", 4: "yellow", 5: "cyan", 6: "", 7: "dim"}


class MessagesTab(ArcTab):
    TAB_ID = "messages"
    TITLE = "4 Messages"
    TAB_CSS = """
    #log { height: 1fr; }
    """

    def __init__(self) -> None:
        super().__init__()
        self._shown: tuple[int, int] | None = None  # (link, sysid) whose messages the log holds

    def compose(self) -> ComposeResult:
        yield RichLog(id="log", wrap=True, markup=False, max_lines=2000)

    def focus_content(self) -> bool:
        self.query_one("#log", RichLog).focus()
        return True

    def vehicle_selected(self) -> None:
        """Show the messages of the newly selected vehicle (those it sent so far, then new ones)."""
        gcs = self.gcs
        if self._shown == (gcs.link, gcs.sysid):
            return
        self._shown = (gcs.link, gcs.sysid)
        self.query_one("#log", RichLog).clear()
        v = gcs.vehicle
        for entry in list(v.messages) if v is not None else []:
            self.status(entry)

    def record(self, event) -> None:
        """Log a discrete event from the selected vehicle's link (the others are ignored)."""
        if isinstance(event, StatusText):
            self.status(event)
        elif isinstance(event, CommandEvent):
            state = event.state
            if state.done:
                self.write(event.sysid, Text(f"{state.action}: {state.status}", style="green" if state.ok else "red"))
            elif state.status == "in progress":
                pct = "" if state.progress is None else f" {state.progress} %"
                self.write(event.sysid, Text(f"{state.action}: in progress{pct}", style="cyan"))
        elif isinstance(event, ApplyEvent):
            if event.status in (APPLIED, REFUSED):
                back = "" if event.value is None else f" = {format_value(event.value)}"
                why = f": {event.reason}" if event.reason else ""
                self.write(event.sysid, Text(f"autopilot {event.name}{back} {event.status}{why}",
                                             style="green" if event.status == APPLIED else "red"))
        elif isinstance(event, ParamEvent):
            if event.status == FAILED:
                self.write(event.sysid, Text(f"{event.name}: {event.reason}", style="red"))
            elif event.status == "confirmed":
                self.write(event.sysid, Text(f"{event.name} = {format_value(event.value)} confirmed", style="green"))

    def stamp(self, t: float) -> Text:
        """mm:ss.s since the first frame on the link."""
        gcs = self.gcs
        first = gcs.station.fleet.link.first_t
        dt = max(0.0, t - (first if first is not None else gcs.t0))
        return Text(f"{int(dt // 60):02d}:{dt % 60:04.1f}  ", style="dim")

    def write(self, sysid: int, text: Text) -> None:
        """One line about vehicle ``sysid``, stamped now; nothing when another vehicle is selected."""
        if sysid != self.gcs.sysid:
            return
        self.query_one("#log", RichLog).write(self.stamp(self.gcs.station.clock()) + text)

    def status(self, entry: StatusText) -> None:
        if entry.sysid != self.gcs.sysid:
            return
        line = self.stamp(entry.t)
        line.append(f"{entry.severity_name:<9}", style=SEVERITY_STYLES.get(entry.severity, ""))
        line.append(entry.text, style=SEVERITY_STYLES.get(entry.severity, ""))
        self.query_one("#log", RichLog).write(line)
