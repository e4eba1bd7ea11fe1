"""pymavlink's ``mavlogdump.py`` with the ARC dialect: read our tlogs, ARC_* messages decoded.

    python -m protocol.logdump FLIGHT.tlog [mavlogdump options, e.g. --types ARC_INERTIA --format json]

pymavlink only loads dialects from its own package (``pymavlink.dialects.v20.NAME``); this registers
``protocol.arc_mavlink`` there (in this process only), then runs pymavlink's own mavlogdump script
unchanged with ``--dialect arc_mavlink``. To use the stock ``mavlogdump.py`` / MAVProxy / MAVExplorer
commands instead, install the dialect into pymavlink once: ``python -m protocol.dialect.install``,
then ``mavlogdump.py --dialect arc_mavlink FLIGHT.tlog`` (set ``MAVLINK20=1``).
"""
from __future__ import annotations

import runpy
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    from protocol.dialect import DIALECT_NAME, use_in_mavutil

    use_in_mavutil()
    import pymavlink

    script = Path(pymavlink.__file__).resolve().parent / "tools" / "mavlogdump.py"
    if args and not args[-1].startswith("-") and not Path(args[-1]).exists():  # the log is the last argument
        print(f"arc-logdump: no such log file: {args[-1]}", file=sys.stderr)
        return 2
    if "--dialect" not in args:
        args = ["--dialect", DIALECT_NAME, *args]
    old_argv = sys.argv
    sys.argv = [str(script), *args]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except OSError as exc:  # an unreadable log (pyserial's SerialException is one too: mavutil opens by name)
        print(f"arc-logdump: cannot read {args[-1]}: {exc}", file=sys.stderr)
        return 2
    finally:
        sys.argv = old_argv
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
