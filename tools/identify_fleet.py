"""arc-identify on drawn fleet vehicles: fly, record in every format, identify, compare with the truth.

    python -m tools.identify_fleet --seed 1 --count 10 [--first 0] [--duration S] [--keep DIR] [--json FILE]
    python -m tools.identify_fleet --shipped hummingbird,hexa [--json FILE]

Each vehicle ``index`` of the fleet of ``seed`` (harness/fleet/draw.py) is written as a vehicle file,
flown once in process (``hover``, noise seed 1000 seed + index, as ``arc-scenario fleet`` flies it),
and that one flight written as a PX4 ULog, an ArduPilot DataFlash log and a tlog at 250 Hz and, every
fifth row of it, at 50 Hz. Each of the six logs is identified as ``arc-identify LOG --airframe
VEHICLE --mass M`` does (identify.pipeline.identify_samples) and compared with what was drawn:

  250 Hz: inertia within 5 % per axis, the motor time constant within 30 %, the hover thrust within
          1 %, the mass (from the airframe's kn) within 2 %, the held-out R^2 >= 0.9 on every axis;
   50 Hz: the effectiveness within 10 % per axis; the lag of each axis and the motor time constant
          (from the ESC speeds where logged) reported not identifiable or, where a 50 Hz log fixes
          them (motors slower than two periods, 40 ms), within 30 % of the drawn T (``lag``;
          ``lag_not_identifiable`` counts the logs that report no axis lag).

The truths: inertia the parts' (diagonal about the CoM); motor T the drawn mean time constant; the
hover thrust the normalised command that holds the true weight: with ESC telemetry (the onboard
divides each motor's gain out) m g / (n kn n_max^2), without it the mean square of the simulator's
hover controls (its motors' gains K_i in them, and each rotor's own share of the weight); the
effectiveness the torque per unit normalised command over J,
authority mean(K_i^2) / J (identify.authority). Prints a table, and the JSON with ``--json``.

``--shipped``: the shipped vehicles named, flown the same way, identified from their 250 Hz ULog,
and the PX4, ArduPilot and ARC gains designed from the identified model with their closed-loop
checks (rise time within 20 % of the target, overshoot at most 15 %, phase margin at least 45 deg).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

G = 9.80665
FORMATS = (".ulg", ".bin", ".tlog")
TARGETS_250 = {"inertia_pct": 5.0, "motor_tau_pct": 30.0, "hover_pct": 1.0, "mass_pct": 2.0, "r2_min": 0.9}
TARGETS_50 = {"effectiveness_pct": 10.0}


# ---------------------------------------------------------------- functional core

def truth_of(drawn) -> dict:
    """What a drawn vehicle (harness.fleet.draw.DrawnVehicle) truly is, in the units identify reports."""
    from harness.fleet.draw import motor_gains
    from identify.authority import torque_authority

    d = drawn.draw
    gains = np.array(motor_gains(d["motor_gain"], d["motor_gain_spread"], d["spread_seed"], d["rotors"]))
    t_max = d["kn"] * d["max_speed"] ** 2
    rotors = _airframe_rotors(drawn)
    authority = np.array(torque_authority([r[:2] for r in rotors], t_max, [d["km"]] * len(rotors)))
    inertia = np.array(drawn.inertia)
    # with ESC telemetry the onboard divides each motor's gain out of its command: its thrust and
    # torque commands are then what the rotors produce; without it a motor gives K_i^2 of them
    k2 = np.ones(len(gains)) if d["esc"] else gains ** 2
    hover = d["mass"] * G / (t_max * float(np.sum(k2)))
    if not d["esc"]:
        # without ESC telemetry the command carries each motor's gain: the hover collective is the
        # mean of the squared commands that hold the weight with no torque, which differ per rotor
        # where the shares do (a long quad's front and rear): the simulator's own hover controls
        hover = float(np.mean(np.square(_hover_controls(drawn))))
    return {"mass": d["mass"], "inertia": inertia.tolist(), "motor_tau": d["motor_tau"],
            "hover_thrust": hover,
            "effectiveness": (authority * float(np.mean(k2)) / inertia).tolist(), "esc": bool(d["esc"])}


def _hover_controls(drawn):
    from sim.vehicle import Vehicle
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(drawn.text)
    try:
        return Vehicle(f.name).hover_controls()
    finally:
        Path(f.name).unlink()


def _airframe_rotors(drawn):
    from onboard.airframe import load_airframe
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(drawn.text)
    try:
        return load_airframe(f.name).rotors
    finally:
        Path(f.name).unlink()


def _pct(got, want):
    if got is None or want is None or not want:
        return None
    return 100.0 * (got - want) / want


def compare(result: dict, truth: dict, rate_hz: float) -> dict:
    """One log's identification against the truth: errors (%) and each target's pass/fail."""
    axes = [result["axes"][a] for a in ("roll", "pitch", "yaw")]
    out = {"rate_hz": rate_hz, "r2": [a["r2_holdout"] for a in axes]}
    checks = {}
    if rate_hz >= 200.0:
        inertia = result["inertia"]["value"] if result.get("inertia") else None
        out["inertia_error_pct"] = ([_pct(g, w) for g, w in zip(inertia, truth["inertia"])] if inertia else None)
        checks["inertia"] = bool(inertia) and all(abs(e) <= TARGETS_250["inertia_pct"] for e in out["inertia_error_pct"])
        mt = result.get("motor_time_constant") or {}
        out["motor_tau"] = mt.get("value")
        out["motor_tau_source"] = mt.get("source")
        out["motor_tau_error_pct"] = _pct(mt.get("value"), truth["motor_tau"])
        checks["motor_tau"] = out["motor_tau_error_pct"] is not None and \
            abs(out["motor_tau_error_pct"]) <= TARGETS_250["motor_tau_pct"]
        h = result["hover_thrust"]
        hover = h["value"] if h["identified"] else None
        if hover is not None and result["log"]["format"] == "dataflash":
            hover = hover ** 2     # ArduPilot's hover throttle; thrust = throttle^2 (MOT_THST_EXPO = 1)
        out["hover_error_pct"] = _pct(hover, truth["hover_thrust"])
        checks["hover"] = out["hover_error_pct"] is not None and abs(out["hover_error_pct"]) <= TARGETS_250["hover_pct"]
        m = result.get("mass") or {}
        out["mass_source"] = m.get("source")
        out["mass_error_pct"] = _pct(m.get("value"), truth["mass"])
        checks["mass"] = out["mass_error_pct"] is not None and abs(out["mass_error_pct"]) <= TARGETS_250["mass_pct"]
        checks["r2"] = all(r is not None and r >= TARGETS_250["r2_min"] for r in out["r2"])
    else:
        eff = [a["effectiveness"] if a["identified"] else None for a in axes]
        out["effectiveness_error_pct"] = [_pct(g, w) for g, w in zip(eff, truth["effectiveness"])]
        checks["effectiveness"] = all(e is not None and abs(e) <= TARGETS_50["effectiveness_pct"]
                                      for e in out["effectiveness_error_pct"])
        # a lag is either reported not identifiable or, where the log fixes it (motors slower than
        # two log periods), within the motor target of the drawn T: never a wrong lag
        out["lag_s"] = [a["lag_s"] if a["lag_identified"] else None for a in axes]
        out["lag_not_identifiable"] = all(not a["lag_identified"] and a["lag_s"] is None for a in axes)
        # the motor time constant too (from the ESC speeds where logged): not identified, or right
        mt = result.get("motor_time_constant") or {}
        out["motor_tau"] = mt.get("value") if mt.get("identified") else None
        out["motor_tau_source"] = mt.get("source")
        out["motor_tau_error_pct"] = _pct(out["motor_tau"], truth["motor_tau"])
        checks["lag"] = all(lag is None or abs(_pct(lag, truth["motor_tau"])) <= TARGETS_250["motor_tau_pct"]
                            for lag in out["lag_s"] + [out["motor_tau"]])
    out["checks"] = checks
    out["passed"] = all(checks.values())
    return out


def _f(x, spec="+.1f"):
    return "-" if x is None else format(x, spec)


def _lag_cell(log: dict, truth: dict) -> str:
    """50 Hz: "n/a" the lag reported not identifiable on every axis, else the worst error (%) of
    the axes that report one against the drawn motor T; "-" at 250 Hz."""
    if "lag_s" not in log:
        return "-"
    seen = [_pct(x, truth["motor_tau"]) for x in log["lag_s"] if x is not None]
    return "n/a" if not seen else format(max(seen, key=abs), "+.0f")


def table(rows: list[dict]) -> str:
    """The vehicles x logs table: errors in % (inertia the worst axis), R^2 the smallest; T at 50 Hz
    the motor time constant where the log identifies it (from the ESC speeds), else "-"."""
    head = (f"{'vehicle':28s} {'esc':3s} {'log':9s} {'J worst':>8s} {'T':>7s} {'hover':>6s} {'mass':>6s} "
            f"{'R2 min':>6s} {'eff worst':>9s} {'lag':>5s}  pass")
    lines = [head]
    for r in rows:
        for log in r["logs"]:
            c = log["checks"]
            worst = lambda v: None if not v or any(e is None for e in v) else max(v, key=abs)  # noqa: E731
            r2 = [x for x in log["r2"] if x is not None]
            lines.append(
                f"{r['name'][:28]:28s} {'yes' if r['truth']['esc'] else 'no':3s} "
                f"{log['format'] + '@' + format(log['rate_hz'], 'g'):9s} "
                f"{_f(worst(log.get('inertia_error_pct'))):>8s} {_f(log.get('motor_tau_error_pct'), '+.0f'):>7s} "
                f"{_f(log.get('hover_error_pct'), '+.2f'):>6s} {_f(log.get('mass_error_pct'), '+.2f'):>6s} "
                f"{_f(min(r2) if r2 else None, '.3f'):>6s} {_f(worst(log.get('effectiveness_error_pct'))):>9s} "
                f"{_lag_cell(log, r['truth']):>5s}"
                f"  {'ok' if log['passed'] else 'FAIL ' + ','.join(k for k, v in c.items() if not v)}")
    return "\n".join(lines)


def summary(rows: list[dict]) -> dict:
    """Per target and log kind: how many of the logs pass (and, at 50 Hz, how many report no lag)."""
    out = {}
    for r in rows:
        for log in r["logs"]:
            key = f"{log['format']}@{log['rate_hz']:g}"
            items = dict(log["checks"])
            if "lag_not_identifiable" in log:
                items["lag_not_identifiable"] = log["lag_not_identifiable"]
            for name, ok in items.items():
                p, n = out.setdefault(key, {}).get(name, (0, 0))
                out[key][name] = (p + int(ok), n + 1)
    return {k: {name: f"{p}/{n}" for name, (p, n) in v.items()} for k, v in out.items()}


# ---------------------------------------------------------------- imperative shell

def identify_file(path: Path, vehicle_path: Path, mass: float) -> dict:
    """``arc-identify path --airframe vehicle_path --mass mass --json``'s result, in process."""
    from identify.cli import _load_airframe
    from identify.logs import read_log
    from identify.pipeline import identify_samples

    airframe, gain = _load_airframe(str(vehicle_path))
    return identify_samples(read_log(str(path)), airframe=airframe, mass=mass,
                            motor_gain=gain if gain is not None else 1.0).result


LOGS = tuple((rate, suffix) for rate in (250.0, 50.0) for suffix in FORMATS)


def run_vehicle(seed: int, index: int, workdir: Path, duration: float | None = None, logs=LOGS) -> dict:
    """Fly vehicle ``index`` once, write it as each (rate Hz, suffix) of ``logs``, identify, compare
    (with the drawn vehicle file, which lists each motor's gain)."""
    from harness.fleet.draw import draw_vehicle
    from harness.logwrite import write_log
    from harness.logwrite.flight import record_flight

    drawn = draw_vehicle(seed, index)
    vehicle_path = workdir / f"{drawn.draw['name']}.toml"
    vehicle_path.write_text(drawn.text)
    truth = truth_of(drawn)
    t0 = time.perf_counter()
    top = max(rate for rate, _suffix in logs)
    flight = record_flight("hover", vehicle=str(vehicle_path), seed=1000 * seed + index, duration=duration,
                           log_rate_hz=top)
    fly_s = time.perf_counter() - t0
    entries = []
    for rate, suffix in logs:
        sub = flight if rate == top else flight.every(int(round(top / rate)))
        path = workdir / f"{drawn.draw['name']}-{rate:g}hz{suffix}"
        write_log(sub, path)
        try:
            result = identify_file(path, vehicle_path, truth["mass"])
            entry = compare(result, truth, rate)
        except Exception as exc:   # a log that cannot be identified is a failed row, said
            entry = {"rate_hz": rate, "r2": [], "checks": {"identified": False}, "passed": False,
                     "error": f"{type(exc).__name__}: {exc}"}
        entry["format"] = suffix[1:]
        entries.append(entry)
    return {"index": index, "name": drawn.draw["name"], "truth": truth, "fly_s": round(fly_s, 1),
            "wall_s": round(time.perf_counter() - t0, 1), "logs": entries}


def suggestions_for(name: str, workdir: Path, suffix: str = ".ulg", rate_hz: float = 250.0,
                    duration: float | None = None) -> dict:
    """A shipped vehicle (``name``: hummingbird, hexa, ...) flown once (``hover``), written as one log,
    identified with its vehicle file and mass, and the PX4, ArduPilot and ARC suggestions designed
    from that identified model, each with its closed-loop check (``arc-identify LOG --airframe FILE
    --mass M --json``'s ``suggestions``)."""
    from harness.logwrite import write_log
    from harness.logwrite.flight import record_flight
    from identify.cli import _load_airframe, gain_suggestions
    from identify.logs import read_log
    from identify.pipeline import identify_samples
    from sim.vehicle_file import load_vehicle, shipped_vehicle

    vehicle_path = shipped_vehicle(name)
    config = load_vehicle(vehicle_path)
    flight = record_flight("hover", vehicle=str(vehicle_path), seed=1, duration=duration, log_rate_hz=250.0)
    path = workdir / f"{name}-{rate_hz:g}hz{suffix}"
    write_log(flight if rate_hz == 250.0 else flight.every(int(round(250.0 / rate_hz))), path)
    airframe, gain = _load_airframe(str(vehicle_path))
    ident = identify_samples(read_log(str(path)), airframe=airframe, mass=config.mass,
                             motor_gain=gain if gain is not None else 1.0)
    result = ident.result
    return {"vehicle": name, "log": path.name, "inertia": (result["inertia"] or {}).get("value"),
            "inertia_truth": list(config.inertia), "axes": result["axes"],
            "suggestions": gain_suggestions(ident.models)}


def suggestions_table(rows: list[dict]) -> str:
    """Per vehicle, controller and axis: the gains and the check (rise time, overshoot, phase margin)."""
    lines = [f"{'vehicle':12s} {'design':9s} {'axis':5s} {'gains':44s} {'rise s':>7s} {'target':>6s} "
             f"{'over %':>6s} {'PM deg':>6s}  pass"]
    keys = {"px4": ("P", "I", "D", "FF"), "ardupilot": ("P", "I", "D", "FF")}
    prefix = {"px4": {"roll": "MC_ROLLRATE_", "pitch": "MC_PITCHRATE_", "yaw": "MC_YAWRATE_"},
              "ardupilot": {"roll": "ATC_RAT_RLL_", "pitch": "ATC_RAT_PIT_", "yaw": "ATC_RAT_YAW_"}}
    for r in rows:
        for design, got in r["suggestions"].items():
            params, checks = got.get("params", {}), got.get("checks", {})
            for axis, c in checks.items():
                if design in keys:
                    gains = " ".join(f"{k}={params[prefix[design][axis] + k]:.4g}" for k in keys[design])
                else:
                    gains = (f"K={params['ARC_K']:.4g} REF_TAU={params['ARC_REF_TAU']:.4g} "
                             f"MOT_TAU={params['ARC_MOT_TAU']:.4g}")
                if c.get("suggestion", True) is None:
                    lines.append(f"{r['vehicle']:12s} {design:9s} {axis:5s} none: {c['reason']}")
                    continue
                lines.append(f"{r['vehicle']:12s} {design:9s} {axis:5s} {gains:44s} {_f(c['rise_time_s'], '.3f'):>7s} "
                             f"{c['target_rise_time_s']:6.2f} {_f(c['overshoot_pct'], '.1f'):>6s} "
                             f"{_f(c['phase_margin_deg'], '.0f'):>6s}  {'ok' if c['passed'] else 'FAIL'}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="identify_fleet", description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--first", type=int, default=0, help="the first index (default 0)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the hover's 40)")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the vehicle files and logs in DIR")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the JSON (rows and summary) to FILE")
    ap.add_argument("--shipped", default=None, metavar="NAMES",
                    help="instead of the fleet: shipped vehicles (comma-separated, e.g. hummingbird,hexa) flown, "
                         "identified from their 250 Hz ULog, and the gains designed from that model")
    args = ap.parse_args(argv)
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="arc-idfleet-"))
    workdir.mkdir(parents=True, exist_ok=True)
    if args.shipped:
        rows = [suggestions_for(name.strip(), workdir, duration=args.duration) for name in args.shipped.split(",")]
        print(suggestions_table(rows))
        for r in rows:
            if r["inertia"]:
                err = ", ".join(f"{_pct(g, w):+.1f} %" for g, w in zip(r["inertia"], r["inertia_truth"]))
                print(f"{r['vehicle']}: inertia {', '.join(f'{v:.4g}' for v in r['inertia'])} kg m^2 ({err})")
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1, default=str))
        return 0 if all(c.get("passed") for r in rows for d in r["suggestions"].values()
                        for c in d.get("checks", {}).values()) else 1
    rows = []
    for index in range(args.first, args.first + args.count):
        row = run_vehicle(args.seed, index, workdir, args.duration)
        rows.append(row)
        print("\n".join(table([row]).splitlines()[(1 if len(rows) > 1 else 0):]), flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps({"rows": rows, "summary": summary(rows)}, indent=1))
    print(json.dumps(summary(rows), indent=1))
    return 0 if all(log["passed"] for r in rows for log in r["logs"]) else 1


if __name__ == "__main__":
    sys.exit(main())
