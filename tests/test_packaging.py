"""ARC installed from its wheel (not an editable install) runs: the vehicle files and the dialect are
package data, found through importlib.resources, and nothing reaches back into the checkout.

The wheel is built from a copy of the checkout, installed into a virtual environment of its own
under tmp_path, and run from a directory outside the checkout. That environment sees the
dependencies through one .pth line naming this interpreter's site-packages: a plain path line,
so the .pth files there (among them the editable install's finder) are not run.
"""
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("onboard", "sim", "protocol", "groundstation", "harness")

WHERE = """
import json, sys, pymavlink, harness.scenarios.cli, sim.vehicle_file, protocol.dialect
mods = ("onboard", "sim", "protocol", "groundstation", "harness")
print(json.dumps({
    "modules": {m: __import__(m).__file__ for m in mods},
    "hummingbird": str(sim.vehicle_file.shipped_vehicle("hummingbird")),
    "shipped": sim.vehicle_file.shipped_vehicles(),
    "pymavlink": pymavlink.__file__,
    "meta_path": [type(f).__name__ if not isinstance(f, type) else f.__name__ for f in sys.meta_path],
}))
"""


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv directory, its python, a working directory outside the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for package in PACKAGES:
        shutil.copytree(ROOT / package, src / package, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    dist = tmp / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)],
                   check=True, timeout=600, cwd=tmp, env=_clean_env())
    wheel = next(dist.glob("arc-*.whl"))

    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "shared_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True, timeout=300, cwd=tmp, env=_clean_env())
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    return venv, python, elsewhere


def test_the_installed_packages_come_from_the_wheel_and_the_dependencies_from_the_shared_venv(installed):
    venv, python, elsewhere = installed
    done = subprocess.run([str(python), "-c", WHERE], capture_output=True, text=True, cwd=elsewhere,
                          env=_clean_env(), timeout=120)
    assert done.returncode == 0, done.stderr
    where = json.loads(done.stdout)
    for module, path in where["modules"].items():
        assert Path(path).is_relative_to(venv), (module, path)
    assert Path(where["hummingbird"]).is_relative_to(venv) and Path(where["hummingbird"]).is_file()
    assert {"hummingbird", "hexa", "hummingbird_products"} <= set(where["shipped"])
    assert Path(where["pymavlink"]).is_relative_to(sysconfig.get_paths()["purelib"])
    assert not any("Editable" in name for name in where["meta_path"]), where["meta_path"]


def test_installed_arc_scenario_case1_learns_the_inertia_from_outside_the_checkout(installed):
    venv, python, elsewhere = installed
    # WHEN the installed console script runs thesis case I from a directory outside the checkout
    done = subprocess.run([str(venv / "bin" / "arc-scenario"), "case1", "--json"], capture_output=True, text=True,
                          cwd=elsewhere, env=_clean_env(), timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    print(json.dumps({k: result[k] for k in ("inertia_estimate", "inertia_error_pct", "time_to_5pct_s",
                                              "wall_time_s")}))
    # THEN it learns J as the README says: within 2 % at the end, 5 % reached within 20 s, no divergence
    assert result["transport"] == "mavlink-tcp"
    assert result["sim_time_s"] == pytest.approx(70.0, abs=0.1)
    assert result["inertia_true"] == [5.6e-3, 5.6e-3, 8.9e-3]
    assert all(abs(e) < 2.0 for e in result["inertia_error_pct"]), result["inertia_error_pct"]
    assert all(t is not None and t < 20.0 for t in result["time_to_5pct_s"]), result["time_to_5pct_s"]
    assert result["diverged"] is False
