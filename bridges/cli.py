"""`swarm-bridge`: hardware bridges, one subcommand each (``mocap``: bridges/mocap.py)."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    from bridges import mocap

    ap = argparse.ArgumentParser(prog="swarm-bridge", description=__doc__.splitlines()[0].split(": ", 1)[1])
    sub = ap.add_subparsers(dest="bridge", required=True, metavar="BRIDGE")
    mocap.add_parser(sub)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
