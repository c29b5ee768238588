"""The ``schedopt`` command line: thin wrappers that parse, call the library, print.

Every command lives in its own module of this package with ``register(subparsers)``
and ``run(args) -> int``. Exit status: 0 success, 2 bad input (message on stderr,
no traceback; with ``--json`` also a JSON error object on stdout), 1 a solver or run
that failed, 130 / 143 interrupted by SIGINT / SIGTERM (nothing half-written, no status
claimed for the interrupted work).
"""

import argparse
import importlib
import os
import pkgutil
import sys

from .. import __version__
from .._interrupt import Interrupted, handling, received
from ..problem import ProblemError
from ..spec import SpecError
from ._common import join_negative_values, print_json

#: Commands listed first by ``--help``; any other public module of this package with a
#: ``register`` function is a command too and follows in alphabetical order.
_FIRST = ["check", "drift", "observability", "design", "simulate", "align", "compare", "report", "study"]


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


def _error_object(e):
    """JSON form of a bad-input error: the file, the key, what is wrong and what is allowed."""
    if isinstance(e, ProblemError):
        return {"file": e.source, "key": e.key, "message": e.message, "allowed": e.allowed or None}
    return {"file": None, "key": e.key, "message": e.message, "allowed": None}


def main(argv=None):
    """Entry point of the ``schedopt`` console script; returns the exit status."""
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(join_negative_values(argv))
    try:
        with handling():
            try:
                return int(args.func(args) or 0)
            except Exception as e:
                # A library that caught the interrupt raised its own error instead (CasADi
                # wraps it in a RuntimeError where the signal arrived inside a callback of
                # a programme being built): once a signal arrived, the interrupt it is.
                if received() is not None:
                    raise Interrupted(received()) from e
                raise
    except (ProblemError, SpecError) as e:
        print(f"schedopt {args.command}: error: {e}", file=sys.stderr)
        if getattr(args, "json", False):
            out = {"error": _error_object(e)}
            if args.command == "check":
                out = {"valid": False, **out}
            print_json(out)
        return 2
    except Interrupted as e:
        print(f"schedopt {args.command}: interrupted by {e}; nothing was written for the interrupted work",
              file=sys.stderr)
        return e.exit_status
    except KeyboardInterrupt:
        print(f"schedopt {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (e.g. `| head`): stop quietly, as shell tools do.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
