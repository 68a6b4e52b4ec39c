"""``qpservo`` command line: a thin dispatcher.

Each command group lives in its own module and registers itself with
``add_commands(subparsers)``. Groups provided by other packages (the simulated
world's ``qpservo sim ...``) are found through the ``qpservo.cli`` entry-point
group, so qpservo never imports them directly.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib.metadata import entry_points

# modules of this package that add command groups (each has add_commands(subparsers))
_BUILTIN = [
    "qpservo.cli.relations",
    "qpservo.cli.select",
    "qpservo.cli.run",
    "qpservo.cli.bench",
    "qpservo.cli.train",
]


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr, exit status 2 (sub-commands inherit it)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="qpservo",
        description="Calibration-free, constraint-safe stereo visual servoing.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _BUILTIN:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue  # a command group not built yet
        module.add_commands(sub)
    for ep in entry_points(group="qpservo.cli"):
        try:
            add = ep.load()
        except ModuleNotFoundError as exc:
            if not ep.value.startswith(f"{exc.name}:"):
                raise
            continue  # the providing module is not built yet
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
