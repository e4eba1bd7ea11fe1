"""The commands the onboard answers over MAVLink (COMMAND_LONG / COMMAND_INT).

``CoreCommands`` maps the core's MAV_CMDs to ``OnboardCore``'s methods and their ``Verdict`` to
(MAV_RESULT, progress, reason) for the command server, and keeps who asked for the calibration
manoeuvre (its progress acks go there).  ``NodeCommands`` are the node's own: message intervals,
REQUEST_MESSAGE, autopilot capabilities.
"""

from __future__ import annotations

import math

from onboard.node import telemetry
from protocol.dialect import mavlink

# What AUTOPILOT_VERSION says we can.
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)


def result(verdict):
    """(MAV_RESULT, progress, reason) of a core verdict."""
    if verdict.accepted:
        if verdict.in_progress:
            return mavlink.MAV_RESULT_IN_PROGRESS, 0, verdict.reason
        return mavlink.MAV_RESULT_ACCEPTED, None, verdict.reason
    if verdict.temporary:
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, None, verdict.reason
    return mavlink.MAV_RESULT_DENIED, None, verdict.reason


class CoreCommands:
    """MAV_CMD -> handler(params7, msg) -> (MAV_RESULT, progress, reason), on ``core``."""

    def __init__(self, core) -> None:
        self.core = core
        self.calibration_requester = None   # (system, component) that started the manoeuvre
        self._next_progress_t = 0.0

    def handlers(self) -> dict:
        return {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._land,
            mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE: self._calibrate,
            mavlink.MAV_CMD_ARC_KN_CALIBRATE: self._kn_calibrate,
            mavlink.MAV_CMD_ARC_RESET_ESTIMATES: self._reset_estimates,
            mavlink.MAV_CMD_ARC_SET_CONTROLLER: self._set_controller,
        }

    def _arm(self, params, msg):
        return result(self.core.arm(params[0] >= 0.5))

    def _takeoff(self, params, msg):
        altitude = params[6] if params[6] and math.isfinite(params[6]) else None
        return result(self.core.takeoff(altitude))

    def _land(self, params, msg):
        return result(self.core.land())

    def _calibrate(self, params, msg):
        if params[0] < 0.5:
            return result(self.core.stop_calibration())
        verdict = self.core.start_calibration()
        if verdict.accepted:
            self.calibration_requester = (msg.get_srcSystem(), msg.get_srcComponent())
        return result(verdict)

    def _kn_calibrate(self, params, msg):
        return result(self.core.start_kn_calibration(params[0], params[1], params[2] >= 0.5))

    def _reset_estimates(self, params, msg):
        return result(self.core.reset_estimates(int(params[0]) if math.isfinite(params[0]) else 0))

    def _set_controller(self, params, msg):
        return result(self.core.set_controller(params[0]))

    def calibration_acks(self, server) -> list:
        """IN_PROGRESS acks with progress while the manoeuvre runs (one a second), then the final
        ACCEPTED (as PX4's autotune), built by the command ``server``."""
        core = self.core
        requester = self.calibration_requester
        if requester is None or core.t < self._next_progress_t:
            return []
        self._next_progress_t = core.t + 1.0
        done = not core.supervisor.calibrating
        mav_result = mavlink.MAV_RESULT_ACCEPTED if done else mavlink.MAV_RESULT_IN_PROGRESS
        if done:
            self.calibration_requester = None
        return server.ack(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, mav_result, requester[0], requester[1],
                          progress=core.calibration_progress(), reason="ARC: calibration done" if done else "")


class NodeCommands:
    """The node's own commands; messages to send after the ACK go to ``node._deferred``."""

    def __init__(self, node) -> None:
        self.node = node

    def register(self, server) -> None:
        server.register(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, self._set_message_interval)
        server.register(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, self._get_message_interval, idempotent=True)
        server.register(mavlink.MAV_CMD_REQUEST_MESSAGE, self._request_message, idempotent=True)
        server.register(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._capabilities, idempotent=True)

    def _set_message_interval(self, params, msg):
        scheduler = self.node.telemetry
        if scheduler is None:
            return mavlink.MAV_RESULT_DENIED, None, "no telemetry link"
        msgid, interval = params[0], params[1]
        if not (math.isfinite(msgid) and math.isfinite(interval)):
            return mavlink.MAV_RESULT_DENIED, None, "SET_MESSAGE_INTERVAL: parameters must be finite"
        ok, reason = scheduler.set_interval(int(msgid) if msgid.is_integer() else msgid, interval)
        if ok:
            return mavlink.MAV_RESULT_ACCEPTED, None, ""
        return mavlink.MAV_RESULT_DENIED, None, reason

    def _get_message_interval(self, params, msg):
        scheduler = self.node.telemetry
        if scheduler is None or not math.isfinite(params[0]):
            return mavlink.MAV_RESULT_DENIED, None, ""
        interval = scheduler.interval_us(params[0])
        if interval is None:
            return mavlink.MAV_RESULT_DENIED, None, f"ARC: message {params[0]:g} is not a stream"
        self.node._deferred.append(mavlink.MAVLink_message_interval_message(int(params[0]), interval))
        return mavlink.MAV_RESULT_ACCEPTED, None, ""

    def _request_message(self, params, msg):
        node = self.node
        msgid = params[0]
        if not math.isfinite(msgid):
            return mavlink.MAV_RESULT_DENIED, None, "REQUEST_MESSAGE: message id must be finite"
        if msgid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            node._deferred.append(self.autopilot_version())
            return mavlink.MAV_RESULT_ACCEPTED, None, ""
        name = node.telemetry.by_msgid.get(msgid) if node.telemetry is not None else None
        if name is None:
            return mavlink.MAV_RESULT_DENIED, None, f"ARC: cannot send message {msgid:g} on request"
        node._deferred.extend(telemetry.messages(node.core, name, node.mav, node.core.t))
        return mavlink.MAV_RESULT_ACCEPTED, None, ""

    def _capabilities(self, params, msg):
        if params[0] >= 0.5:
            self.node._deferred.append(self.autopilot_version())
        return mavlink.MAV_RESULT_ACCEPTED, None, ""

    def autopilot_version(self):
        return mavlink.MAVLink_autopilot_version_message(CAPABILITIES, 0x00010000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                         0, 0, self.node.config.system_id, [0] * 18)
