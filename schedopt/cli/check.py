"""``schedopt check PROBLEM.toml``: validate a problem file and print it with units."""

from ..problem import describe, load_problem, reference_schedule
from ._common import add_json_arg, add_problem_arg, print_json


def register(sub):
    p = sub.add_parser("check", help="validate a problem file and print it with units",
                       description="Validate a problem file; print every parsed value with its unit.")
    add_problem_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def run(args):
    problem = load_problem(args.problem)
    desc = describe(problem)
    ref = reference_schedule(problem)
    if args.json:
        print_json({"valid": True, "problem": {sec: {k: v for k, v, _ in rows} for sec, rows in desc.items()},
                    "reference_schedule": None if ref is None else ref.to_dict()})
        return 0
    print(f"{problem.source}: valid")
    for sec, rows in desc.items():
        print(f"[{sec}]")
        for k, v, unit in rows:
            if isinstance(v, float):
                v = f"{v:.6g}"
            elif isinstance(v, list) and v and isinstance(v[0], float):
                v = "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
            print(f"  {k:28s} {v}" + (f"  [{unit}]" if unit else ""))
    if ref is not None:
        print(f"reference schedule: {ref!r}, rotations {ref.rotation_time:.3f} s")
    return 0
