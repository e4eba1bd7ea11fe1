"""The import contracts of pyproject.toml ([tool.importlinter]) hold, and a forbidden import breaks them.

lint-imports follows indirect imports too (a module that reaches a forbidden one through others
breaks a contract), and the standard library's modules count as external packages, so "the control
code never imports time" is a contract like the others.
"""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("onboard", "sim", "protocol", "groundstation", "harness", "identify", "observe")
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def lint_imports(tree: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(tree))  # the packages of this tree, not of an install
    done = subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=tree, env=env, capture_output=True, text=True,
                          timeout=600)
    done.output = re.sub(r"\s+", " ", done.stdout + done.stderr)  # lint-imports wraps its lines
    return done


def copy_tree(dest: Path) -> Path:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, dest / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")
    return dest


def add_import(path: Path, line: str) -> None:
    text = path.read_text()
    head, sep, rest = text.partition("from __future__ import annotations\n")
    path.write_text(head + sep + line + "\n" + rest if sep else line + "\n" + text)


def test_the_import_contracts_hold():
    done = lint_imports(ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "8 kept, 0 broken" in done.output


def test_sim_importing_onboard_breaks_the_contract_naming_the_import(tmp_path):
    # GIVEN a copy of the tree whose plant imports the controller
    tree = copy_tree(tmp_path)
    add_import(tree / "sim" / "vehicle.py", "import onboard")
    # WHEN the contracts are checked THEN that contract is broken, naming the module and the import
    done = lint_imports(tree)
    assert done.returncode != 0
    assert "sim never imports onboard BROKEN" in done.output
    assert "sim is not allowed to import onboard: - sim.vehicle -> onboard (l." in done.output
    assert "onboard never imports sim or harness KEPT" in done.output


def test_log_identification_importing_the_plant_breaks_its_contract(tmp_path):
    # GIVEN a copy of the tree whose log fit reaches into the simulator
    tree = copy_tree(tmp_path)
    add_import(tree / "identify" / "fit.py", "import sim.vehicle")
    done = lint_imports(tree)
    assert done.returncode != 0
    assert "never the plant, the harness or the ground station BROKEN" in done.output
    assert "identify is not allowed to import sim: - identify.fit -> sim.vehicle (l." in done.output


def test_control_code_importing_time_breaks_the_contract(tmp_path):
    # GIVEN a copy of the tree whose MRAC law reads the clock (a standard-library module)
    tree = copy_tree(tmp_path)
    add_import(tree / "onboard" / "control" / "mrac.py", "import time")
    done = lint_imports(tree)
    # THEN the control contract is broken by that very import
    assert done.returncode != 0
    assert "onboard.control is not allowed to import time: - onboard.control.mrac -> time (l." in done.output


def test_the_ground_station_model_importing_textual_breaks_the_contract(tmp_path):
    tree = copy_tree(tmp_path)
    add_import(tree / "groundstation" / "model.py", "import textual")
    done = lint_imports(tree)
    assert done.returncode != 0
    assert "groundstation.model is not allowed to import textual: - groundstation.model -> textual (l." in done.output


def test_the_controller_importing_the_observer_breaks_its_contract(tmp_path):
    tree = copy_tree(tmp_path)
    add_import(tree / "onboard" / "node" / "cli.py", "import observe.node  # noqa: F401")
    done = lint_imports(tree)
    assert done.returncode != 0
    assert "never import it BROKEN" in done.output
    assert "onboard.node.cli -> observe.node" in done.output
