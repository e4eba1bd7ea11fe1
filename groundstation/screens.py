"""Modal screens of the ground-station TUI: help, confirm, argument prompt, choice, parameter edit, file path."""
from __future__ import annotations

from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.validation import Function, Integer, Number, ValidationResult, Validator
from textual.widgets import Input, Label, OptionList, Static
from textual.widgets.option_list import Option

from groundstation.commands import Arg
from protocol.param_client import format_value
from protocol.params import ParamDef, validate

__all__ = ["ChoiceScreen", "ConfirmScreen", "HelpScreen", "ParamEditScreen", "PathScreen", "PromptScreen"]

MODAL_CSS = """
ArcModal { align: center middle; }
ArcModal #dialog {
    width: 66; max-width: 100%; height: auto; max-height: 100%;
    border: round $accent; background: $surface; padding: 0 1;
}
ArcModal .title { text-style: bold; }
ArcModal .hint { color: $text-muted; }
ArcModal .error { color: $error; }
ArcModal Input { margin: 0; }
ArcModal OptionList { height: auto; max-height: 8; }
"""


class ArcModal(ModalScreen):
    SCOPED_CSS = False
    DEFAULT_CSS = MODAL_CSS
    BINDINGS = [Binding("escape", "cancel", "Cancel")]

    def action_cancel(self) -> None:
        self.dismiss(None)

    def on_mount(self) -> None:
        # An app started with blink=False (snapshot tests) freezes the cursor of the dialogs too:
        # a blinking cursor made the dialog snapshots depend on the moment they were taken.
        if not getattr(self.app, "blink", True):
            for widget in self.query(Input):
                widget.cursor_blink = False


class ConfirmScreen(ArcModal):
    """Ask yes/no; dismisses True or None."""

    BINDINGS = [Binding("y", "yes", "Yes"), Binding("n", "cancel", "No"), Binding("escape", "cancel", "No"),
                Binding("enter", "yes", "Yes", show=False)]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Label(self.question, classes="title")
            yield Label("y / Enter: yes    n / Esc: no", classes="hint")

    def action_yes(self) -> None:
        self.dismiss(True)


class _ValidatedModal(ArcModal):
    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        result = event.validation_result
        if result is not None and not result.is_valid:
            self.query_one("#error", Label).update(result.failure_descriptions[0])
            return
        self.accept(event.value)

    def on_input_changed(self, event: Input.Changed) -> None:
        result = event.validation_result
        text = "" if result is None or result.is_valid else result.failure_descriptions[0]
        self.query_one("#error", Label).update(text)

    def accept(self, text: str) -> None:
        raise NotImplementedError


class PromptScreen(_ValidatedModal):
    """Ask for one number of an action (:class:`~groundstation.commands.Arg`); dismisses the float or None."""

    def __init__(self, title: str, arg: Arg) -> None:
        super().__init__()
        self.title_text = title
        self.arg = arg

    def compose(self) -> ComposeResult:
        arg = self.arg
        with Vertical(id="dialog"):
            yield Label(self.title_text, classes="title")
            yield Label(f"{arg.name} [{arg.min:g}, {arg.max:g}] {arg.unit}".rstrip(), classes="hint")
            default = "" if arg.default is None else format(arg.default, "g")
            yield Input(default, id="value", validators=[Number(minimum=arg.min, maximum=arg.max)],
                        select_on_focus=True)
            yield Label("", id="error", classes="error")
            yield Label("Enter: send    Esc: cancel", classes="hint")

    def accept(self, text: str) -> None:
        self.dismiss(self.arg.parse(text))


class ChoiceScreen(ArcModal):
    """Pick one of ``choices`` ((value, label)); dismisses the value or None."""

    def __init__(self, title: str, choices, current=None) -> None:
        super().__init__()
        self.title_text = title
        self.choices = tuple(choices)
        self.current = current

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Label(self.title_text, classes="title")
            options = [Option(f"{v}  {label}" + ("  (now)" if v == self.current else ""), id=str(v))
                       for v, label in self.choices]
            yield OptionList(*options, id="choices")
            yield Label("↑↓ choose    Enter: set    Esc: cancel", classes="hint")

    def on_mount(self) -> None:
        values = [v for v, _ in self.choices]
        if self.current in values:
            self.query_one(OptionList).highlighted = values.index(self.current)

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        self.dismiss(int(event.option.id))


class _TableValidator(Validator):
    def __init__(self, name: str) -> None:
        super().__init__()
        self.param = name

    def validate(self, value: str) -> ValidationResult:
        try:
            number = float(value)
        except ValueError:
            return self.failure(f"{value!r} is not a number")
        ok, _code, reason = validate(self.param, number)
        return self.success() if ok else self.failure(reason)


class ParamEditScreen(_ValidatedModal):
    """Edit one parameter with the table's validation; dismisses the new value (float) or None."""

    def __init__(self, name: str, defn: ParamDef | None, current) -> None:
        super().__init__()
        self.param = name
        self.defn = defn
        self.current = current

    def compose(self) -> ComposeResult:
        d = self.defn
        current = "?" if self.current is None else format_value(self.current)
        with Vertical(id="dialog"):
            yield Label(f"{self.param} = {current}", classes="title")
            if d is not None:
                yield Label(d.description)
                unit = f" {d.unit}" if d.unit else ""
                yield Label(f"{d.type}  range [{d.min:g}, {d.max:g}]{unit}  default {format_value(d.default)}",
                            classes="hint")
                if d.choices:
                    yield Label("  ".join(f"{v}={label}" for v, label in d.choices), classes="hint")
                validators: list[Validator] = [Integer(minimum=int(d.min), maximum=int(d.max))] if d.type == "INT32" \
                    else [Number(minimum=d.min, maximum=d.max)]
                validators.append(_TableValidator(self.param))
            else:
                yield Label("not in the ARC parameter table: sent as typed", classes="hint")
                validators = [Function(lambda s: _is_number(s), "not a number")]
            yield Input(current if self.current is not None else "", id="value", validators=validators,
                        select_on_focus=True)
            yield Label("", id="error", classes="error")
            yield Label("Enter: send PARAM_SET    Esc: cancel", classes="hint")

    def accept(self, text: str) -> None:
        self.dismiss(float(text))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


class PathScreen(ArcModal):
    """Ask for a file path; dismisses the text or None."""

    def __init__(self, title: str, default: str) -> None:
        super().__init__()
        self.title_text = title
        self.default = default

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Label(self.title_text, classes="title")
            yield Input(self.default, id="path", select_on_focus=False)
            yield Label("Enter: ok    Esc: cancel", classes="hint")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        if event.value.strip():
            self.dismiss(event.value.strip())


class HelpScreen(ArcModal):
    """Every key of the app, grouped; built from the bindings themselves."""

    DEFAULT_CSS = MODAL_CSS + """
    HelpScreen #dialog { width: 80; height: 100%; }
    HelpScreen VerticalScroll { height: 1fr; }
    """
    BINDINGS = [Binding("escape,q,question_mark,f1", "cancel", "Close")]

    def __init__(self, groups: list[tuple[str, list[tuple[str, str]]]]) -> None:
        super().__init__()
        self.groups = groups

    def compose(self) -> ComposeResult:
        table = Table.grid(padding=(0, 2))
        table.add_column(style="bold cyan", no_wrap=True)
        table.add_column()
        for title, rows in self.groups:
            table.add_row(Text(title, style="bold underline"), "")
            for keys, description in rows:
                table.add_row(keys, description)
            table.add_row("", "")
        with Vertical(id="dialog"):
            yield Label("ARC ground station: keys", classes="title")
            with VerticalScroll():
                yield Static(table, id="help-table")
            yield Label("↑↓ scroll    Esc / q / ?: close", classes="hint")
