"""``schedopt report``: a self-contained HTML report, Markdown and JSON in one folder."""

import shlex
import sys

from ..report import build_report
from ._common import add_force_arg, add_json_arg, add_problem_arg, add_progress_args, check_out_path, print_json
from .compare import (add_mc_args, add_plan_args, add_rank_args, add_robust_args, check_mc_args, enforce_simulations,
                      plans_from_args)


def register(sub):
    p = sub.add_parser(
        "report", help="write DIR/report.html (self-contained), DIR/report.md and DIR/results.json",
        description="Evaluate the plans of `schedopt compare` (with a Monte Carlo run of each unless "
                    "--no-simulate) and write a report folder atomically: report.html with embedded figures "
                    "(opens offline), report.md with figures/*.png, and results.json. An interrupted run "
                    "leaves the previous report (or none) in place.")
    add_problem_arg(p)
    add_plan_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="report folder (created or replaced)")
    p.add_argument("--no-simulate", action="store_true", help="no Monte Carlo runs (no histogram figure)")
    add_mc_args(p)
    add_rank_args(p)
    add_robust_args(p)
    p.add_argument("--title", help="report title")
    add_progress_args(p)
    add_force_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def run(args):
    check_mc_args(args)
    check_out_path(args.out, "dir")
    from ..report import check_target
    check_target(args.out)
    problem, plans = plans_from_args(args)
    if not args.no_simulate:
        enforce_simulations(plans, args)
    command = "schedopt " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["report"] else None
    rep = build_report(problem, args.out, plans, simulate=not args.no_simulate, runs=args.runs, seed=args.seed,
                       workers=args.workers, sort=args.sort, descending=args.descending,
                       progress=args.progress, title=args.title, command=command, robust=args.robust)
    files = {"html": str(rep.html), "markdown": str(rep.markdown), "results": str(rep.results)}
    if args.json:
        print_json({"out": str(rep.out_dir), "files": files, "figures": [str(f) for f in rep.figures],
                    "rows": rep.comparison.rows, "skipped": rep.comparison.skipped, "wall_s": rep.wall_s})
        return 0
    print(f"report for {problem.name}: {len(rep.comparison.rows)} plans, {len(rep.figures)} figures, "
          f"{rep.wall_s:.1f} s")
    for k, v in files.items():
        print(f"  {k:9s} {v}")
    for s in rep.comparison.skipped:
        print(f"skipped {s['name']} ({s['source']}): {s['reason']}")
    return 0
