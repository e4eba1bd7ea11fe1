"""Regenerate ``protocol/arc_mavlink.py`` from ``arc.xml`` with pymavlink's own generator.

    python -m protocol.dialect.regenerate            # rewrite the committed module
    python -m protocol.dialect.regenerate --out DIR  # write DIR/arc_mavlink.py instead

mavgen resolves ``<include>`` relative to the including file, so arc.xml is staged in
a temporary directory beside the XML files it includes, taken from the installed
pymavlink (``pymavlink/dialects/v20``). The output therefore depends on arc.xml and
on the pymavlink version; tests/test_protocol_dialect.py checks that the committed
module is what the installed pymavlink generates.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import re
import shutil
import tempfile
from pathlib import Path

import pymavlink
from pymavlink.generator import mavgen, mavparse

HERE = Path(__file__).resolve().parent
XML = HERE / "arc.xml"
MODULE_NAME = "arc_mavlink"
COMMITTED = HERE.parent / f"{MODULE_NAME}.py"
PYMAVLINK_XML = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"

_INCLUDE = re.compile(r"<include>\s*([^<\s]+)\s*</include>")


def _stage(xml: Path, source_dir: Path, dest: Path) -> None:
    """Copy ``xml`` into ``dest`` and every file it includes (transitively) from ``source_dir``."""
    todo, seen = [xml], set()
    while todo:
        path = todo.pop()
        if path.name in seen:
            continue
        seen.add(path.name)
        shutil.copyfile(path, dest / path.name)
        todo += [source_dir / name for name in _INCLUDE.findall(path.read_text(encoding="utf-8"))]


def generate(out_dir: Path) -> Path:
    """Generate ``out_dir/arc_mavlink.py`` (MAVLink 2, Python, validated) and return its path."""
    out_dir = Path(out_dir)
    out = out_dir / f"{MODULE_NAME}.py"
    with tempfile.TemporaryDirectory() as staging:
        _stage(XML, PYMAVLINK_XML, Path(staging))
        opts = mavgen.Opts(str(out), wire_protocol=mavparse.PROTOCOL_2_0, language="Python3", validate=True)
        log = io.StringIO()
        with contextlib.redirect_stdout(log):
            ok = mavgen.mavgen(opts, [str(Path(staging) / XML.name)])
        if not ok:
            raise RuntimeError(f"mavgen failed:\n{log.getvalue()}")
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=COMMITTED.parent, help="output directory")
    args = parser.parse_args(argv)
    print(f"wrote {generate(args.out)}")


if __name__ == "__main__":
    main()
