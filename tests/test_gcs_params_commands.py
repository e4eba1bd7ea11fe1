"""Parameter sync and command tracking of the ground station against the real protocol servers.

The vehicle end is protocol.param_server.ParamServer / protocol.commands.CommandServer; frames
travel encoded both ways; a fake clock drives the retries. Drops are chosen per test.
"""
import pytest

from groundstation.commands import ACTIONS, CommandTracker, action
from groundstation.model import Fleet
from groundstation.params import ParamSync
from groundstation.replay import FakeVehicle, pack
from protocol.commands import CommandServer
from protocol.dialect import mavlink
from protocol.param_client import load_params, save_params
from protocol.params import PARAMS, by_name, defaults, float32

GCS = (255, 190)


class Loop:
    """GCS model <-> FakeVehicle over encoded frames, with a fake clock and an optional drop rule."""

    def __init__(self, vehicle=None, drop=lambda msg: False):
        self.vehicle = vehicle or FakeVehicle()
        self.fleet = Fleet()
        self.t = 0.0
        self.drop = drop
        self.gcs_mav = mavlink.MAVLink(None, *GCS)
        self.veh_mav = mavlink.MAVLink(None, 1, 1)
        self.gcs_parser = mavlink.MAVLink(None)
        self.veh_parser = mavlink.MAVLink(None)
        self.to_vehicle = []
        self.events = []
        hb = self.veh_mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        self.deliver([hb])

    @property
    def v(self):
        return self.fleet.vehicles[1]

    def deliver(self, msgs):
        for msg in msgs:
            (parsed,) = self.gcs_parser.parse_buffer(pack(msg, self.veh_mav))
            if not self.drop(parsed):
                self.events += self.fleet.handle(parsed, self.t)

    def step(self, dt=0.1):
        self.t += dt
        out = self.fleet.tick(self.t)
        self.events += self.fleet.events(self.t)
        for msg in out:
            (parsed,) = self.veh_parser.parse_buffer(pack(msg, self.gcs_mav))
            self.to_vehicle.append(parsed)
            self.deliver(self.vehicle(parsed))

    def run(self, seconds, dt=0.1):
        for _ in range(int(round(seconds / dt))):
            self.step(dt)


def test_fetch_gets_every_parameter():
    loop = Loop()
    loop.v.params.fetch(loop.t)
    loop.step()
    p = loop.v.params
    assert p.fetch_status == "complete"
    assert p.values == defaults()
    assert [r.name for r in p.rows()] == [d.name for d in PARAMS]


def test_fetch_fills_gaps_with_request_read():
    # GIVEN every third PARAM_VALUE of the list stream is lost once
    lost = set()

    def drop(msg):
        if msg.get_type() == "PARAM_VALUE" and msg.param_index % 3 == 0 and msg.param_index not in lost:
            lost.add(msg.param_index)
            return True
        return False

    loop = Loop(drop=drop)
    loop.v.params.fetch(loop.t)
    loop.run(3.0)
    # THEN the missing indices were asked for by index and the list is complete
    reads = sorted(m.param_index for m in loop.to_vehicle if m.get_type() == "PARAM_REQUEST_READ")
    assert reads == sorted(lost)
    assert loop.v.params.fetch_status == "complete" and loop.v.params.values == defaults()


def test_fetch_fails_after_its_tries_when_nothing_answers():
    loop = Loop(drop=lambda m: m.get_type() == "PARAM_VALUE")
    loop.v.params.fetch(loop.t)
    loop.run(5.0)
    lists = [m for m in loop.to_vehicle if m.get_type() == "PARAM_REQUEST_LIST"]
    assert len(lists) == 3 and loop.v.params.fetch_status == "failed"


def test_set_is_confirmed_by_the_echo():
    loop = Loop()
    ok, _ = loop.v.params.set("ARC_GAMMA", 4.2, loop.t)
    loop.step()
    assert ok
    assert loop.vehicle.params.values["ARC_GAMMA"] == float32(4.2)
    assert loop.v.params.edits["ARC_GAMMA"].status == "confirmed"
    assert loop.v.params.values["ARC_GAMMA"] == float32(4.2)


def test_invalid_set_is_refused_locally_and_never_sent():
    loop = Loop()
    ok, reason = loop.v.params.set("ARC_GAMMA", -1.0, loop.t)
    loop.step()
    assert not ok and "outside" in reason
    assert not [m for m in loop.to_vehicle if m.get_type() == "PARAM_SET"]
    ok, reason = loop.v.params.set("ARC_CTRL", 1.5, loop.t)
    assert not ok and "integer" in reason


def test_a_set_the_vehicle_refuses_fails_with_its_reason():
    loop = Loop()
    ok, _ = loop.v.params.set("ARC_GAMMA", -1.0, loop.t, check=False)  # bypass the local table
    loop.step()
    edit = loop.v.params.edits["ARC_GAMMA"]
    assert ok and edit.status == "failed" and "VALUE_OUT_OF_RANGE" in edit.reason
    assert loop.vehicle.params.values["ARC_GAMMA"] == 1.0


def test_an_unanswered_set_is_resent_then_fails():
    loop = Loop(drop=lambda m: m.get_type() == "PARAM_VALUE")
    loop.v.params.set("ARC_K", 2.0, loop.t)
    loop.run(4.0)
    sets = [m for m in loop.to_vehicle if m.get_type() == "PARAM_SET"]
    assert len(sets) == 3
    assert loop.v.params.edits["ARC_K"].status == "failed"


def test_files_round_trip_and_load_sends_only_differences(tmp_path):
    loop = Loop()
    loop.v.params.fetch(loop.t)
    loop.step()
    path = tmp_path / "p.parm"
    assert loop.v.params.save(path) == len(PARAMS)
    assert load_params(path) == pytest.approx(defaults())
    save_params(path, {"ARC_GAMMA": 7.5, "ARC_K": -1.0, "ARC_CTRL": 9})  # one change, one same, one invalid
    sent, refused = loop.v.params.load(path, loop.t)
    loop.step()
    assert sent == ["ARC_GAMMA"]
    assert [name for name, _ in refused] == ["ARC_CTRL"]
    assert loop.vehicle.params.values["ARC_GAMMA"] == 7.5


def test_revert_to_defaults_sets_what_differs():
    loop = Loop()
    loop.vehicle.params.values["ARC_GAMMA"] = 9.0
    loop.vehicle.params.values["ARC_MOD"] = 2
    loop.v.params.fetch(loop.t)
    loop.step()
    sent = loop.v.params.revert_to_defaults(loop.t)
    loop.step()
    assert sorted(sent) == ["ARC_GAMMA", "ARC_MOD"]
    assert loop.vehicle.params.values["ARC_GAMMA"] == 1.0 and loop.vehicle.params.values["ARC_MOD"] == 0


# ------------------------------------------------------------------ commands


def test_registry_keys_and_ids_are_unique_and_every_action_builds():
    assert len({a.key for a in ACTIONS}) == len(ACTIONS)
    assert len({a.id for a in ACTIONS}) == len(ACTIONS)
    for a in ACTIONS:
        values = tuple((arg.default if arg.default is not None else (arg.choices[0][0] if arg.choices else 1.0))
                       for arg in a.args)
        kind, what, params = a.build(values)
        assert kind in ("command", "param")
        if kind == "command":
            assert what in mavlink.enums["MAV_CMD"] and len(params) == 7


def test_takeoff_altitude_goes_in_param7_and_controller_names_parse():
    kind, cmd, params = action("takeoff").build((2.5,))
    assert cmd == mavlink.MAV_CMD_NAV_TAKEOFF and params[6] == 2.5
    arg = action("controller").args[0]
    assert arg.parse("MRAC") == 1.0 and arg.parse("p") == 0.0 and arg.parse("2") == 2.0
    with pytest.raises(ValueError):
        arg.parse("7")
    with pytest.raises(ValueError):
        action("takeoff").args[0].parse("-3")


def test_arm_is_acknowledged():
    loop = Loop()
    loop.v.commands.send("arm", *action("arm").build()[1:], loop.t)
    loop.step()
    state = loop.v.commands.states[mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert state.status == "accepted" and state.ok and state.tries == 1


def test_unanswered_command_is_resent_with_rising_confirmation_then_times_out():
    loop = Loop(drop=lambda m: m.get_type() == "COMMAND_ACK")
    loop.v.commands.send("land", mavlink.MAV_CMD_NAV_LAND, (), loop.t)
    loop.run(6.0)
    sent = [m for m in loop.to_vehicle if m.get_type() == "COMMAND_LONG"]
    assert [m.confirmation for m in sent] == [0, 1, 2, 3]
    assert loop.v.commands.states[mavlink.MAV_CMD_NAV_LAND].status == "timeout"


def test_calibration_progress_then_final_result():
    server = CommandServer(system_id=1, component_id=1)
    server.register(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, lambda p, m: (mavlink.MAV_RESULT_IN_PROGRESS, 0, ""))
    loop = Loop(vehicle=lambda msg: server.handle(msg))
    loop.v.commands.send("calibrate", mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, (1,), loop.t)
    loop.step()
    state = loop.v.commands.states[mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE]
    assert state.status == "in progress" and not state.done
    loop.run(3.0)  # in progress: no resending
    assert len([m for m in loop.to_vehicle if m.get_type() == "COMMAND_LONG"]) == 1
    loop.deliver(server.ack(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, mavlink.MAV_RESULT_IN_PROGRESS, *GCS, progress=40))
    assert loop.v.commands.states[mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE].progress == 40
    loop.deliver(server.ack(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, mavlink.MAV_RESULT_ACCEPTED, *GCS, progress=100))
    final = loop.v.commands.states[mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE]
    assert final.status == "accepted" and final.done and list(loop.v.commands.log)[-1] == final


def test_acks_for_another_ground_station_are_ignored():
    tracker = CommandTracker(1, 1, gcs_sysid=255)
    tracker.send("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), 0.0)
    mav, parser = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None)
    other = mav.command_ack_encode(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED, 0, 0, 200, 190)
    (msg,) = parser.parse_buffer(pack(other, mav))
    assert tracker.handle(msg, 0.1) == []
    assert tracker.states[mavlink.MAV_CMD_COMPONENT_ARM_DISARM].status == "sent"


def test_unsupported_command_is_reported():
    loop = Loop(vehicle=FakeVehicle())  # the fake vehicle does not know the ARC reset command
    kind, cmd, params = action("reset").build()
    loop.v.commands.send("reset", cmd, params, loop.t)
    loop.step()
    assert loop.v.commands.states[cmd].status == "unsupported"


def test_param_sync_alone_uses_table_types():
    sent = []
    sync = ParamSync(1)
    sync.client.send = sent.append
    sync.set("ARC_CTRL", 2, 0.0)
    assert sent[0].param_type == by_name("ARC_CTRL").mav_type
