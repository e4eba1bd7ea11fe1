"""The observed-autopilot model (groundstation.autopilot) fed with encoded and decoded MAVLink frames.

The autopilot's side of the parameter protocol is ARC's ParamServer holding a PX4 table (a
value out of a parameter's range is refused with PARAM_ERROR and its old value echoed); the
observer's reports are the frames tests/px4_standin.py sends.
"""
import math

from groundstation.autopilot import APPLIED, PENDING, READING, REFUSED, ObservedAutopilot, summary
from groundstation.model import Fleet
from protocol.dialect import mavlink
from protocol.param_server import ParamServer, param_id_bytes
from tests.px4_standin import SUGGESTED, autopilot_messages, observer_messages, px4_table

OBSERVER = (7, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)   # the observer has its own system id here
AUTOPILOT = (1, 1)


def decoded(msgs, src):
    """``msgs`` framed as sent by ``src`` (system, component), then parsed back."""
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    parser = mavlink.MAVLink(None)
    out = []
    for m in msgs:
        out += parser.parse_buffer(bytes(m.pack(mav))) or []
    return out


class Bench:
    """A fleet, the autopilot's parameter server, and the observer's reports between them."""

    def __init__(self, p_max=0.6, answer=True):
        self.fleet = Fleet()
        self.server = ParamServer(px4_table(p_max), system_id=1, component_id=1)
        self.answer = answer
        self.now = 0.0
        self.sent = []
        self.enc = mavlink.MAVLink(None, srcSystem=OBSERVER[0], srcComponent=OBSERVER[1])

    def feed(self, msgs, src):
        events = []
        for m in decoded(msgs, src):
            events += self.fleet.handle(m, self.now)
        return events

    def report(self, in_air=False, values=None, heartbeat=True):
        events = self.feed(observer_messages(self.enc, values or self.server.values, 0), OBSERVER)
        if heartbeat:  # after the report that names the autopilot
            events += self.feed(autopilot_messages(self.enc, in_air), AUTOPILOT)
        return events

    def step(self, dt=0.1):
        """Advance the clock, send what the model queued, let the autopilot answer."""
        self.now += dt
        out = decoded(self.fleet.tick(self.now), (255, 190))
        self.sent += out
        events = self.fleet.events(self.now)
        if self.answer:
            for msg in out:
                events += self.feed(self.server.handle(msg), AUTOPILOT)
        return events

    @property
    def ap(self) -> ObservedAutopilot:
        return self.fleet.autopilot(1)


def test_the_gain_table_carries_current_suggested_and_difference_and_nan_means_none():
    b = Bench()
    b.report()
    ap = b.ap
    assert ap.observer == OBSERVER and (ap.target_system, ap.target_component) == AUTOPILOT
    assert ap.complete and ap.autopilot == mavlink.MAV_AUTOPILOT_PX4
    roll_p = ap.gains["MC_ROLLRATE_P"]
    assert math.isclose(roll_p.current, 0.15, rel_tol=1e-6) and math.isclose(roll_p.suggested, 0.21, rel_tol=1e-6)
    assert math.isclose(roll_p.difference_pct, 40.0, rel_tol=1e-4)
    yaw_p = ap.gains["MC_YAWRATE_P"]
    assert yaw_p.suggested is None and yaw_p.difference_pct is None and yaw_p.axis == 2
    assert [r.name for r in ap.rows()] == [p.name for p in px4_table()]
    yaw = ap.axes[2]
    assert not yaw.has_suggestion and yaw.reason == "yaw not excited enough" and yaw.current == (None, None, None)
    assert ap.axes[0].has_suggestion and ap.axes[0].current_checked
    assert math.isclose(ap.axes[0].suggested[2], 55.0)
    data = summary(ap, b.now)
    assert data["gains"][0]["suggested"] == 0.21 and data["gains"][6]["suggested"] is None


def test_the_set_is_complete_only_with_every_parameter_and_every_axis_named():
    b = Bench()
    msgs = decoded(observer_messages(b.enc, b.server.values, 0), OBSERVER)
    gains = [m for m in msgs if m.get_type() == "ARC_AUTOPILOT_GAIN"]
    axes = [m for m in msgs if m.get_type() == "ARC_AUTOPILOT_AXIS"]
    for m in gains[:-1]:
        b.fleet.handle(m, 0.0)
    assert not b.ap.complete
    b.fleet.handle(gains[-1], 0.0)
    assert not b.ap.complete  # the axes are not reported yet
    for m in axes:
        b.fleet.handle(m, 0.0)
    assert b.ap.complete
    assert "not complete" in ObservedAutopilot(OBSERVER).plan(0.0).refused


def test_a_malformed_report_is_kept_out_and_named_and_a_smaller_set_drops_its_old_rows():
    b = Bench()
    b.report()
    bad = b.enc.arc_autopilot_gain_encode(0, 1, 1, param_id_bytes("MC_ROLLRATE_FF"), 0.1, 0.2, 0, 9, 8, 12)
    b.feed([bad], OBSERVER)
    assert "MC_ROLLRATE_FF" not in b.ap.gains and "index 9 of 8" in b.ap.problem
    small = [b.enc.arc_autopilot_gain_encode(0, 1, 1, param_id_bytes(n), 0.1, math.nan, 0, i, 2, 12)
             for i, n in enumerate(("MC_ROLLRATE_P", "MC_ROLLRATE_I"))]
    b.feed(small, OBSERVER)
    assert sorted(b.ap.gains) == ["MC_ROLLRATE_I", "MC_ROLLRATE_P"] and b.ap.count == 2


def test_the_plan_sets_only_suggested_differing_params_on_the_autopilots_ids():
    b = Bench()
    b.report(values={**b.server.values, "MC_ROLLRATE_I": SUGGESTED["MC_ROLLRATE_I"]})
    plan = b.ap.plan(b.now)
    assert plan.ok, plan.refused
    names = [s.name for s in plan.sets]
    assert names == ["MC_ROLLRATE_P", "MC_ROLLRATE_D", "MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D"]
    assert plan.unchanged == ("MC_ROLLRATE_I",)
    assert {(s.target_system, s.target_component) for s in plan.sets} == {AUTOPILOT}
    b.ap.apply(plan, b.now)
    b.step()
    sets = [m for m in b.sent if m.get_type() == "PARAM_SET"]
    assert [m.param_id for m in sets] == names
    assert {(m.target_system, m.target_component) for m in sets} == {AUTOPILOT}  # not the observer's 7/191


def test_not_landed_refuses_to_plan_unless_overridden():
    b = Bench()
    b.report(in_air=True)
    plan = b.ap.plan(b.now)
    assert not plan.ok and "not known to be landed (in air)" in plan.refused and plan.sets
    assert b.ap.apply(plan, b.now) == [] and b.step() == [] and b.sent == []
    assert b.ap.plan(b.now, in_flight=True).ok


def test_landed_is_judged_from_landed_state_else_disarmed_and_unknown_refuses():
    b = Bench()
    b.feed(observer_messages(b.enc, b.server.values, 0), OBSERVER)
    ap = b.ap
    assert ap.landed(0.0) == (False, "unknown: no HEARTBEAT or EXTENDED_SYS_STATE from PX4 1/1")
    assert "unknown" in ap.plan(0.0).refused
    hb = autopilot_messages(b.enc, in_air=True)[0]   # armed, no EXTENDED_SYS_STATE
    b.feed([hb], AUTOPILOT)
    assert not ap.landed(0.0)[0] and "armed" in ap.landed(0.0)[1]
    b.feed([autopilot_messages(b.enc, in_air=False)[0]], AUTOPILOT)  # disarmed
    assert ap.landed(0.0) == (True, "disarmed")
    assert not ap.landed(10.0)[0] and "for 10 s" in ap.landed(10.0)[1]  # stale: unknown again
    b.feed(autopilot_messages(b.enc, in_air=True), OBSERVER)  # the observer's own are not the autopilot's
    assert ap.landed(0.0) == (True, "disarmed")


def test_a_landed_state_no_longer_sent_gives_way_to_the_heartbeat():
    b = Bench()
    b.report(in_air=True)                      # armed, EXTENDED_SYS_STATE in air
    assert b.ap.landed(1.0) == (False, "in air")
    # the autopilot rebooted (or its stream was not asked for again): only a disarmed HEARTBEAT comes
    b.now = 5.0
    b.feed([autopilot_messages(b.enc, in_air=False)[0]], AUTOPILOT)
    assert b.ap.landed(5.0) == (True, "disarmed")
    assert b.ap.plan(5.0).ok


def test_apply_reads_every_value_back_and_refused_sets_keep_their_reason():
    b = Bench(p_max=0.22)  # the autopilot refuses MC_PITCHRATE_P 0.24
    b.report()
    events = b.ap.apply(b.ap.plan(b.now), b.now) and b.fleet.events(b.now)
    assert {e.status for e in events} == {PENDING}
    assert b.ap.applying and "in progress" in b.ap.plan(b.now).refused
    for _ in range(30):
        events += b.step()
    rows = b.ap.gains
    assert rows["MC_ROLLRATE_P"].status == APPLIED and math.isclose(rows["MC_ROLLRATE_P"].readback, 0.21, rel_tol=1e-6)
    assert math.isclose(b.server.values["MC_ROLLRATE_P"], 0.21, rel_tol=1e-6)
    pitch = rows["MC_PITCHRATE_P"]
    assert pitch.status == REFUSED and "refused by the autopilot" in pitch.reason
    assert math.isclose(pitch.readback, 0.15, rel_tol=1e-6)  # the value it kept
    reads = [m.param_id for m in b.sent if m.get_type() == "PARAM_REQUEST_READ"]
    assert sorted(reads) == sorted(n for n in SUGGESTED if n != "MC_PITCHRATE_P" and not math.isnan(SUGGESTED[n]))
    assert READING in {e.status for e in events}
    assert not b.ap.applying


def test_a_silent_autopilot_leaves_every_set_refused_as_unanswered():
    b = Bench(answer=False)
    b.report()
    b.ap.apply(b.ap.plan(b.now), b.now)
    for _ in range(60):
        b.step()
    assert all(r.status == REFUSED and "no answer" in r.reason for r in b.ap.rows() if r.suggested is not None)
    assert len([m for m in b.sent if m.get_type() == "PARAM_SET"]) == 3 * 6  # three tries each


def test_a_read_back_that_differs_is_refused():
    b = Bench()
    b.report()
    b.ap.apply(b.ap.plan(b.now), b.now)
    b.step()  # the sets go out, the echoes come back: the read-backs are asked for
    b.server.values["MC_ROLLRATE_P"] = 0.18  # the autopilot changed it again (e.g. a constraint)
    for _ in range(5):
        b.step()
    row = b.ap.gains["MC_ROLLRATE_P"]
    assert row.status == REFUSED and row.reason == "read back 0.18, not 0.21"


def test_an_observer_on_its_own_system_is_not_a_vehicle_but_its_autopilot_is_found():
    b = Bench()
    b.feed([b.enc.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 0, 0, 0, 4)], OBSERVER)
    b.report()
    assert 7 not in b.fleet.vehicles and 1 in b.fleet.vehicles
    assert b.fleet.autopilot(1) is b.fleet.autopilot(7) is b.fleet.autopilot() is b.ap
    assert b.fleet.autopilot(3) is None


def test_a_companion_heard_first_does_not_hide_the_autopilot_of_its_system():
    fleet = Fleet()
    enc = mavlink.MAVLink(None)
    companion = enc.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 0, 0, 0, 4)
    px4 = enc.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4)
    for m in decoded([companion], OBSERVER[0:1] + (191,)):
        fleet.handle(m, 0.0)
    assert fleet.vehicles == {}
    for m in decoded([px4], (7, 1)) + decoded([companion], (7, 191)):
        fleet.handle(m, 0.1)
    assert list(fleet.vehicles) == [7] and fleet.vehicles[7].compid == 1
