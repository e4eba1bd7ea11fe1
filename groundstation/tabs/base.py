"""What every tab of the ground station provides to the app."""
from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from textual.binding import Binding
from textual.widgets import TabPane

from groundstation import views
from groundstation.vehicle import VehicleState

if TYPE_CHECKING:
    from groundstation.app import ArcGcsApp

__all__ = ["ArcTab", "key_label"]


def key_label(b: Binding) -> str:
    """The key of a binding as the help screen shows it: ``?``, ``/``, ``ctrl+s``."""
    return b.key_display or b.key.replace("question_mark", "?").replace("slash", "/")


class ArcTab(TabPane):
    """One tab: ``TAB_ID`` and ``TITLE`` name it, ``TAB_CSS`` lays it out (added to the app's CSS),
    ``BINDINGS`` are its keys (active while the focus is inside it).

    On every redraw of the visible tab the app calls :meth:`collect` with the station's lock
    held (copy what is drawn, nothing else) and then :meth:`draw` without it."""

    TAB_ID = ""
    TITLE = ""
    TAB_CSS = ""

    def __init__(self) -> None:
        super().__init__(self.TITLE, id=self.TAB_ID)

    @property
    def gcs(self) -> ArcGcsApp:
        return self.app  # type: ignore[return-value]

    def collect(self, v: VehicleState | None) -> dict:
        """Copy what :meth:`draw` needs out of the model (called with the station's lock held)."""
        return {}

    def draw(self, view: views.OverviewView, data: dict) -> None:
        """Show ``data`` (from :meth:`collect`); ``view`` is what the overview and the top bar show."""

    def focus_content(self) -> bool:
        """Focus the widget the user works in on this tab; False when there is none."""
        return False

    def vehicle_selected(self) -> None:
        """Another vehicle was selected (``self.gcs.link``, ``self.gcs.sysid``)."""

    def help_group(self) -> tuple[str, list[tuple[str, str]]] | None:
        """This tab's rows on the help screen, or None."""
        return None

    def palette_commands(self) -> list[tuple[str, str, Callable[[], object]]]:
        """(title, help, callback) for the command palette, offered on every tab."""
        return []
