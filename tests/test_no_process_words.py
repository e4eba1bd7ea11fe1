"""The product, its docs and its figure tables speak of what the code does, never of how its
writing was organised: no issue numbers, no process words, no paths of the machine it was built on.

Every tracked file under the product packages, tools/, docs/ and the README is read as text
(binary files, the generated dialect module and run files holding only numbers are skipped) and
every line that matches is listed as ``file:line: text``.
"""
import json
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("onboard", "sim", "protocol", "groundstation", "harness", "tools", "docs", "README.md")
GENERATED = {"protocol/arc_mavlink.py", "protocol/dialect/arc_mavlink.py"}

# Written in pieces so that this file would not match itself if it were ever scanned.
_ISSUE = r"\bissues?[ \-_]?#?\d+"
_PROCESS = "|".join((r"\bthe " + "lead\\b(?!-)", r"\bhelper " + "engineers?\\b", r"\bowns " + "which files\\b",
                     r"\bother " + "engineers\\b", "HELPERS" + "_COMMON"))
_PATHS = "|".join(re.escape(p) for p in ("/wo" + "rk/", "/ho" + "me/", "/ro" + "ot/", "/tmp/ci" + "-check"))
PATTERN = re.compile("|".join((_ISSUE, _PROCESS, _PATHS)), re.IGNORECASE)


def hits_in(text: str) -> list:
    """(line number, line) of every line of ``text`` that names an issue, the process or a machine path."""
    return [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1) if PATTERN.search(line)]


def tracked_files() -> list:
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--", *SCANNED], cwd=ROOT, capture_output=True,
                             check=True).stdout
        names = [n for n in out.decode().split("\0") if n]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: every file on disk
        names = [str(p.relative_to(ROOT)) for top in SCANNED for p in
                 ([ROOT / top] if (ROOT / top).is_file() else (ROOT / top).rglob("*"))
                 if p.is_file() and "__pycache__" not in p.parts]
    return sorted(n for n in names if n not in GENERATED)


def _only_numbers(value) -> bool:
    if isinstance(value, dict):
        return all(_only_numbers(v) for v in value.values())
    if isinstance(value, list):
        return all(_only_numbers(v) for v in value)
    return not isinstance(value, str)


def readable_text(name: str):
    """The file's text, or None for a binary file or a run file that holds only numbers."""
    path = ROOT / name
    if not path.is_file():
        return None
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return None
    if name.startswith("docs/figures/runs/") and name.endswith(".json"):
        try:
            if _only_numbers(json.loads(text)):
                return None
        except ValueError:
            pass
    return text


def test_the_matcher_finds_issue_numbers_process_words_and_machine_paths():
    # GIVEN lines of each kind, and lines that only look alike
    bad = ["the target of issue 12", "see Issue-3 for this", "fixed in issue #4", "ask the lead first",
           "a helper engineer wrote it", "who owns which files", "what other engineers own",
           "run /work/main/.venv/bin/python", "in /home/user/arc", "/root/.cache", "cd /tmp/ci-check",
           "read docs/" + "HELPERS_COMMON.md"]
    fine = ["the leading edge", "a known issue with pymavlink 2.4", "tissue 3", "~/.local/state/arc/tlogs",
            "/tmp/arc-state", "the lead-lag term", "blocking helpers", "a lead of 0.02 s"]
    # WHEN the matcher reads them THEN it flags every bad line and none of the others
    assert [line for _, line in hits_in("\n".join(bad))] == bad
    assert hits_in("\n".join(fine)) == []


def test_the_scan_covers_the_product_and_its_docs():
    names = tracked_files()
    for top in ("onboard/", "sim/", "protocol/", "groundstation/", "harness/", "docs/"):
        assert any(n.startswith(top) for n in names), top
    assert "README.md" in names
    assert not GENERATED & set(names)


def test_no_issue_numbers_process_words_or_machine_paths():
    hits = []
    for name in tracked_files():
        text = readable_text(name)
        if text is not None:
            hits += [f"{name}:{n}: {line[:120]}" for n, line in hits_in(text)]
    assert not hits, "work-organisation words or machine paths in the product:\n" + "\n".join(hits)
