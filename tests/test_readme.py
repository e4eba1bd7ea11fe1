"""The README states what the code does: its parameter list is the parameter table, and its quick
start runs exactly what .ci/run runs."""

from pathlib import Path

from protocol.params import markdown_table

ROOT = Path(__file__).resolve().parents[1]


def test_readme_parameter_list_is_the_parameter_table():
    assert markdown_table() in (ROOT / "README.md").read_text()


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    command = next(line for line in ci.splitlines() if line.startswith("python3 -m venv"))
    assert command in readme
