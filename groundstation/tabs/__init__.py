"""The ground station's tabs, one module each: its widgets, its keys and actions, what it copies
out of the model on a redraw and how it draws that. The app (:mod:`groundstation.app`) wires them."""
from groundstation.tabs.autopilot import AutopilotTab
from groundstation.tabs.base import ArcTab
from groundstation.tabs.messages import MessagesTab
from groundstation.tabs.overview import OverviewTab
from groundstation.tabs.params import ParamsTab
from groundstation.tabs.tracking import TrackingTab

__all__ = ["ArcTab", "AutopilotTab", "MessagesTab", "OverviewTab", "ParamsTab", "TAB_CLASSES", "TrackingTab"]

TAB_CLASSES: tuple[type[ArcTab], ...] = (OverviewTab, TrackingTab, ParamsTab, MessagesTab, AutopilotTab)
"""In the order of the tab bar: the number keys 1-5 select them."""
