"""Argument helpers shared by the commands."""

import json
import sys

import numpy as np

from ..problem import ProblemError, load_problem, schedule_from_args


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


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def dumps(obj):
    return json.dumps(obj, indent=2, default=_default, allow_nan=False)


def print_json(obj):
    sys.stdout.write(dumps(obj) + "\n")


def fmt_matrix(m, fmt="{:14.6f}"):
    return "\n".join("  " + " ".join(fmt.format(v) for v in row) for row in np.asarray(m))
