"""The ``schedopt`` command line: thin wrappers that parse, call the library, print.

Every command lives in its own module of this package with ``register(subparsers)``
and ``run(args) -> int``. Exit status: 0 success, 2 bad input (message on stderr,
no traceback), 1 a solver or run that failed.
"""

import argparse
import importlib
import pkgutil
import sys

from .. import __version__
from ..problem import ProblemError
from ..spec import SpecError

#: Commands listed first by ``--help``; any other public module of this package with a
#: ``register`` function is a command too and follows in alphabetical order.
_FIRST = ["check", "drift", "observability", "design", "simulate", "compare", "report", "study"]


def commands():
    """Names of the command modules, in ``--help`` order."""
    found = {m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")}
    return [c for c in _FIRST if c in found] + sorted(found - set(_FIRST))


def build_parser():
    parser = argparse.ArgumentParser(
        prog="schedopt",
        description="Design and validate rotation schedules for the initial alignment of rotary SINS.")
    parser.add_argument("--version", action="version", version=f"schedopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in commands():
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


def main(argv=None):
    """Entry point of the ``schedopt`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ProblemError, SpecError) as e:
        print(f"schedopt {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"schedopt {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
