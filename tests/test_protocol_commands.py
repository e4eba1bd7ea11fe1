"""The command server as a state machine: dispatch, retransmissions, unknown and failing commands."""
from protocol.commands import CommandServer, command_name
from protocol.dialect import mavlink, new_mav

GCS = (255, 190)
_gcs_mav = new_mav(*GCS)
_vehicle_mav = new_mav(1, 1)
CALIBRATE = mavlink.MAV_CMD_PREFLIGHT_CALIBRATION
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def command(cmd, *params, confirmation=0, target=(1, 1)):
    p = list(params) + [0.0] * (7 - len(params))
    msg = mavlink.MAVLink_command_long_message(*target, cmd, confirmation, *p)
    return _vehicle_mav.decode(bytearray(msg.pack(_gcs_mav)))


class Counter:
    """A handler that counts its calls and answers what it is told."""

    def __init__(self, answer=(mavlink.MAV_RESULT_ACCEPTED, None, "")):
        self.calls = []
        self.answer = answer

    def __call__(self, params, msg):
        self.calls.append(params)
        return self.answer


def test_unknown_command_is_unsupported():
    (ack,) = CommandServer().handle(command(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500))
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_RESULT_UNSUPPORTED)
    assert (ack.target_system, ack.target_component) == GCS


def test_registered_handler_gets_the_parameters_and_its_result_is_acked():
    server, arm = CommandServer(), Counter()
    server.register(ARM, arm)
    (ack,) = server.handle(command(ARM, 1.0, 21196.0))
    assert arm.calls == [(1.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
    assert (ack.command, ack.result) == (ARM, mavlink.MAV_RESULT_ACCEPTED)


def test_retransmission_is_answered_again_without_running_a_non_idempotent_handler():
    server, arm = CommandServer(), Counter()
    server.register(ARM, arm)
    first = server.handle(command(ARM, 1.0))
    again = server.handle(command(ARM, 1.0, confirmation=1))
    assert len(arm.calls) == 1
    assert [m.result for m in again] == [m.result for m in first]
    # a new command (confirmation 0), or a resend with other parameters, runs again
    server.handle(command(ARM, 1.0))
    server.handle(command(ARM, 0.0, confirmation=1))
    assert len(arm.calls) == 3


def test_idempotent_handler_runs_on_every_retransmission():
    server, status = CommandServer(), Counter()
    server.register(mavlink.MAV_CMD_REQUEST_MESSAGE, status, idempotent=True)
    server.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148))
    server.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148, confirmation=1))
    assert len(status.calls) == 2


def test_resend_from_another_sender_is_a_new_command():
    server, arm = CommandServer(), Counter()
    server.register(ARM, arm)
    server.handle(command(ARM, 1.0))
    other = new_mav(254, 190)
    msg = mavlink.MAVLink_command_long_message(1, 1, ARM, 1, 1.0, 0, 0, 0, 0, 0, 0)
    server.handle(_vehicle_mav.decode(bytearray(msg.pack(other))))
    assert len(arm.calls) == 2


def test_reason_text_goes_out_as_statustext():
    server = CommandServer()
    server.register(ARM, Counter((mavlink.MAV_RESULT_DENIED, None, "not landed")))
    ack, text = server.handle(command(ARM, 1.0))
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert (text.get_type(), text.text, text.severity) == ("STATUSTEXT", "not landed", mavlink.MAV_SEVERITY_WARNING)


def test_failing_handler_is_answered_failed_with_the_reason():
    def broken(params, msg):
        raise RuntimeError("estimator not ready")

    server = CommandServer()
    server.register(CALIBRATE, broken)
    ack, text = server.handle(command(CALIBRATE, 1.0))
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert "estimator not ready" in text.text


def test_in_progress_then_final_ack_answers_later_retransmissions():
    server = CommandServer()
    calibrate = Counter((mavlink.MAV_RESULT_IN_PROGRESS, 0, ""))
    server.register(CALIBRATE, calibrate)
    (started,) = server.handle(command(CALIBRATE, 1.0))
    assert (started.result, started.progress) == (mavlink.MAV_RESULT_IN_PROGRESS, 0)
    (done,) = server.ack(CALIBRATE, mavlink.MAV_RESULT_ACCEPTED, *GCS, progress=100)
    (again,) = server.handle(command(CALIBRATE, 1.0, confirmation=1))
    assert len(calibrate.calls) == 1
    assert (again.result, again.progress) == (mavlink.MAV_RESULT_ACCEPTED, 100)


def test_commands_for_others_are_ignored():
    server = CommandServer(system_id=1, component_id=1)
    server.register(ARM, Counter())
    assert server.handle(command(ARM, 1.0, target=(2, 1))) == []
    assert server.handle(command(ARM, 1.0, target=(1, 9))) == []
    assert len(server.handle(command(ARM, 1.0, target=(0, 0)))) == 1


def test_command_name():
    assert command_name(ARM) == "MAV_CMD_COMPONENT_ARM_DISARM"
    assert command_name(65000) == "65000"
