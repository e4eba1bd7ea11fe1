"""arc-onboard's entry point: ``--observe`` runs the observer beside a stock autopilot (observe.node),
anything else the ARC rate controller (onboard.node.cli), so the controller never imports observe."""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a == "--observe" or a.startswith("--observe=") for a in argv):
        from observe.node import main as observe_main
        return observe_main(argv)
    from onboard.node.cli import main as onboard_main
    return onboard_main(argv)


if __name__ == "__main__":
    sys.exit(main())
