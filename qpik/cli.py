"""``qpik`` command line: one sub-command per module in :mod:`qpik.commands`.

Each command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

COMMANDS = ["info", "demo", "stream", "optimize", "check", "plot", "run", "view", "batch"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="qpik", description="Joint commands a Franka robot accepts, every time.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"qpik.commands.{name}")
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _outputs=getattr(module, "OUTPUT_FILES", ()))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from qpik.errors import QpikError

    for name in args._outputs:
        value = getattr(args, name, None)
        folder = Path(value).parent if value else None
        if folder is not None and not folder.is_dir():
            print(f"qpik {args.command}: error: --{name} {value}: no folder {folder} to write it in", file=sys.stderr)
            return 2
    try:
        return int(args._run(args) or 0)
    except (QpikError, OSError) as exc:  # OSError: a file that cannot be read or written, named by the exception
        print(f"qpik {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
