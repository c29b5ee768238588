"""``schedopt simulate``: Monte Carlo validation of a schedule with the built-in Kalman alignment."""

from .. import budget, units, validity
from ..sim import simulate
from ..sim.montecarlo import OPTIONS
from ._common import (add_force_arg, add_json_arg, add_problem_arg, add_progress_args, add_schedule_args,
                      check_out_path, dumps, load, print_json)


def register(sub):
    p = sub.add_parser(
        "simulate", help="Monte Carlo alignment runs of a schedule (truth, strapdown, Kalman filter)",
        description="Simulate the alignment on a static base: coarse alignment at position 1, then the "
                    "schedule with the zero-velocity Kalman filter, for many seeded runs. Prints the final "
                    "heading/pitch/roll errors (mean, std, RMS and the paper's 1-sigma sqrt(sum e^2/(n-1))), "
                    "the filter's predicted 1-sigma and the NEES consistency check.")
    add_problem_arg(p)
    add_schedule_args(p)
    p.add_argument("--runs", type=int, default=100, help="number of runs (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1; results do not depend on it)")
    p.add_argument("--initial", choices=OPTIONS["initial"], default="coarse",
                   help="start of the fine alignment: analytic coarse alignment (default) or errors drawn from P0")
    p.add_argument("--filter-model", choices=OPTIONS["filter_model"], default="nominal",
                   help="filter model on the nominal C_s^n, shared by all runs (default), or per run")
    p.add_argument("--record", action="store_true", help="keep time histories (written with --json / --out)")
    p.add_argument("--per-run", action="store_true", help="include every run's errors and drawn constants in the JSON")
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON result to this file (atomically)")
    add_progress_args(p)
    add_force_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def _check(flag, value, minimum):
    from ..problem import ProblemError
    if value < minimum:
        raise ProblemError("command line", flag, f"must be >= {minimum}", f"an integer >= {minimum}")


def run(args):
    _check("--runs", args.runs, 1)
    _check("--seed", args.seed, 0)
    _check("--workers", args.workers, 1)
    if args.out:
        check_out_path(args.out, "file")
    problem, schedule = load(args)
    budget.enforce(budget.simulate(problem, schedule, args.runs, args.workers), args.force)
    res = simulate(problem, schedule, runs=args.runs, seed=args.seed, record=args.record, progress=args.progress,
                   workers=args.workers, initial=args.initial, filter_model=args.filter_model)
    out = res.to_dict(per_run=args.per_run)
    out["warnings"] = validity.check(problem, schedule) + validity.consistency(res)
    if args.out:
        from .._io import atomic_write_text
        atomic_write_text(args.out, dumps(out) + "\n")
    if args.json:
        print_json(out)
        return 0
    a = problem.imu
    print(f"schedule: {schedule!r}")
    print(f"{res.runs} runs, seed {res.seed}, {res.wall_s:.2f} s; IMU: gyro bias {a.gyro.bias.max() / units.DPH:g} deg/h, "
          f"ARW {a.gyro.noise / units.DPSH:g} deg/sqrt(h), accel bias {a.accel.bias.max() / units.UG:g} ug, "
          f"VRW {a.accel.noise / units.UGPSHZ:g} ug/sqrt(Hz)")
    print(f"{'error [arcsec]':16s} {'mean':>10s} {'std':>10s} {'rms':>10s} {'1-sigma':>10s} {'predicted':>10s}")
    for name in ("heading", "pitch", "roll"):
        s = out[f"{name}_error_arcsec"]
        row = [s["mean"], s["std"], s["rms"], s["one_sigma"], out["predicted_sigma_arcsec"][name]]
        print(f"{name:16s} " + " ".join("       n/a" if v is None else f"{v:10.3f}" for v in row))
    for label, n in (("NEES (all states)", out["nees"]), ("NEES (attitude)", out["nees"]["attitude"])):
        verdict = "consistent" if n["consistent"] else "OUTSIDE the bounds"
        print(f"{label}: mean {n['mean']:.3f} for {n['dof']} states, 95 % bounds "
              f"[{n['lower']:.3f}, {n['upper']:.3f}]: {verdict}")
    print("assumptions: " + "; ".join(res.assumptions))
    for line in validity.format_warnings(out["warnings"]):
        print(line)
    return 0
