"""arc-identify: what a flight log tells about the vehicle's rate dynamics, and what it cannot.

    arc-identify LOG [--airframe FILE] [--mass KG] [--motor-gain K] [--json] [--out DIR]

LOG is a PX4 ULog (.ulg), an ArduPilot DataFlash log (.bin) or a MAVLink telemetry log (.tlog).
Exit codes: 0 done (whatever was or was not identified), 1 the identification failed, 2 the
input was refused (no such file, unreadable or truncated before its data, a bad --airframe or
--mass), 3 the log lacks what is needed (no gyro or no rate-controller command), 4 not a
multirotor (docs/identify.md).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tomllib

PROG = "arc-identify"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("log", help="flight log: .ulg, .bin or .tlog")
    ap.add_argument("--airframe", default=None, metavar="FILE",
                    help="vehicle or airframe TOML (rotor geometry, kn, max_speed; a vehicle file's [motors] gain)")
    ap.add_argument("--mass", type=float, default=None, metavar="KG",
                    help="the vehicle's mass, kg (absolute inertia, kn)")
    ap.add_argument("--motor-gain", type=float, default=None, metavar="K",
                    help="speed reached per speed commanded (default: the vehicle file's, else 1)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", default=None, metavar="DIR", help="write plots and summary.md to DIR")
    return ap


def _fail(code: int, message: str) -> int:
    print(f"{PROG}: {message}", file=sys.stderr)
    return code


def _load_airframe(path: str):
    from onboard.airframe import AirframeError, load_airframe
    try:
        airframe = load_airframe(path)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such airframe file") from None
    except (AirframeError, tomllib.TOMLDecodeError, OSError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    motors = doc.get("motors") if isinstance(doc.get("motors"), dict) else {}
    gains = motors.get("gains")
    if gains is not None:
        # per-motor gains (a thrust stand per motor): the mass and the inertia weigh each motor by its own
        if not (isinstance(gains, list) and len(gains) == airframe.n_rotors
                and all(isinstance(k, (int, float)) and math.isfinite(k) and k > 0.0 for k in gains)):
            raise ValueError(f"{path}: [motors] gains must be {airframe.n_rotors} positive numbers, one per rotor")
        return airframe, tuple(float(k) for k in gains)
    gain = motors.get("gain")
    return airframe, (float(gain) if gain is not None else None)


def gain_suggestions(models, torque_in_nm: bool = False) -> dict:
    """PX4, ArduPilot and ARC gains from the identified axes, each with its closed-loop check.
    ``torque_in_nm``: the log's command is a torque in N m (ARC's telemetry), so its effectiveness
    is per N m: PX4's and ArduPilot's rate loops output a normalised command, and gains designed on
    a per-N m plant would be off by the torque authority; only ARC's (in N m) is designed."""
    try:
        from identify import gains   # the gain design (identify/gains.py)
    except ImportError:
        return {"error": "the gain design (identify/gains.py) is not installed"}
    out = {}
    for name, design in (("px4", "design_px4"), ("ardupilot", "design_ardupilot"), ("arc", "design_arc")):
        if torque_in_nm and name != "arc":
            out[name] = {"error": "the log's command is a torque in N m (ARC's telemetry): PX4 and ArduPilot gains "
                                  "act on a normalised command; identify a PX4 or ArduPilot log for them"}
            continue
        fn = getattr(gains, design, None)
        if fn is None:
            out[name] = {"error": f"identify.gains has no {design}"}
            continue
        try:
            params, checks = fn(models)
            out[name] = {"params": params, "checks": checks}
        except Exception as exc:    # a design that cannot be made from these axes: said, not raised
            out[name] = {"error": f"{type(exc).__name__}: {exc}"}
    return out


def _text(result: dict) -> str:
    r = result
    lines = [f"{r['log']['format']} log, {r['log']['autopilot']}, {r['log']['rate_hz']:g} Hz, "
             f"{r['log']['duration_s']:g} s, airborne {r['airborne_s']:g} s ({r['log']['airborne_from']})"]
    for name, a in r["axes"].items():
        if a["identified"]:
            lo, hi = a["effectiveness_ci"]
            lag = (f"lag {1000 * a['lag_s']:.1f} ms" if a["lag_s"] is not None
                   else f"lag not identified: {a['lag_reason']}")
            lines.append(f"  {name:5s} effectiveness {a['effectiveness']:.4g} rad/s^2 per unit [{lo:.4g}, {hi:.4g}], "
                         f"R2 {a['r2_holdout']:.3f}, damping {a['damping']:.3g} 1/s, {lag}")
        else:
            lines.append(f"  {name:5s} not identifiable: {a['reason']}")
    h = r["hover_thrust"]
    if h["identified"]:
        lines.append(f"  hover thrust {h['value']:.4g} {h['unit']} [{h['ci'][0]:.4g}, {h['ci'][1]:.4g}]")
    else:
        lines.append(f"  hover thrust not identifiable: {h['reason']}")
    if r["autopilot_estimate"]:
        lines.append(f"  the autopilot's own estimate: {r['autopilot_estimate']['hover_thrust']:.4g} "
                     f"({r['autopilot_estimate']['source']})")
    if r["inertia"]:
        lines.append("  inertia " + " / ".join(f"{v:.4g}" for v in r["inertia"]["value"]) + " kg m^2")
    if r["mass"]:
        lines.append(f"  mass {r['mass']['value']:.4g} kg [{r['mass']['ci'][0]:.4g}, {r['mass']['ci'][1]:.4g}] "
                     f"from {r['mass']['source']}")
    if r["kn"]:
        lines.append(f"  kn {r['kn']:.4g} (per unit of the logged speed proxy squared)")
    mt = r["motor_time_constant"]
    if mt and mt.get("identified"):
        lines.append(f"  motor time constant {1000 * mt['value']:.1f} ms ({mt['source']})")
    for n in r["log"]["notes"]:
        lines.append(f"  note: {n}")
    for s in r["next_time"]:
        lines.append(f"  next time: {s}")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from identify.logs import LogError, read_log

    airframe = gain = None
    if args.airframe:
        try:
            airframe, gain = _load_airframe(args.airframe)
        except ValueError as exc:
            return _fail(2, str(exc))
    if args.mass is not None and not (math.isfinite(args.mass) and args.mass > 0.0):
        return _fail(2, f"--mass must be a finite mass > 0 kg, got {args.mass!r}")
    motor_gain = args.motor_gain if args.motor_gain is not None else (gain if gain is not None else 1.0)
    if not isinstance(motor_gain, tuple) and not (math.isfinite(motor_gain) and motor_gain > 0.0):
        return _fail(2, f"--motor-gain must be finite and > 0, got {motor_gain!r}")
    try:
        samples = read_log(args.log)
    except LogError as exc:
        return _fail(exc.exit_code, str(exc))
    from identify.pipeline import identify_samples
    try:
        ident = identify_samples(samples, airframe=airframe, mass=args.mass, motor_gain=motor_gain)
    except LogError as exc:
        return _fail(exc.exit_code, f"{args.log}: {exc}")
    except Exception as exc:  # never a traceback: one line, exit code 1
        return _fail(1, f"{args.log}: identification failed ({type(exc).__name__}: {exc})")
    result = ident.result
    result["suggestions"] = (gain_suggestions(ident.models, torque_in_nm=result["log"]["autopilot"] == "arc")
                             if any(m.identified["effectiveness"] for m in ident.models) else None)
    if args.out:
        from identify.output import write_out
        try:
            os.makedirs(args.out, exist_ok=True)
            result["outputs"] = write_out(args.out, ident, _text(result))
        except OSError as exc:
            return _fail(2, f"--out {args.out}: {exc.strerror or exc}")
    try:
        print(json.dumps(result, indent=1, default=str) if args.json else _text(result))
    except BrokenPipeError:     # the reader (head, a pager) went away: nothing lost, the result was made
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
