"""Install the ARC dialect into pymavlink, so stock tools know ARC_* messages.

    python -m protocol.dialect.install            # into the installed pymavlink (this Python's)
    python -m protocol.dialect.install --check    # say whether it is installed and current
    python -m protocol.dialect.install --target DIR

Copies ``protocol/arc_mavlink.py`` to ``pymavlink/dialects/v20/arc_mavlink.py`` and ``arc.xml`` beside
it (mavgen finds it there). Afterwards ``mavlogdump.py --dialect arc_mavlink FILE.tlog``,
``mavproxy.py --dialect arc_mavlink ...`` and ``MAVLINK_DIALECT=arc_mavlink MAVLINK20=1`` programs
decode our messages. Idempotent; rerun after regenerating the dialect or upgrading pymavlink.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from protocol.dialect.regenerate import COMMITTED, MODULE_NAME, PYMAVLINK_XML, XML


def target_dir() -> Path:
    return PYMAVLINK_XML  # pymavlink/dialects/v20: the modules and the XML both live there


def installed(directory: Path) -> bool:
    module = Path(directory) / f"{MODULE_NAME}.py"
    return module.exists() and module.read_bytes() == COMMITTED.read_bytes()


def install(directory: Path) -> Path:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    dest = directory / f"{MODULE_NAME}.py"
    shutil.copyfile(COMMITTED, dest)
    shutil.copyfile(XML, directory / XML.name)
    return dest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m protocol.dialect.install", description=__doc__.splitlines()[0])
    ap.add_argument("--target", type=Path, default=None, help="directory (default: pymavlink/dialects/v20)")
    ap.add_argument("--check", action="store_true", help="only report whether it is installed and current")
    args = ap.parse_args(argv)
    directory = args.target or target_dir()
    if args.check:
        ok = installed(directory)
        print(f"{MODULE_NAME} {'installed and current' if ok else 'not installed or outdated'} in {directory}")
        return 0 if ok else 1
    print(f"installed {install(directory)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
