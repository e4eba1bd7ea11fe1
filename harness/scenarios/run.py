"""Run a scenario: the simulator and the onboard process as two OS processes in lockstep over
loopback MAVLink (TCP for the vehicle link), with this process listening on the onboard's GCS
link (UDP) like a ground station.  Nothing is mocked: the figures come from the telemetry the
onboard sends and from the simulator's truth log.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sim.vehicle_file import resolve_vehicle
from harness.scenarios.definitions import SCENARIOS, Scenario, inertia_summary, mass_summary, vehicle_options
from sim.vehicle_file import load_vehicle


def stop_processes(procs, timeout: float = 10.0) -> None:
    """SIGTERM each process still running (the onboard saves its state on it), then wait; kill what
    does not stop within ``timeout`` s."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _truth_inertia(config, n_params: int):
    """The true inertia the estimate is compared with: diagonal, or all six (Jyz, Jxz, Jxy last)."""
    inertia = list(config.inertia)
    if n_params == 6:
        inertia += list(config.products)
    return inertia


def damping_summary(config, damping, bias) -> dict:
    """damping_estimate / bias_estimate (the last ARC_ACTUATOR's, None without one) and, for a
    vehicle file with aerodynamics, damping_true: its rotors' rate damping linearised at hover."""
    out = {"damping_estimate": damping, "bias_estimate": bias}
    if config.aero_on:
        from sim.aero import hover_damping

        a, af = config.aero, config.airframe
        out["damping_true"] = list(hover_damping(af.rotors, inflow_thrust=a.inflow_thrust, rotor_drag=a.rotor_drag,
                                                 flapping=a.flapping, rotor_radius=a.rotor_radius, kn=af.kn,
                                                 mass=config.mass, com=config.com))
    return out


def sim_command(scenario: Scenario, vehicle_path: str, port: int, truth_log: str, seed: int = 0):
    cmd = [sys.executable, "-m", "sim.cli", "--vehicle", str(vehicle_path), "--link", f"tcpin:127.0.0.1:{port}",
           "--rate", str(scenario.rate_hz), "--duration", str(scenario.duration), "--seed", str(seed),
           "--truth-log", truth_log]
    options = vehicle_options(scenario)
    if options["rotational_only"]:
        cmd.append("--test-stand")
    if not options["motor_dynamics"]:
        cmd.append("--no-motor-dynamics")
    for name in ("gyro_noise", "gyro_quantization", "accel_noise"):
        if options[name] is not None:
            cmd += ["--" + name.replace("_", "-"), str(options[name])]
    return cmd


def onboard_command(scenario: Scenario, vehicle_path: str, port: int, gcs_port: int, state_dir: str, params: dict):
    cmd = [sys.executable, "-m", "onboard.node.cli", "--vehicle-link", f"tcp:127.0.0.1:{port}",
           "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--airframe", str(vehicle_path), "--state-dir", state_dir,
           "--auto"]
    if scenario.test_stand:
        cmd.append("--test-stand")
    for name, value in params.items():
        cmd += ["--param", f"{name}={value}"]
    return cmd


class Telemetry:
    """What a ground station would record from the onboard's GCS link."""

    def __init__(self):
        self.inertia_t, self.inertia = [], []
        self.rate_t, self.rate_errors, self.rate_rows = [], [], []
        self.mass_t, self.mass = [], []
        self.damping = self.bias = None   # the last ARC_ACTUATOR's (per axis)
        self.statustext = []
        self.monitor_t, self.monitor_flags = [], []
        self.actuator = None         # the last ARC_ACTUATOR
        self.messages = 0

    def add(self, msg) -> None:
        self.messages += 1
        kind = msg.get_type()
        if kind == "ARC_INERTIA":
            self.inertia_t.append(msg.time_boot_ms * 1e-3)
            self.inertia.append(list(msg.inertia) + list(msg.products))
        elif kind == "ARC_RATE_LOOP":
            self.rate_t.append(msg.time_boot_ms * 1e-3)
            self.rate_errors.append(tuple(m - r for m, r in zip(msg.rate_meas, msg.rate_ref)))
            self.rate_rows.append((list(msg.rate_des), list(msg.rate_ref), list(msg.rate_meas)))
        elif kind == "ARC_MASS":
            self.mass_t.append(msg.time_boot_ms * 1e-3)
            self.mass.append((msg.mass, msg.variance, msg.flags))
        elif kind == "ARC_ACTUATOR":
            self.damping, self.bias = list(msg.damping), list(msg.bias)
            self.actuator = msg
        elif kind == "STATUSTEXT":
            self.statustext.append(msg.text)
        elif kind == "ARC_MONITOR":
            self.monitor_t.append(msg.time_boot_ms * 1e-3)
            self.monitor_flags.append(msg.flags)


def run_scenario(name: str, vehicle: str | None = None, params: dict | None = None, seed: int = 0,
                 duration: float | None = None, wall_timeout: float = 600.0, keep_dir: str | None = None,
                 same_core: bool = True) -> dict:
    """Run one scenario end to end and return its summary dict (the --json object).

    ``composite`` is two runs with the same seed (so the same noise and the same inputs), MRAC
    (ARC_CTRL = 1) and composite adaptation (ARC_CTRL = 2), compared on the tracking error."""
    if name == "composite" and "ARC_CTRL" not in (params or {}):
        runs = {}
        for label, ctrl in (("mrac", 1), ("composite", 2)):
            runs[label] = run_scenario(name, vehicle, {**(params or {}), "ARC_CTRL": ctrl}, seed, duration,
                                       wall_timeout, None if keep_dir is None else os.path.join(keep_dir, label),
                                       same_core)
        result = dict(runs["composite"])
        result["tracking_rms_mrac"] = runs["mrac"]["tracking_rms"]
        result["tracking_rms_composite"] = runs["composite"]["tracking_rms"]
        result["tracking_rms_ratio"] = max(c / m for c, m in zip(result["tracking_rms_composite"],
                                                                 result["tracking_rms_mrac"]) if m > 0)
        result["inertia_error_pct_mrac"] = runs["mrac"]["inertia_error_pct"]
        result["wall_time_s"] = runs["mrac"]["wall_time_s"] + runs["composite"]["wall_time_s"]
        result["_telemetry_mrac"] = runs["mrac"]["_telemetry"]
        result["_telemetry_composite"] = runs["composite"]["_telemetry"]
        return result
    return _run_one(name, vehicle, params, seed, duration, wall_timeout, keep_dir, same_core)


def _run_one(name, vehicle, params, seed, duration, wall_timeout, keep_dir, same_core=True) -> dict:
    from protocol.links import open_link

    scenario, vehicle_path, config, all_params = scenario_setup(name, vehicle, params, duration)

    workdir = keep_dir or tempfile.mkdtemp(prefix=f"arc-{name}-")
    Path(workdir).mkdir(parents=True, exist_ok=True)
    if scenario.payload:
        vehicle_path = with_payload(vehicle_path, config, scenario, workdir)
    truth_log = os.path.join(workdir, "truth.jsonl")
    state_dir = os.path.join(workdir, "state")
    port = free_port()
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)
    gcs_port = gcs.port.getsockname()[1]
    gcs.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    logs = {k: open(os.path.join(workdir, f"{k}.log"), "w") for k in ("sim", "onboard")}
    started = time.monotonic()
    sim = subprocess.Popen(sim_command(scenario, vehicle_path, port, truth_log, seed), stdout=logs["sim"],
                           stderr=subprocess.STDOUT, env=env)
    onboard = subprocess.Popen(onboard_command(scenario, vehicle_path, port, gcs_port, state_dir, all_params),
                               stdout=logs["onboard"], stderr=subprocess.STDOUT, env=env)
    if same_core:
        # In lockstep the two processes never run at once: on one core they hand over without a
        # cross-CPU wake-up (~40 us per step on a 2-core KVM machine, see harness.affinity).
        from harness.affinity import least_busy_cpu, pin_processes
        pin_processes((sim.pid, onboard.pid), least_busy_cpu())
    telemetry = Telemetry()
    try:
        while sim.poll() is None:
            if time.monotonic() - started > wall_timeout:
                raise TimeoutError(f"scenario {name} did not finish within {wall_timeout} s of wall time")
            if onboard.poll() is not None:
                raise RuntimeError(f"onboard process exited early with code {onboard.returncode}; "
                                   f"see {workdir}/onboard.log")
            msg = gcs.recv_match(blocking=True, timeout=0.2)
            while msg is not None:
                telemetry.add(msg)
                msg = gcs.recv_match(blocking=False)
        # Drain what is still in the socket buffer.
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            msg = gcs.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                break
            telemetry.add(msg)
    finally:
        wall = time.monotonic() - started
        stop_processes((onboard, sim))
        for handle in logs.values():
            handle.close()
        gcs.close()
    if sim.returncode not in (0, -signal.SIGTERM):
        raise RuntimeError(f"simulator exited with code {sim.returncode}; see {workdir}/sim.log")

    truth_rows = [json.loads(line) for line in open(truth_log)] if os.path.exists(truth_log) else []
    summary = summarise(name, scenario, config, all_params, telemetry, truth_rows, wall_time_s=wall,
                        transport="mavlink-tcp")
    summary["workdir"] = workdir
    return summary


def scenario_setup(name: str, vehicle: str | None = None, params: dict | None = None,
                   duration: float | None = None):
    """(scenario with ``duration`` applied, vehicle file path, its VehicleConfig, the onboard's
    parameters: the scenario's, then ``params``)."""
    base = SCENARIOS[name]
    scenario = Scenario(**{**base.__dict__, **({"duration": duration} if duration else {})})
    vehicle_path = resolve_vehicle(vehicle or scenario.vehicle)
    return scenario, vehicle_path, load_vehicle(vehicle_path), {**scenario.params, **(params or {})}


def summarise(name: str, scenario: Scenario, config, all_params: dict, telemetry: Telemetry, truth_rows: list,
              *, wall_time_s: float, transport: str) -> dict:
    """The scenario's summary (the --json object) from what a ground station recorded and the
    simulator's truth rows (pure: no processes, no files)."""
    truth = _truth_inertia(config, int(all_params.get("ARC_PARAMS", 3)))
    summary = {
        "scenario": name,
        "description": scenario.description,
        "vehicle": config.name,
        "sim_time_s": truth_rows[-1]["t"] if truth_rows else 0.0,
        "wall_time_s": wall_time_s,
        "transport": transport,
        "rate_hz": scenario.rate_hz,
        "params": all_params,
    }
    estimates = [h[: len(truth)] for h in telemetry.inertia]
    summary.update(inertia_summary(truth, telemetry.inertia_t, estimates, telemetry.rate_errors))
    summary.update(damping_summary(config, telemetry.damping, telemetry.bias))
    events = [e["time"] for e in scenario.payload]
    summary.update(mass_summary(telemetry.mass_t, telemetry.mass, truth_rows, events))
    if truth_rows and not scenario.test_stand:
        worst_tilt = max(_tilt_deg(row["q"]) for row in truth_rows)
        summary["max_tilt_deg"] = worst_tilt
        if worst_tilt > 80.0:
            summary["diverged"] = True
    # the drift/bursting monitor: when it first raised a flag, and the tracking error then
    caught = next((t for t, f in zip(telemetry.monitor_t, telemetry.monitor_flags) if f & 3), None)
    summary["monitor_flagged_at_s"] = caught
    if caught is not None:
        before = [max(abs(x) for x in e) for t, e in zip(telemetry.rate_t, telemetry.rate_errors) if t <= caught]
        summary["tracking_error_at_flag"] = max(before, default=None)
    summary.update(motor_tau_summary(telemetry.actuator, config, scenario.motor_dynamics))
    summary["telemetry_messages"] = telemetry.messages
    summary["statustext"] = telemetry.statustext[-20:]
    summary["_telemetry"] = telemetry
    summary["_truth_rows"] = truth_rows
    return summary


def motor_tau_summary(actuator, config, motor_dynamics: bool = True) -> dict:
    """The motor time constant at the end: the law's, the latest identified (None while none),
    where the law's came from, and the vehicle file's (the mean over motors; 0 without motor dynamics)."""
    from protocol.dialect import mavlink

    names = {mavlink.ARC_MOTOR_TAU_SOURCE_PARAMETER: "parameter", mavlink.ARC_MOTOR_TAU_SOURCE_ESC: "ESC",
             mavlink.ARC_MOTOR_TAU_SOURCE_RATES: "rates"}
    motors = config.motors
    per_motor = motors.time_constants or (motors.time_constant,)
    out = {"motor_tau_true": (sum(per_motor) / len(per_motor)) if motor_dynamics else 0.0,
           "motor_tau": None, "motor_tau_estimate": None, "motor_tau_source": None, "motor_tau_identified": None}
    if actuator is not None:
        est = actuator.motor_tau_estimate
        out.update(motor_tau=actuator.motor_tau, motor_tau_estimate=est if math.isfinite(est) else None,
                   motor_tau_source=names.get(actuator.motor_tau_source, str(actuator.motor_tau_source)),
                   motor_tau_identified=bool(actuator.motor_tau_identified))
    return out


def with_payload(vehicle_path, config, scenario: Scenario, workdir: str) -> str:
    """A copy of the vehicle file with the scenario's payload events appended as [[payload]] tables."""
    text = Path(vehicle_path).read_text()
    mass = scenario.payload_fraction * config.mass
    for event in scenario.payload:
        text += (f'\n[[payload]]\ntime = {event["time"]!r}\naction = "{event["action"]}"\n'
                 f'mass = {event.get("mass", mass)!r}\n')
    out = Path(workdir) / f"{Path(vehicle_path).stem}_payload.toml"
    out.write_text(text)
    return str(out)


class LiveRun:
    """The simulator and the onboard as processes, with this process on the GCS link: for tests and
    tools that talk to a live vehicle (``with LiveRun() as run: run.gcs.mav.send(...)``).

    ``realtime`` False runs lockstep (as fast as the two processes go); ``auto`` flies the
    --auto sequence; ``onboard_args`` are added to arc-onboard's command line.
    """

    def __init__(self, vehicle: str = "hummingbird", *, params: dict | None = None, auto: bool = False,
                 realtime: bool = False, test_stand: bool = False, onboard_args=(), sim_args=(),
                 workdir: str | None = None):
        from protocol.links import open_link

        self.workdir = workdir or tempfile.mkdtemp(prefix="arc-live-")
        self.vehicle_path = str(resolve_vehicle(vehicle))
        port = free_port()
        self.gcs = open_link("udpin:127.0.0.1:0", 255, 190)
        self.gcs_port = self.gcs.port.getsockname()[1]
        self.state_dir = os.path.join(self.workdir, "state")
        sim_cmd = [sys.executable, "-m", "sim.cli", "--vehicle", self.vehicle_path,
                   "--link", f"tcpin:127.0.0.1:{port}", *sim_args]
        if realtime:
            sim_cmd.append("--realtime")
        if test_stand:
            sim_cmd.append("--test-stand")
        onboard_cmd = [sys.executable, "-m", "onboard.node.cli", "--vehicle-link", f"tcp:127.0.0.1:{port}",
                       "--gcs", f"udpout:127.0.0.1:{self.gcs_port}", "--airframe", self.vehicle_path,
                       "--state-dir", self.state_dir, *onboard_args]
        if auto:
            onboard_cmd.append("--auto")
        if test_stand:
            onboard_cmd.append("--test-stand")
        for name, value in (params or {}).items():
            onboard_cmd += ["--param", f"{name}={value}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._logs = [open(os.path.join(self.workdir, f"{k}.log"), "w") for k in ("sim", "onboard")]
        self.sim = subprocess.Popen(sim_cmd, stdout=self._logs[0], stderr=subprocess.STDOUT, env=env)
        self.onboard = subprocess.Popen(onboard_cmd, stdout=self._logs[1], stderr=subprocess.STDOUT, env=env)

    def wait_for(self, predicate, timeout: float = 30.0, types=None):
        """Read GCS messages until ``predicate(msg)`` is true; returns that message (None on timeout)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.gcs.recv_match(type=types, blocking=True, timeout=0.1)
            if msg is not None and predicate(msg):
                return msg
        return None

    def stop(self) -> None:
        stop_processes((self.onboard, self.sim))
        for handle in self._logs:
            handle.close()
        self.gcs.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def _tilt_deg(q) -> float:
    w, x, y, z = q
    r33 = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(max(-1.0, min(1.0, r33))))
