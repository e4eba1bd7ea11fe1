"""Tab 5, Autopilot: a stock autopilot's rate gains beside ARC's suggestion, and applying it.

The observer (``arc-onboard --observe px4|ardupilot``) reports the autopilot's current rate
gains, ARC's suggestion and the predicted rate-loop figures of both; this tab shows them side
by side (:mod:`groundstation.autopilot`) and, on ``g`` or the Apply button, sends the suggestion
to the autopilot after a confirmation: only while the vehicle is known to be landed, unless the
in-flight override is ticked (``o``). Each value is read back and shown; a refused one says why.
"""
from __future__ import annotations

from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.widgets import Button, Checkbox, Static

from groundstation import views
from groundstation.autopilot import APPLIED, REFUSED, ApplyPlan, axis_table, gain_table
from groundstation.screens import ConfirmScreen
from groundstation.tabs.base import ArcTab, key_label
from groundstation.vehicle import VehicleState
from groundstation.widgets import TextView

__all__ = ["AutopilotTab"]

NO_REPORT = "No observer report yet: arc-onboard --observe px4|ardupilot beside the autopilot sends it."


def _status_style(status: str) -> str:
    if status.startswith(APPLIED):
        return "green"
    if status.startswith(REFUSED):
        return "bold red"
    return "cyan" if status else ""


def _diff_style(diff: str) -> str:
    return "" if diff in ("-", "+0.0%", "-0.0%") else "yellow"


class AutopilotTab(ArcTab):
    TAB_ID = "autopilot"
    TITLE = "5 Autopilot"
    TAB_CSS = """
    #ap-title { height: 2; padding: 0 1; }
    #ap-gains-box { height: 1fr; }
    #ap-gains { height: auto; padding: 0 1; }
    #ap-axes { height: auto; padding: 0 1; margin-top: 1; }
    #ap-controls { height: 1; margin-top: 1; padding: 0 1; }
    #ap-controls Button { width: auto; margin-right: 2; }
    #ap-controls Checkbox { width: auto; }
    """
    BINDINGS = [
        Binding("g", "apply", "Apply suggestion", tooltip="Apply ARC's suggestion to the autopilot (asks first)"),
        Binding("o", "override", "In-flight override", tooltip="Allow applying while not known to be landed"),
    ]

    def __init__(self) -> None:
        super().__init__()
        self._shown: tuple | None = None

    def compose(self) -> ComposeResult:
        yield TextView(id="ap-title")
        with VerticalScroll(id="ap-gains-box", can_focus=False):  # a long set scrolls (mouse wheel)
            yield Static(id="ap-gains")
        yield Static(id="ap-axes")
        with Horizontal(id="ap-controls"):
            yield Button("Apply suggestion (g)", id="ap-apply", variant="primary", compact=True)
            yield Checkbox("apply in flight (override, o)", id="ap-override", compact=True)

    # ------------------------------------------------------------ the tab's part of the app

    def focus_content(self) -> bool:
        self.query_one("#ap-apply", Button).focus()
        return True

    def help_group(self) -> tuple[str, list[tuple[str, str]]]:
        return ("Autopilot tab", [(key_label(b), b.tooltip or b.description) for b in self.BINDINGS])

    def palette_commands(self):
        return [("Apply ARC's suggestion to the autopilot", "PARAM_SET of the suggested rate gains (asks first)",
                 self.action_apply)]

    def vehicle_selected(self) -> None:
        self._shown = None

    def _observed(self):
        """The observed autopilot for the selected vehicle (or the first one reported)."""
        fleet = self.gcs.station.fleet
        return fleet.autopilot(self.gcs.sysid) or fleet.autopilot()

    def collect(self, v: VehicleState | None) -> dict:
        ap = self._observed()
        if ap is None:
            return {}
        landed, how = ap.landed(self.gcs.station.clock())
        return {"title": ap.description, "observer": "%d/%d" % ap.observer, "landed": landed, "how": how, "complete": ap.complete,
                "count": ap.count, "have": len(ap.gains), "gains": gain_table(ap), "axes": axis_table(ap),
                "problem": ap.problem}

    def draw(self, view: views.OverviewView, data: dict) -> None:
        key = tuple((k, str(v)) for k, v in sorted(data.items()))
        if key == self._shown:
            return
        self._shown = key
        title = self.query_one("#ap-title", TextView)
        if not data:
            title.show(Text(NO_REPORT, style="yellow"))
            self.query_one("#ap-gains", Static).update("")
            self.query_one("#ap-axes", Static).update("")
            return
        text = Text(no_wrap=True, overflow="ellipsis")
        text.append(data["title"], style="bold")
        text.append(" · ")
        text.append("landed" if data["landed"] else "not landed", style="green" if data["landed"] else "bold yellow")
        text.append(f" ({data['how']})", style="dim")
        text.append("\n")
        if not data["complete"]:
            text.append(f"report incomplete: {data['have']} of {data['count'] or '?'} parameters", style="yellow")
        elif data["problem"]:
            text.append(data["problem"], style="red")
        else:
            offered = sum(1 for r in data["gains"][1:] if r[3] != "-")
            text.append(f"{data['count']} rate parameters from the observer {data['observer']}, "
                        f"{offered} with a suggestion", style="dim")
        title.show(text)
        self.query_one("#ap-gains", Static).update(self._gains(data["gains"]))
        self.query_one("#ap-axes", Static).update(self._axes(data["axes"]))

    @staticmethod
    def _gains(rows) -> Table:
        table = Table(box=None, padding=(0, 1), pad_edge=False, header_style="bold", expand=False)
        last = len(rows[0]) - 1
        for i, head in enumerate(rows[0]):  # every column keeps its width; the status is cut if it must be
            table.add_column(head, justify="right" if 2 <= i <= 5 else "left", no_wrap=True, overflow="ellipsis",
                             min_width=None if i == last else max(len(r[i]) for r in rows))
        for name, axis, cur, sug, diff, back, status in rows[1:]:
            table.add_row(name, axis, cur, Text(sug, style="bold" if sug != "-" else "dim"),
                          Text(diff, style=_diff_style(diff)), back, Text(status, style=_status_style(status)))
        return table

    @staticmethod
    def _axes(rows) -> Table:
        table = Table(box=None, padding=(0, 1), pad_edge=False, header_style="bold", expand=False,
                      title="Predicted rate loop, current -> suggested", title_justify="left", title_style="bold")
        for head in rows[0]:
            table.add_column(head, no_wrap=True, overflow="ellipsis")
        for axis, rise, overshoot, margin, note in rows[1:]:
            table.add_row(axis, rise, overshoot, margin, Text(note, style="yellow" if note else ""))
        return table

    # ------------------------------------------------------------ apply

    @property
    def override(self) -> bool:
        return self.query_one("#ap-override", Checkbox).value

    def action_override(self) -> None:
        box = self.query_one("#ap-override", Checkbox)
        box.value = not box.value

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "ap-apply":
            event.stop()
            self.action_apply()

    def _plan(self) -> tuple[object, ApplyPlan]:
        ap = self._observed()
        sysid = None if ap is None else ap.target_system
        return ap, self.gcs.station.autopilot_plan(sysid, in_flight=self.override)

    def action_apply(self) -> None:
        ap, plan = self._plan()
        if plan.refused:
            hint = ": tick the in-flight override (o) to apply anyway" if plan.sets and "landed" in plan.refused else ""
            self.gcs.notify(f"not applied: {plan.refused}{hint}", title="Autopilot", severity="error")
            return
        changes = "\n".join(f"  {s.name:<16} {'-' if s.current is None else format(s.current, '.4g'):>8} -> "
                            f"{s.value:.4g}" for s in plan.sets)
        where = "" if plan.landed == "on ground" else f" (landed state: {plan.landed})"
        question = f"Send {len(plan.sets)} change(s) to {ap.description}{where}?\n{changes}"
        self.gcs.push_screen(ConfirmScreen(question), lambda ok: ok and self._confirmed(plan))

    def _confirmed(self, asked: ApplyPlan) -> None:
        ap, plan = self._plan()  # the vehicle may have taken off while the question was open
        if plan.refused or [s.name for s in plan.sets] != [s.name for s in asked.sets]:
            self.gcs.notify(f"not applied: {plan.refused or 'the suggestion changed: look again'}",
                            title="Autopilot", severity="error")
            return
        sent = self.gcs.station.apply_autopilot(asked, ap.target_system)
        self.gcs.notify(f"{len(sent)} PARAM_SET sent to {ap.description}, reading back", title="Autopilot")
