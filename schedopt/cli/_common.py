"""Argument helpers shared by the commands."""

import json
import os
import re
import sys
from pathlib import Path

import numpy as np

from ..problem import ProblemError, format_assumed, load_problem, schedule_from_args

#: Options whose value is a comma-separated list of numbers that may start with a minus sign.
NUMBER_LIST_FLAGS = ("--angles", "--dwells")
_NUMBER_LIST = re.compile(r"^-\s*(\d|\.\d|inf|nan)", re.IGNORECASE)


def join_negative_values(argv):
    """``--angles -90,90`` as ``--angles=-90,90``, so argparse does not read ``-90,90`` as an option.

    Parameters
    ----------
    argv : list of str
        Command-line arguments (without the program name).
    """
    out = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in NUMBER_LIST_FLAGS and i + 1 < len(argv) and _NUMBER_LIST.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _nearest_existing(path):
    p = path.absolute()
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def check_out_path(value, kind, flag="--out"):
    """Refuse an output path that cannot be written, before any work starts.

    Parameters
    ----------
    value : str
        The path given.
    kind : str
        ``"dir"`` (a folder that is created or holds the outputs) or ``"file"``.
    flag : str
        Option name used in the message.

    Raises
    ------
    ProblemError
        The path is of the wrong kind, or its folder cannot be written.
    """
    path = Path(value)
    if kind == "dir" and path.exists() and not path.is_dir():
        raise ProblemError("command line", flag, f"{value} exists and is not a folder", "a folder to write into")
    if kind == "file":
        if path.is_dir():
            raise ProblemError("command line", flag, f"{value} is a folder", "a file name, e.g. result.json")
        if str(value).endswith(os.sep):
            raise ProblemError("command line", flag, f"{value} names a folder", "a file name, e.g. result.json")
    base = path if (kind == "dir" and path.exists()) else _nearest_existing(path.parent if kind == "file" else path)
    if not base.is_dir():
        raise ProblemError("command line", flag, f"{base} is not a folder, so {value} cannot be created",
                           "a path under a writable folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ProblemError("command line", flag, f"cannot write in {base} (permission denied)",
                           "a path under a writable folder")
    if kind == "file" and path.exists() and not os.access(path, os.W_OK):
        raise ProblemError("command line", flag, f"{value} exists and cannot be replaced (permission denied)",
                           "a writable file")


def add_progress_args(parser):
    """``--progress`` / ``--no-progress`` (default: a bar on a terminal, periodic lines otherwise)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="always show progress on stderr (a bar on a terminal, periodic lines otherwise)")
    g.add_argument("--no-progress", dest="progress", action="store_false", help="never show progress")


def _floats(flag):
    def parse(text):
        try:
            return [float(x) for x in text.split(",") if x.strip() != ""]
        except ValueError:
            raise ProblemError("command line", flag, f"cannot read {text!r}",
                               "comma-separated numbers, e.g. 0,180") from None
    return parse


def _axes(text):
    return [a.strip() for a in text.split(",") if a.strip()]


def add_problem_arg(parser):
    parser.add_argument("problem", metavar="PROBLEM.toml", help="problem file (see problems/)")


def add_schedule_args(parser):
    """``--schedule FILE | --angles A,B --dwells T,U [--axes z,x]`` and ``--ideal-rotations``."""
    g = parser.add_argument_group("schedule (default: the problem's [reference] plan)")
    g.add_argument("--schedule", metavar="FILE.json", help="schedule JSON (as written by schedopt design)")
    g.add_argument("--angles", metavar="DEG,...", help="index angles [deg], e.g. 0,180")
    g.add_argument("--dwells", metavar="S,...", help="dwell times [s], e.g. 120,120")
    g.add_argument("--axes", metavar="AXIS,...", help="gimbal axis of every position (default: the first mechanism axis)")
    g.add_argument("--ideal-rotations", action="store_true",
                   help="treat rotations as instantaneous, as the paper does")


def add_json_arg(parser):
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")


def load(args):
    """Problem and schedule named by the arguments."""
    problem = load_problem(args.problem)
    return problem, resolve_schedule(problem, args)


def resolve_schedule(problem, args):
    if args.schedule and (args.angles or args.dwells):
        raise ProblemError("command line", "--schedule", "give either --schedule or --angles/--dwells",
                           "one schedule source")
    angles = _floats("--angles")(args.angles) if args.angles else None
    dwells = _floats("--dwells")(args.dwells) if args.dwells else None
    axes = _axes(args.axes) if getattr(args, "axes", None) else None
    return schedule_from_args(problem, args.schedule, angles, dwells, axes, args.ideal_rotations)


def add_force_arg(parser):
    """``--force``: run work whose estimated time or memory is past the stated limit."""
    parser.add_argument("--force", action="store_true",
                        help="run even if the estimated time or memory is past the limit (see schedopt.budget)")


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def _finite_copy(obj, path, bad):
    """``obj`` with every non-finite number replaced by None; their paths into ``bad``."""
    if isinstance(obj, dict):
        return {k: _finite_copy(v, f"{path}.{k}" if path else str(k), bad) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_copy(v, f"{path}[{i}]", bad) for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return _finite_copy(obj.tolist(), path, bad)
    if isinstance(obj, (float, np.floating)) and not np.isfinite(obj):
        bad.append(path)
        return None
    return obj


def dumps(obj):
    """Strict JSON (``allow_nan=False``). A non-finite number that reaches the output
    anyway is written as null, and the top-level ``non_finite`` key names where and why,
    so no reader ever sees NaN or Infinity and none mistakes the null for a value."""
    try:
        return json.dumps(obj, indent=2, default=_default, allow_nan=False)
    except ValueError:
        bad = []
        clean = _finite_copy(obj, "", bad)
        if isinstance(clean, dict):
            clean["non_finite"] = {"paths": bad, "reason": "not a finite number (the model left its domain "
                                                          "there); written as null"}
        print(f"schedopt: warning: {len(bad)} non-finite value(s) written as null: {', '.join(bad[:5])}",
              file=sys.stderr)
        return json.dumps(clean, indent=2, default=_default, allow_nan=False)


def print_json(obj):
    sys.stdout.write(dumps(obj) + "\n")


def print_assumed(problem):
    """Print the line naming the problem's assumed values (nothing when it marks none).

    Parameters
    ----------
    problem : Problem
        Its ``[problem] assumed`` keys (:func:`schedopt.problem.format_assumed`).
    """
    line = format_assumed(problem)
    if line:
        print(line)


def fmt_matrix(m, fmt="{:14.6f}"):
    return "\n".join("  " + " ".join(fmt.format(v) for v in row) for row in np.asarray(m))
