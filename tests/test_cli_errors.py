"""Every console script refuses a bad input with one line on stderr naming what is wrong and the exit
code of docs/cli.md (2: the input was refused), never a traceback.

Input errors (a vehicle file, a parameter, a connection string, a log file) are one line,
``PROG: what is wrong``. Usage errors found by argparse (an unknown scenario, a malformed option)
are argparse's usage lines followed by one ``PROG: error: what is wrong`` line.
"""
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
SHIPPED = Path(__file__).resolve().parents[1] / "sim" / "vehicles" / "hummingbird.toml"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    text = SHIPPED.read_text()
    assert "\nmass = " in text
    lines = ["mass = -1" if line.startswith("mass = ") else line for line in text.splitlines()]
    (d / "negative_mass.toml").write_text("\n".join(lines) + "\n")
    (d / "sweep_bad_vehicle.toml").write_text('[sweep]\nvehicle = "no_such_vehicle"\nduration = 1.0\n')
    return d


def run(prog: str, *args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / prog), *args], capture_output=True, text=True, timeout=120, cwd=cwd,
                          stdin=subprocess.DEVNULL)


# (program, arguments, what the message must say); "{d}" is the directory of the bad files
INPUT_ERRORS = [
    ("arc-sim", ["--vehicle", "{d}/negative_mass.toml"], "vehicle.mass: must be > 0 kg, got -1"),
    ("arc-sim", ["--vehicle", "no_such_vehicle"], "no vehicle file 'no_such_vehicle'"),
    ("arc-sim", ["--link", "bogus:1"], "bad simulator link 'bogus:1'"),
    ("arc-scenario", ["hover", "--vehicle", "{d}/negative_mass.toml"], "vehicle.mass: must be > 0 kg, got -1"),
    ("arc-scenario", ["hover", "--vehicle", "{d}/missing.toml"], "no vehicle file"),
    ("arc-scenario", ["case1", "--param", "NO_SUCH_PARAM=1"], "unknown parameter(s): NO_SUCH_PARAM"),
    ("arc-onboard", ["--airframe", "{d}/missing.toml"], "cannot read"),
    ("arc-demo", ["--no-tui", "--vehicle", "{d}/negative_mass.toml"], "vehicle.mass: must be > 0 kg, got -1"),
    ("arc-demo", ["--no-tui", "--vehicle", "no_such_vehicle"], "no vehicle file 'no_such_vehicle'"),
    ("arc-gcs", ["bogus:x", "param", "list"], "unknown link type 'bogus'"),
    ("arc-gcs", ["udpin:127.0.0.1:notaport", "param", "list"], "port must be a whole number"),
    ("arc-logdump", ["{d}/missing.tlog"], "no such log file"),
    ("arc-report", ["no_such_scenario", "--out", "{d}/report"], "unknown scenario or figure: no_such_scenario"),
    ("arc-sweep", ["{d}/missing.toml", "--out", "{d}/sweep"], "No such file or directory"),
    ("arc-sweep", ["{d}/sweep_bad_vehicle.toml", "--out", "{d}/sweep"], "no vehicle file 'no_such_vehicle'"),
]

USAGE_ERRORS = [
    ("arc-scenario", ["no_such_scenario"], "invalid choice: 'no_such_scenario'"),
    ("arc-scenario", ["case1", "--param", "ARC_K"], "expected NAME=VALUE, got 'ARC_K'"),
    ("arc-scenario", ["case1", "--param", "ARC_K=abc"], "ARC_K: 'abc' is not a number"),
    ("arc-sim", ["--rate", "fast"], "invalid float value: 'fast'"),
    ("arc-onboard", [], "required: --airframe"),
    ("arc-bench", ["--only", "nosuch"], "unknown group(s) nosuch"),
    ("arc-bench-link", ["nosuch"], "invalid choice: 'nosuch'"),
    ("arc-sweep", ["config.toml"], "required: --out"),
]


def _ids(cases):
    return [f"{prog} {' '.join(args)}" for prog, args, _ in cases]


@pytest.mark.parametrize("prog, args, says", INPUT_ERRORS, ids=_ids(INPUT_ERRORS))
def test_a_refused_input_is_one_line_on_stderr_and_exit_code_2(files, prog, args, says):
    done = run(prog, *(a.format(d=files) for a in args), cwd=files)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"{prog}: ") and says in lines[0], lines[0]


@pytest.mark.parametrize("prog, args, says", USAGE_ERRORS, ids=_ids(USAGE_ERRORS))
def test_a_usage_error_is_argparse_usage_and_one_error_line_exit_code_2(files, prog, args, says):
    done = run(prog, *args, cwd=files)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert lines[0].startswith("usage: ")
    errors = [line for line in lines if line.startswith(f"{prog}: error: ")]
    assert errors == [lines[-1]] and says in lines[-1], done.stderr
    assert all(line.startswith(("usage: ", " ")) for line in lines[:-1]), done.stderr
