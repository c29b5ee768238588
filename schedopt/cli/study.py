"""``schedopt study``: design (and simulate) every point of a study file, resumable."""

import sys

from .. import budget
from ..problem import ProblemError
from ..study import load_study, run_study
from ._common import add_force_arg, add_json_arg, add_progress_args, check_out_path, dumps, print_json


def register(sub):
    p = sub.add_parser(
        "study", help="sweep a base problem over axes (latitude, alignment time, N, ...) and design every point",
        description="Design (and optionally simulate) every point of a study file on local processes or a "
                    "Dask cluster. Finished points are appended to DIR/points.jsonl as they finish; running "
                    "the same command again resumes an interrupted study. Writes DIR/results.csv, "
                    "DIR/results.json, DIR/timing.csv and summary figures DIR/*.png.")
    p.add_argument("study", metavar="STUDY.toml", help="study file (see studies/)")
    p.add_argument("--out", metavar="DIR", help="output folder (created; resumed if it holds a journal); required "
                                                "unless --dry-run")
    p.add_argument("--workers", metavar="N", type=int,
                   help="local worker processes (default: the number of CPUs; 1 runs in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask distributed scheduler address (e.g. tcp://host:8786): run the points on that cluster")
    p.add_argument("--dry-run", action="store_true",
                   help="list the points (id, seed, values) as they are built and checked, and stop")
    add_progress_args(p)
    add_force_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def run(args):
    if args.workers is not None and args.workers < 1:
        raise ProblemError("command line", "--workers", f"got {args.workers}", "an integer >= 1")
    if args.workers is not None and args.scheduler is not None:
        raise ProblemError("command line", "--workers", "the Dask cluster decides its workers",
                           "--workers or --scheduler, not both")
    if args.out is None and not args.dry_run:
        raise ProblemError("command line", "--out", "is required", "an output folder, e.g. --out out/study")
    if args.out is not None and not args.dry_run:
        check_out_path(args.out, "dir")
    study = load_study(args.study)
    if args.dry_run:
        _dry_run(study, args.json)
        return 0
    budget.enforce(budget.study(study, args.workers), args.force)
    res = run_study(study, args.out, workers=args.workers, scheduler=args.scheduler, progress=args.progress)
    summary = res.to_dict()
    if args.json:
        print_json(summary)
    else:
        status = ", ".join(f"{k} {v}" for k, v in summary["status"].items())
        print(f"{study.name}: {summary['points']} points ({status}); computed {summary['finished']}, "
              f"resumed {summary['skipped']}, failed {summary['failed']}; {summary['backend']} backend, "
              f"{summary['workers']} workers, {summary['wall_s']:.1f} s")
        for role, path in summary["files"].items():
            print(f"  {role}: {path}")
    if res.failed:
        print(f"schedopt study: {res.failed} point(s) failed; see the status and message columns of "
              f"{summary['files']['table']}", file=sys.stderr)
        return 1
    return 0


def _dry_run(study, as_json):
    """Stream the points as they are built and checked: output starts at once and memory stays flat."""
    import sys
    points = study.points.validated()
    if not as_json:
        print(f"{study.name}: {len(study.points)} points, base {study.base_path}", flush=True)
        for p in points:
            vals = ", ".join(f"{k} = {v}" for k, v in p.params.items())
            print(f"  {p.index:4d}  {p.id}  seed {p.seed:10d}  {vals}")
        return
    # One JSON object on stdout, written point by point.
    head = {"study": study.path, "name": study.name, "fingerprint": study.fingerprint, "count": len(study.points)}
    text = dumps(head)
    sys.stdout.write(text[:text.rindex("}")].rstrip() + ',\n  "points": [')
    for i, p in enumerate(points):
        item = dumps({"point": p.index, "id": p.id, "seed": p.seed, "params": p.params}).replace("\n", "\n    ")
        sys.stdout.write(("," if i else "") + "\n    " + item)
    sys.stdout.write("\n  ]\n}\n")
