"""``schedopt drift``: integrated drift matrix M and horizontal drift residual r."""

from ..equivalent import drift_summary
from ._common import add_json_arg, add_problem_arg, add_schedule_args, fmt_matrix, load, print_json


def register(sub):
    p = sub.add_parser("drift", help="integrated equivalent-drift matrix M and residual r of a schedule",
                       description="M = integral of C_s^n(t) dt over the schedule (rows E, N, U; columns IMU "
                                   "x, y, z) [s] and r = ||M[E,N,:]||_F / (T sqrt 2).")
    add_problem_arg(p)
    add_schedule_args(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def run(args):
    problem, schedule = load(args)
    out = drift_summary(schedule, problem)
    out["schedule"] = schedule.to_dict()
    if args.json:
        print_json(out)
        return 0
    print(f"schedule: {schedule!r}")
    print(f"total {out['total_s']:.6g} s, rotations {out['rotation_s']:.6g} s")
    print("drift integral matrix M [s] (rows E, N, U; columns IMU x, y, z):")
    print(fmt_matrix(out["drift_integral_matrix_s"]))
    print(f"horizontal drift residual r = {out['horizontal_drift_residual']:.6g}  (1: one level position, 0: cancelled)")
    return 0
