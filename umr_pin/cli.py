"""The ``umr-pin`` command.  Each subcommand lives in :mod:`umr_pin.commands`.

Errors that umr-pin raises on purpose (:class:`umr_pin.errors.UmrError`), a missing file or an
invalid option print one line and exit 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from umr_pin import __version__
from umr_pin.commands import COMMANDS
from umr_pin.errors import UmrError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors: one line, exit 2
        self.exit(2, f"umr-pin: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="umr-pin", description=(
        "Retarget human motion onto any URDF/MJCF humanoid with a learned dense point correspondence "
        "(UMR) on Pinocchio, ProxSuite and coal."))
    parser.add_argument("--version", action="version", version=f"umr-pin {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        mod = importlib.import_module(f"umr_pin.commands.{name}")
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks and debug logging")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    logging.basicConfig(level=logging.DEBUG if debug else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except (UmrError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        if debug:
            raise
        print(f"umr-pin: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("umr-pin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
