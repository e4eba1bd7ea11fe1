"""Tab 3, Params: the vehicle's parameters in a table keyed by name; filter, edit with the table's
validation (the row stays pending until the vehicle echoes it), defaults, files."""
from __future__ import annotations

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.widgets import DataTable, Input, TabbedContent

from groundstation import views
from groundstation.screens import ConfirmScreen, ParamEditScreen, PathScreen
from groundstation.tabs.base import ArcTab, key_label
from groundstation.vehicle import VehicleState
from groundstation.widgets import TextView
from protocol.param_client import format_value

__all__ = ["FILTER_BINDING", "ParamsTab"]

FILTER_BINDING = Binding("slash", "param_filter", "Filter", key_display="/", tooltip="Filter parameters by name",
                         show=False)
"""Bound by the app: ``/`` opens the filter from every tab."""
COLUMNS = (("name", "name", 16), ("value", "value", 10), ("unit", "unit", 10), ("range", "range", 12),
           ("status", "status", 19))
STATUS_STYLES = {"pending": "yellow", "confirmed": "green", "failed": "red"}


class ParamsTab(ArcTab):
    TAB_ID = "params"
    TITLE = "3 Params"
    TAB_CSS = """
    #param-filter { height: 1; border: none; padding: 0 1; margin: 0; }
    #param-table { height: 1fr; }
    #param-help { height: 2; padding: 0 1; color: $text-muted; }
    """
    BINDINGS = [
        Binding("e", "param_edit", "Edit", tooltip="Edit the selected parameter"),
        Binding("f", "param_fetch", "Fetch", tooltip="Fetch the parameter list again"),
        Binding("D", "param_default", "Default", tooltip="Set the selected parameter to its default"),
        Binding("R", "param_revert_all", "Revert all", tooltip="Revert all parameters to defaults (asks first)"),
        Binding("ctrl+s", "param_save", "Save", tooltip="Save parameters to a file (MAVProxy format)"),
        Binding("ctrl+o", "param_load", "Load", tooltip="Load parameters from a file and send the changes"),
        Binding("escape", "param_table", "Leave the filter", show=False),
    ]

    def __init__(self) -> None:
        super().__init__()
        self._rows: dict[str, tuple] = {}
        self._filter = ""
        self._label = ""

    def compose(self) -> ComposeResult:
        yield Input(placeholder="/ filter by name", id="param-filter")
        yield DataTable(id="param-table", cursor_type="row", zebra_stripes=True)
        yield TextView(id="param-help")

    def on_mount(self) -> None:
        table = self.query_one("#param-table", DataTable)
        for key, label, width in COLUMNS:
            table.add_column(label, key=key, width=width)

    # ------------------------------------------------------------ the tab's part of the app

    def focus_content(self) -> bool:
        self.query_one("#param-table", DataTable).focus()
        return True

    def vehicle_selected(self) -> None:
        self._rows = {}
        self.query_one("#param-table", DataTable).clear()

    def help_group(self) -> tuple[str, list[tuple[str, str]]]:
        rows = [(key_label(b), b.tooltip or b.description) for b in (FILTER_BINDING, *self.BINDINGS)]
        rows[1:1] = [("↑↓ PgUp PgDn", "Move in the parameter list"),
                     ("Enter", "Edit the selected parameter (mouse: click the row twice)")]
        return "Parameters tab (3)", rows

    def palette_commands(self):
        return [
            ("Fetch parameters", "Request the full parameter list again", self.action_param_fetch),
            ("Save parameters", "Write the parameters to a MAVProxy-format file", self.action_param_save),
            ("Load parameters", "Read a parameter file and send its values", self.action_param_load),
            ("Revert parameters to defaults", "Set every parameter to its default", self.action_param_revert_all),
        ]

    def collect(self, v: VehicleState | None) -> dict:
        if v is None:
            return {}
        p = v.params
        return {"rows": p.rows(self._filter), "status": p.fetch_status, "received": p.received,
                "count": p.count, "reason": p.fetch_reason}

    # ------------------------------------------------------------ drawing

    def draw(self, view: views.OverviewView, data: dict) -> None:
        table = self.query_one("#param-table", DataTable)
        rows = data.get("rows", [])
        wanted = {}
        for row in rows:
            d = row.defn
            rng = f"{d.min:g}..{d.max:g}" if d is not None else ""
            value = Text(format_value(row.value) if row.value is not None else "?",
                         style="" if row.is_default or d is None else "bold")
            status = Text(row.status if not row.reason else f"{row.status}: {row.reason}",
                          style=STATUS_STYLES.get(row.status, ""))
            wanted[row.name] = (row.name, value, row.unit, rng, status)
        if list(wanted) != list(self._rows):
            cursor = table.cursor_row
            table.clear()
            for name, cells in wanted.items():
                table.add_row(*cells, key=name)
            if rows:
                table.move_cursor(row=min(cursor, len(rows) - 1))
        else:
            for name, cells in wanted.items():
                old = self._rows[name]
                for (key, _, _), new, before in zip(COLUMNS, cells, old):
                    if str(new) != str(before) or (isinstance(new, Text) and new.style != before.style):
                        table.update_cell(name, key, new)
        self._rows = wanted
        status = data.get("status")
        label = f"3 Params {data.get('received', 0)}/{data.get('count') or '?'}" if status == "fetching" else "3 Params"
        if label != self._label:
            self._label = label
            self.gcs.query_one(TabbedContent).get_tab(self.TAB_ID).label = label
        self._show_help()

    def selected(self) -> str | None:
        """The name of the parameter under the cursor, or None."""
        table = self.query_one("#param-table", DataTable)
        if table.row_count == 0:
            return None
        try:
            return table.coordinate_to_cell_key((table.cursor_row, 0)).row_key.value
        except Exception:  # noqa: BLE001 - cursor outside the table
            return None

    def _show_help(self) -> None:
        name = self.selected()
        v = self.gcs.vehicle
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
        self.query_one("#param-help", TextView).show(text)

    # ------------------------------------------------------------ filter and table

    def focus_filter(self) -> None:
        self.query_one("#param-filter", Input).focus()

    def action_param_table(self) -> None:
        self.query_one("#param-table", DataTable).focus()

    @on(Input.Changed, "#param-filter")
    def _filter_changed(self, event: Input.Changed) -> None:
        self._filter = event.value
        self.gcs.redraw()

    @on(Input.Submitted, "#param-filter")
    def _filter_done(self, event: Input.Submitted) -> None:
        self.action_param_table()

    @on(DataTable.RowHighlighted, "#param-table")
    def _row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self._show_help()

    @on(DataTable.RowSelected, "#param-table")
    def _row_selected(self, event: DataTable.RowSelected) -> None:
        self.action_param_edit()

    # ------------------------------------------------------------ actions

    def action_param_edit(self) -> None:
        gcs = self.gcs
        v, name = gcs.vehicle, self.selected()
        if v is None or name is None:
            return
        sysid, station = v.sysid, gcs.station
        with station.lock:
            defn, current = v.params.definition(name), v.params.values.get(name)

        def done(value) -> None:
            if value is None:
                return
            ok, reason = station.set_param(sysid, name, value)
            if not ok:
                gcs.notify(reason, severity="error")

        gcs.push_screen(ParamEditScreen(name, defn, current), done)

    def action_param_fetch(self) -> None:
        gcs = self.gcs
        if gcs.sysid is not None:
            gcs.station.fetch_params(gcs.sysid)
            gcs.notify("fetching parameters")

    def action_param_default(self) -> None:
        gcs = self.gcs
        v, name = gcs.vehicle, self.selected()
        if v is None or name is None:
            return
        defn = v.params.definition(name)
        if defn is None:
            gcs.notify(f"{name} has no default in the ARC table", severity="warning")
            return
        ok, reason = gcs.station.set_param(v.sysid, name, defn.default)
        if not ok:
            gcs.notify(reason, severity="error")

    def action_param_revert_all(self) -> None:
        gcs = self.gcs
        v = gcs.vehicle
        if v is None:
            return
        sysid, station = v.sysid, gcs.station

        def go(ok) -> None:
            if ok:
                with station.lock:
                    sent = station.fleet.vehicles[sysid].params.revert_to_defaults(station.clock())
                gcs.notify(f"{len(sent)} parameter(s) sent back to their defaults" if sent else "all at defaults")

        gcs.push_screen(ConfirmScreen(f"Set every parameter of vehicle {sysid} to its default?"), go)

    def action_param_save(self) -> None:
        gcs = self.gcs
        v = gcs.vehicle
        if v is None:
            return
        station = gcs.station

        def go(path) -> None:
            if not path:
                return
            try:
                with station.lock:
                    n = v.params.save(path)
            except OSError as e:
                gcs.notify(f"cannot save {path}: {e}", severity="error")
                return
            gcs.notify(f"saved {n} parameters to {path}")

        gcs.push_screen(PathScreen("Save parameters to", f"arc-params-{v.sysid}.parm"), go)

    def action_param_load(self) -> None:
        gcs = self.gcs
        v = gcs.vehicle
        if v is None:
            return
        station = gcs.station

        def go(path) -> None:
            if not path:
                return
            try:
                with station.lock:
                    sent, refused = v.params.load(path, station.clock())
            except (OSError, ValueError) as e:
                gcs.notify(f"cannot load {path}: {e}", severity="error")
                return
            msg = f"{path}: sent {len(sent)} change(s)"
            if refused:
                msg += f", refused {len(refused)}: " + "; ".join(reason for _, reason in refused[:3])
            gcs.notify(msg, severity="warning" if refused else "information")

        gcs.push_screen(PathScreen("Load parameters from", f"arc-params-{v.sysid}.parm"), go)
