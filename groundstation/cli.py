"""arc-gcs: the ARC ground station, as a TUI or as headless commands on the same client code.

    arc-gcs [CONNECTION ...]                               the TUI (default udpin:0.0.0.0:14550; several links)
    arc-gcs [CONNECTION] param list [--filter TEXT]|get NAME|set NAME VALUE|save FILE|load FILE [--yes]|defaults
    arc-gcs [CONNECTION] cmd arm|disarm|takeoff [ALT]|land|calibrate [--wait]|stop-calibration|reset
                             |controller NAME
    arc-gcs [CONNECTION] watch [--json] [--duration S]
    arc-gcs [CONNECTION] autopilot show [--json] | apply [--yes] [--in-flight]
    arc-gcs --replay FILE.tlog|synthetic [--speed X]     the TUI on recorded (or generated) telemetry

CONNECTION: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, or a serial DEVICE:BAUD (a
57600-baud radio: /dev/ttyUSB0:57600). Every run writes a tlog (MAVProxy format) to
$ARC_GCS_LOG_DIR or ~/.local/state/arc/tlogs unless --tlog names a file or --no-tlog.

watch --json prints one object a second: inertia_estimate [3], inertia_products [3] (6-parameter
law, else null), converged [3] (true only where inertia_state is "converged": never while
frozen), inertia_state [3] (per axis "converged"; "learning": adapting, not yet converged;
"frozen": by the drift/bursting monitor, resumes on the next excitation or on calibrate / reset;
"zero": no estimate, the rate loop on feedback alone; "implausible": the moment is not physical;
"stopped": adaptation off by the user; null: not adapting), inertia_flags (the ARC_INERTIA flags
set: frozen_by_monitor, implausible, zero, stopped_by_user), mass_estimate, mass_variance,
kn_estimate, motor_tau (s, the rate law's actuator model), motor_tau_source ("parameter", "ESC",
"rates"), motor_tau_identified (the latest fit identified it), damping_estimate [3] (the learnt rate
damping D, Nm s/rad, per axis) and bias_estimate [3] (torque bias b, Nm; both null before any
ARC_ACTUATOR), cpu_load_pct, battery_voltage_v/_current_a/_remaining_pct, armed, mode, controller,
adapting, warnings, sysid, link {packet_loss_pct, msgs_per_s, bytes_per_s, heartbeat_age_s, received,
lost}, t. Unknown values are null (inertia_state and inertia_flags before any ARC_INERTIA).

autopilot show prints the rate gains of the stock autopilot that ARC's observer reports on
(current, ARC's suggestion, difference) and the predicted rate-loop figures per axis, once the
observer's set is complete; autopilot apply sends the suggestion to the autopilot (PARAM_SET to
its system and component), asks first unless --yes, refuses unless the vehicle is landed (or
--in-flight), reads every value back and prints it. --sysid picks the autopilot's system.

Exit codes: 0 success; 1 refused or failed (the vehicle said no, a value out of range, a
file that cannot be read); 2 bad arguments or a link that cannot be opened; 3 timeout (no
vehicle, no answer).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from groundstation.commands import ACTIONS, action, result_name

DEFAULT_CONNECTION = "udpin:0.0.0.0:14550"
SUBCOMMANDS = ("param", "cmd", "watch", "autopilot", "tui")
OK, REFUSED, USAGE, TIMEOUT = 0, 1, 2, 3


class Failure(Exception):
    """A one-line reason and an exit code."""

    def __init__(self, reason: str, code: int = REFUSED) -> None:
        super().__init__(reason)
        self.code = code


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="arc-gcs", description=__doc__.splitlines()[0],
                                 usage="arc-gcs [options] [CONNECTION] [param ... | cmd ... | watch ... | autopilot ... | tui]",
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n".join(__doc__.splitlines()[2:]))
    ap.add_argument("--connection", action="append", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--sysid", type=int, default=None, help="target vehicle system id (default: the first seen)")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for a vehicle or an answer (10)")
    ap.add_argument("--tlog", default=None, help="tlog file for this run (default: a new file in the log directory)")
    ap.add_argument("--no-tlog", action="store_true", help="do not write a tlog")
    ap.add_argument("--replay", default=None, metavar="TLOG", help="show a recorded tlog (or 'synthetic') in the TUI")
    ap.add_argument("--speed", type=float, default=1.0, help="replay speed factor (1 = real time)")
    sub = ap.add_subparsers(dest="command")

    p = sub.add_parser("param", help="list, get, set, save or load parameters")
    psub = p.add_subparsers(dest="param_command", required=True)
    pl = psub.add_parser("list", help="print every parameter as NAME VALUE")
    pl.add_argument("--filter", default="", help="only names containing this text")
    psub.add_parser("get", help="print one parameter").add_argument("name")
    ps = psub.add_parser("set", help="set a parameter (validated against the ARC table first)")
    ps.add_argument("name")
    ps.add_argument("value")
    ps.add_argument("--force", action="store_true", help="send even if the local table refuses it")
    psub.add_parser("save", help="save every parameter to a file (MAVProxy format)").add_argument("file")
    pload = psub.add_parser("load", help="show how a parameter file (QGroundControl or MAVProxy format) differs "
                                         "from the vehicle's values, ask, then send the differences")
    pload.add_argument("file")
    pload.add_argument("--yes", action="store_true", help="send without asking")
    psub.add_parser("defaults", help="set every parameter to its default")

    c = sub.add_parser("cmd", help="send a command and wait for its COMMAND_ACK")
    csub = c.add_subparsers(dest="cmd_name", required=True)
    for act in ACTIONS:
        cp = csub.add_parser(act.id, help=act.help.replace(" (asks first)", ""))
        for arg in act.args:
            if arg.choices:
                cp.add_argument(arg.name, help=" | ".join(label for _, label in arg.choices) + " or its number")
            elif arg.default is None:
                cp.add_argument(arg.name, help=f"{arg.unit} [{arg.min:g}, {arg.max:g}]")
            else:
                cp.add_argument(arg.name, nargs="?", default=None, help=f"{arg.unit} (default {arg.default:g})")
        cp.add_argument("--wait", action="store_true",
                        help="wait for the final result of a command that reports progress (calibrate)")

    w = sub.add_parser("watch", help="print the vehicle's state once a second")
    w.add_argument("--json", action="store_true", help="one JSON object per line (its keys: arc-gcs --help)")
    w.add_argument("--duration", type=float, default=None, help="stop after S seconds (default: until Ctrl-C)")
    a = sub.add_parser("autopilot", help="a stock autopilot's rate gains and ARC's suggestion (from ARC's observer)")
    asub = a.add_subparsers(dest="autopilot_command", required=True)
    ashow = asub.add_parser("show", help="print the gains, the suggestion and the predicted figures")
    ashow.add_argument("--json", action="store_true", help="one JSON object")
    aapply = asub.add_parser("apply", help="send ARC's suggestion to the autopilot, read it back")
    aapply.add_argument("--yes", action="store_true", help="send without asking")
    aapply.add_argument("--in-flight", action="store_true", help="send even if the vehicle is not known to be landed")
    sub.add_parser("tui", help="the TUI (the default)")
    return ap


def split_connection(argv: list[str]) -> list[str]:
    """Turn ``arc-gcs CONNECTION sub ...`` into ``--connection CONNECTION sub ...`` (the connection is optional)."""
    out, i = [], 0
    takes_value = {"--sysid", "--timeout", "--tlog", "--replay", "--speed", "--connection"}
    while i < len(argv):
        word = argv[i]
        if word in takes_value:
            out += argv[i:i + 2]
            i += 2
            continue
        if word.startswith("-"):
            out.append(word)
            i += 1
            continue
        if word in SUBCOMMANDS:
            return out + argv[i:]
        out += ["--connection", word]  # one or more connections before the sub-command
        i += 1
    return out


# ---------------------------------------------------------------- helpers


def _open(args, connection: str | None = None):
    from groundstation.session import GroundStation
    from protocol.links import LinkError

    tlog = False if args.no_tlog else (args.tlog or True)
    try:
        return GroundStation(connection or args.connection[0], tlog=tlog)
    except LinkError as e:
        raise Failure(str(e), USAGE) from None


def _vehicle(station, args):
    v = station.wait_vehicle(args.sysid, args.timeout)
    if v is None:
        who = f"vehicle {args.sysid}" if args.sysid is not None else "any vehicle"
        raise Failure(f"no heartbeat from {who} on {station.description} within {args.timeout:g} s", TIMEOUT)
    return v


def _fetch(station, v, timeout: float) -> None:
    station.fetch_params(v.sysid)
    done = station.wait(lambda: v.params.fetch_status in ("complete", "failed"), max(timeout, 30.0))
    if done is None:
        raise Failure(f"parameter fetch timed out ({v.params.received} of {v.params.count or '?'})", TIMEOUT)
    if v.params.fetch_status == "failed":
        raise Failure(f"parameter fetch failed: {v.params.fetch_reason}", TIMEOUT)


def _wait_edits(station, v, names, timeout: float) -> list[tuple[str, str]]:
    """Wait for every edit in ``names``; return [(name, reason)] of those that failed."""
    station.wait(lambda: all(v.params.edits[n].status != "pending" for n in names), timeout + 5.0)
    failed = []
    for n in names:
        edit = v.params.edits[n]
        if edit.status != "confirmed":
            failed.append((n, edit.reason or "no answer"))
    return failed


def _number(text: str) -> float:
    try:
        return float(int(text, 16)) if text.lower().startswith("0x") else float(text)
    except ValueError:
        raise Failure(f"{text!r} is not a number", USAGE) from None


def _latest_warning(v, since: float) -> str:
    for entry in reversed(v.messages):
        if entry.t < since:
            break
        if entry.severity <= 4:
            return entry.text
    return ""


# ---------------------------------------------------------------- sub-commands


def run_param(station, args, out) -> int:
    from protocol.param_client import format_value

    v = _vehicle(station, args)
    sub = args.param_command
    if sub == "set":
        value = _number(args.value)
        ok, reason = station.set_param(v.sysid, args.name, value, check=not args.force)
        if not ok:
            raise Failure(reason, REFUSED)
        failed = _wait_edits(station, v, [args.name], args.timeout)
        if failed:
            raise Failure(f"{args.name}: {failed[0][1]}", TIMEOUT if "no answer" in failed[0][1] else REFUSED)
        print(f"{args.name} {format_value(v.params.values[args.name])}", file=out)
        return OK
    if sub == "get":
        station.read_param(v.sysid, args.name)
        got = station.wait(lambda: args.name in v.params.values or (
            v.params.client.last_error is not None and v.params.client.last_error.param_id == args.name), args.timeout)
        if got is None:
            raise Failure(f"{args.name}: no answer to PARAM_REQUEST_READ within {args.timeout:g} s", TIMEOUT)
        if args.name not in v.params.values:
            raise Failure(f"{args.name}: the vehicle has no such parameter", REFUSED)
        print(f"{args.name} {format_value(v.params.values[args.name])}", file=out)
        return OK
    _fetch(station, v, args.timeout)
    if sub == "list":
        for row in v.params.rows(args.filter):
            print(f"{row.name:<16} {format_value(row.value)}", file=out)
        return OK
    if sub == "save":
        try:
            n = v.params.save(args.file)
        except OSError as e:
            raise Failure(f"cannot write {args.file}: {e}") from None
        print(f"saved {n} parameters to {args.file}", file=out)
        return OK
    if sub in ("load", "defaults"):
        if sub == "load":
            sent, refused = _load_confirmed(station, v, args, out)
        else:
            with station.lock:
                sent, refused = v.params.revert_to_defaults(station.clock()), []
        failed = _wait_edits(station, v, sent, args.timeout) + refused
        for name in sent:
            if v.params.edits[name].status == "confirmed":
                print(f"{name} {format_value(v.params.values[name])}", file=out)
        if failed:
            raise Failure(f"{len(failed)} refused: " + "; ".join(f"{n}: {r}" for n, r in failed))
        print(f"{len(sent)} changed", file=out)
        return OK
    raise Failure(f"unknown param command {sub}", USAGE)


def _load_confirmed(station, v, args, out):
    """param load: the differences against the vehicle's values, a confirmation (unless --yes),
    then PARAM_SET of each difference; (sent, refused)."""
    from protocol.param_client import format_value

    try:
        with station.lock:
            changes, refused = v.params.differences(args.file)
    except (OSError, ValueError) as e:
        raise Failure(f"cannot load {args.file}: {e}") from None
    for name, current, value in changes:
        print(f"{name:<16} {'-' if current is None else format_value(current):>12} -> {format_value(value)}", file=out)
    for name, reason in refused:
        print(f"{name:<16} refused: {reason}", file=out)
    if not changes:
        return [], refused
    if not args.yes:
        _confirm(f"send {len(changes)} change(s) to vehicle {v.sysid}? [y/N] ", out)
    sent = []
    with station.lock:
        now = station.clock()
        for name, _current, value in changes:
            ok, reason = v.params.set(name, value, now)
            if ok:
                sent.append(name)
            else:
                refused.append((name, reason))
    return sent, refused


def run_cmd(station, args, out) -> int:
    act = action(args.cmd_name)
    values = []
    for arg in act.args:
        text = getattr(args, arg.name)
        if text is None:
            values.append(arg.default)
            continue
        try:
            values.append(arg.parse(text))
        except ValueError as e:
            raise Failure(str(e), USAGE) from None
    v = _vehicle(station, args)
    t0 = station.clock()
    result = station.run(v.sysid, act, tuple(values))
    if isinstance(result, tuple):  # a parameter action
        ok, reason = result
        if not ok:
            raise Failure(reason)
        failed = _wait_edits(station, v, [act.param], args.timeout)
        if failed:
            raise Failure(f"{act.id}: {failed[0][1]}")
        print(f"{act.id}: {act.param} = {v.params.values[act.param]} confirmed", file=out)
        return OK
    command = result.command

    def answered():
        state = v.commands.states[command]
        if state.done:
            return state
        if state.status == "in progress" and not args.wait:
            return state
        return None

    timeout = args.timeout if not args.wait else max(args.timeout, 600.0)
    state = station.wait(answered, timeout)
    if state is None:
        state = v.commands.states[command]
        raise Failure(f"{act.id}: no COMMAND_ACK within {timeout:g} s ({state.status})", TIMEOUT)
    if state.status == "timeout":
        raise Failure(f"{act.id}: no COMMAND_ACK after {state.tries} tries", TIMEOUT)
    if not state.ok:
        station.wait(lambda: _latest_warning(v, t0), 0.3)  # the vehicle's reason, if it sends one
        why = _latest_warning(v, t0)
        raise Failure(f"{act.id}: {result_name(state.result)}" + (f" ({why})" if why else ""))
    progress = f" {state.progress} %" if state.status == "in progress" and state.progress is not None else ""
    print(f"{act.id}: {state.status}{progress}", file=out)
    return OK


def run_watch(station, args, out) -> int:
    from groundstation.views import summary

    start = time.monotonic()
    deadline = None if args.duration is None else start + args.duration
    n = 0
    seen = False
    while True:
        next_t = start + (n + 1)
        if deadline is not None and next_t > deadline + 1e-6:
            break
        time.sleep(max(0.0, next_t - time.monotonic()))
        n += 1
        now = station.clock()
        with station.lock:
            v = station.fleet.vehicles.get(args.sysid) if args.sysid is not None else station.fleet.first()
            data = summary(v, station.fleet.link, now)
        seen = seen or v is not None
        data["t"] = round(time.monotonic() - start, 3)
        if args.json:
            print(json.dumps(data, allow_nan=False, default=_json_default), file=out, flush=True)
        else:
            print(_human(data), file=out, flush=True)
    if not seen:
        raise Failure(f"no vehicle seen on {station.description} in {args.duration:g} s", TIMEOUT)
    return OK


def _json_default(x):
    return None


def _human(d: dict) -> str:
    """One line of ``watch`` without --json."""
    def num(value, spec, unit=""):
        return "—" if value is None else f"{value:{spec}}{unit}"

    j = d["inertia_estimate"]
    link = d["link"]
    return "  ".join((
        f"t={d['t']:5.1f}s", f"{d['mode'] or '?':<8}", "ARMED" if d["armed"] else "disarmed",
        "J=[" + (" ".join(f"{x:.3e}" for x in j) if j else "—") + "]",
        f"mass={num(d['mass_estimate'], '.4f', 'kg')}", f"CPU={num(d['cpu_load_pct'], '.1f', '%')}",
        f"battery={num(d['battery_voltage_v'], '.2f', 'V')}",
        f"{link['msgs_per_s']:.0f}msg/s", f"loss={link['packet_loss_pct']:.1f}%",
    ))


def _observed(station, args, suggestion: bool = False):
    """Wait for a complete report from an observer (of autopilot --sysid if given); with ``suggestion``,
    for one that offers a suggestion (the observer may still be identifying) until the timeout."""
    def complete():
        ap = station.fleet.autopilot(args.sysid)
        if ap is None or not ap.complete:
            return None
        return ap if not suggestion or any(r.suggested is not None for r in ap.gains.values()) else None

    ap = station.wait(complete, args.timeout)
    if ap is None and suggestion:
        with station.lock:
            ap = station.fleet.autopilot(args.sysid)
            ap = ap if ap is not None and ap.complete else None  # complete, without a suggestion: said below
    if ap is None:
        with station.lock:
            ap = station.fleet.autopilot(args.sysid)
            who = f"autopilot {args.sysid}" if args.sysid is not None else "an autopilot"
            if ap is None:
                raise Failure(f"no ARC_AUTOPILOT_GAIN about {who} on {station.description} within "
                              f"{args.timeout:g} s (is arc-onboard --observe running?)", TIMEOUT)
            have = sum(1 for r in ap.gains.values())
            raise Failure(f"the observer's report on {ap.description} is incomplete after {args.timeout:g} s: "
                          f"{have} of {ap.count or '?'} parameters, {len(ap.axes)} axes", TIMEOUT)
    return ap


def _print_autopilot(station, ap, out) -> None:
    from groundstation.autopilot import axis_table, columns, gain_table

    with station.lock:
        landed, how = ap.landed(station.clock())
        print(f"{ap.description}, landed: {'yes' if landed else 'no'} ({how})", file=out)
        for line in columns(gain_table(ap)):
            print(line.rstrip(), file=out)
        print(file=out)
        for line in columns(axis_table(ap)):
            print(line.rstrip(), file=out)
        if ap.problem:
            print(f"warning: {ap.problem}", file=out)


def run_autopilot(station, args, out) -> int:
    from groundstation import autopilot as model

    ap = _observed(station, args, suggestion=args.autopilot_command == "apply")
    # the autopilot's own HEARTBEAT / EXTENDED_SYS_STATE say whether it is landed: give them a moment.
    # A disarmed HEARTBEAT alone is not waited on: its EXTENDED_SYS_STATE (PX4 sends it at 1 Hz)
    # may come a moment later and is the better judge; without one, "disarmed" is taken after 2.5 s
    station.wait(lambda: ap.heartbeat_t is not None and ap.landed_t is not None, min(args.timeout, 2.5))
    if args.autopilot_command == "show":
        if args.json:
            with station.lock:
                data = model.summary(ap, station.clock())
            print(json.dumps(data, allow_nan=False, default=_json_default), file=out, flush=True)
        else:
            _print_autopilot(station, ap, out)
        return OK
    with station.lock:
        plan = ap.plan(station.clock(), in_flight=args.in_flight)
    for s in plan.sets:
        current = "-" if s.current is None else f"{s.current:.4g}"
        print(f"{s.name:<16} {current:>10} -> {s.value:.4g}", file=out)
    if plan.refused:
        if plan.sets and "landed" in plan.refused:
            raise Failure(f"nothing sent: {plan.refused}; --in-flight sends anyway", REFUSED)
        if not plan.sets and plan.unchanged:
            print(f"nothing to apply: {plan.refused}", file=out)
            return OK
        raise Failure(f"nothing sent: {plan.refused}", REFUSED)
    if not args.yes:
        _confirm(f"send {len(plan.sets)} change(s) to {ap.description}? [y/N] ", out)
    sent = station.apply_autopilot(plan, ap.target_system)
    station.wait(lambda: not ap.applying, args.timeout + 5.0)
    refused = []
    with station.lock:
        for name in sent:
            row = ap.gains[name]
            back = "-" if row.readback is None else f"{row.readback:.4g}"
            status = row.status if row.status in (model.APPLIED, model.REFUSED) else "no answer"
            print(f"{name:<16} read back {back:>10}  {status}" + (f": {row.reason}" if row.reason else ""),
                  file=out)
            if row.status != model.APPLIED:
                refused.append(name)
    if refused:
        unanswered = all(ap.gains[n].status in (model.PENDING, model.READING) or "no answer" in ap.gains[n].reason
                         for n in refused)  # only silence: a timeout, not a refusal
        raise Failure(f"{len(refused)} of {len(sent)} refused: {', '.join(refused)}",
                      TIMEOUT if unanswered else REFUSED)
    print(f"{len(sent)} applied to {ap.description}", file=out)
    return OK


def run_tui(args) -> int:
    from groundstation.app import ArcGcsApp
    from groundstation.session import GroundStation

    if args.replay:
        from groundstation.replay import FakeVehicle, ReplayConnection, read_tlog, synthetic_flight

        if args.replay == "synthetic":
            records, description = synthetic_flight(60.0), "synthetic flight (replay)"
        else:
            try:
                records, description = read_tlog(args.replay), f"replay of {args.replay}"
            except OSError as e:
                raise Failure(f"cannot read {args.replay}: {e}", USAGE) from None
        stand_in = FakeVehicle() if args.replay == "synthetic" else None  # a recording answers nothing
        conn = ReplayConnection(records, speed=args.speed if args.speed > 0 else None, vehicle=stand_in,
                                description=description)
        stations = [GroundStation(conn)]
    else:
        if args.tlog and len(args.connection) > 1:
            raise Failure("--tlog names one file: with several links use the default log directory", USAGE)
        stations = []
        try:
            for connection in args.connection:
                stations.append(_open(args, connection))
        except Failure:
            for station in stations:
                station.stop()
            raise
    try:
        ArcGcsApp(stations).run()
    finally:
        for station in stations:
            station.stop()
    for station in stations:
        if station.tlog_path is not None:
            print(f"arc-gcs: tlog written to {station.tlog_path}", file=sys.stderr)
    return OK


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(split_connection(argv))
    args.connection = args.connection or [DEFAULT_CONNECTION]
    try:
        if args.command in (None, "tui"):
            return run_tui(args)
        if len(args.connection) > 1:
            raise Failure(f"{args.command} takes one connection, got {len(args.connection)}", USAGE)
        station = _open(args).start()
        try:
            if args.command == "param":
                return run_param(station, args, sys.stdout)
            if args.command == "cmd":
                return run_cmd(station, args, sys.stdout)
            if args.command == "autopilot":
                return run_autopilot(station, args, sys.stdout)
            return run_watch(station, args, sys.stdout)
        finally:
            station.stop()
    except Failure as e:
        print(f"arc-gcs: {e}", file=sys.stderr)
        return e.code
    except KeyboardInterrupt:
        return OK


if __name__ == "__main__":
    raise SystemExit(main())


def _confirm(prompt: str, out) -> None:
    """Ask on the terminal; anything but y/yes (or no terminal) sends nothing."""
    print(prompt, end="", file=out, flush=True)
    try:
        answer = input()
    except (EOFError, OSError):  # no terminal to ask on
        answer = ""
    if answer.strip().lower() not in ("y", "yes"):
        raise Failure("nothing sent: not confirmed (--yes sends without asking)", REFUSED)
