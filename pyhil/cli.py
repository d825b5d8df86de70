"""`pyhil` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .binding import BindingError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pyhil", description="PHSB VCU rig and tools")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="scripted drive through every energy and work mode")
    d.add_argument("--record", type=Path, help="write the raw input vectors (CSV) here")
    d.add_argument("--outputs", type=Path, help="write the raw outputs (CSV) here")
    b = sub.add_parser("busload", help="worst-case periodic bus load of a DBC")
    b.add_argument("--dbc", type=Path, default=None)
    args = ap.parse_args(argv)
    try:
        if args.cmd == "demo":
            from .demo import run

            return run(args.record, args.outputs)
        if args.cmd == "busload":
            from .busload import print_report

            return print_report(args.dbc)
    except (BindingError, ValueError, OSError) as exc:
        print(f"pyhil: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
