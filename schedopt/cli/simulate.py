"""``schedopt simulate``: Monte Carlo validation of a schedule with the built-in Kalman alignment."""

from .. import budget, units, validity
from ..problem import assumed_values
from ..sim import simulate
from ..recording import FORMATS
from ..sim.montecarlo import OPTIONS
from ._common import (add_force_arg, add_json_arg, add_problem_arg, add_progress_args, add_schedule_args,
                      check_out_path, dumps, load, print_assumed, print_json)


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
    p.add_argument("--fixed-errors", action="store_true",
                   help="one IMU: the constant errors drawn once (run 0's, or the [truth] section's fixed biases) "
                        "for every run, only the noise redrawn; the mean is then the unit's repeatable offset and "
                        "the std its scatter")
    p.add_argument("--record", action="store_true",
                   help="keep time histories (written with --json / --out); with --format, also write the IMU "
                        "data of runs as recorded files that schedopt align reads")
    g = p.add_argument_group("recorded files (with --record --format)")
    g.add_argument("--format", choices=FORMATS, help="write the IMU data of --record-runs runs in this format")
    g.add_argument("--record-dir", metavar="DIR", default="recordings",
                   help="folder of the recorded files (default: recordings)")
    g.add_argument("--record-runs", type=int, default=1, metavar="K",
                   help="record runs 0 .. K-1 (default 1)")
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


_EXTENSIONS = {"psins-mat": ".mat", "csv": ".csv", "npz": ".npz", "hdf5": ".h5"}


def _write_recordings(args, problem, schedule):
    """Write the IMU data of runs 0 .. K-1 (atomically, one file each); their paths."""
    from pathlib import Path

    from ..recording import write
    from ..sim.recorder import record
    runs = range(min(args.record_runs, args.runs))
    recs = record(problem, schedule, runs=runs, seed=args.seed, progress=args.progress, initial=args.initial,
                  filter_model=args.filter_model, fixed_errors=args.fixed_errors)
    folder = Path(args.record_dir)
    paths = []
    for i, rec in zip(runs, recs):
        path = folder / f"{problem.name}_seed{args.seed}_run{i}{_EXTENSIONS[args.format]}"
        write(rec, path)
        paths.append(str(path))
    return paths


def run(args):
    _check("--runs", args.runs, 1)
    _check("--seed", args.seed, 0)
    _check("--workers", args.workers, 1)
    if args.out:
        check_out_path(args.out, "file")
    if args.format and not args.record:
        from ..problem import ProblemError
        raise ProblemError("command line", "--format", "writes recorded IMU files only with --record",
                           "--record --format FORMAT")
    if args.format:
        _check("--record-runs", args.record_runs, 1)
        check_out_path(args.record_dir, "dir", "--record-dir")
    problem, schedule = load(args)
    budget.enforce(budget.simulate(problem, schedule, args.runs, args.workers), args.force)
    res = simulate(problem, schedule, runs=args.runs, seed=args.seed, record=args.record, progress=args.progress,
                   workers=args.workers, initial=args.initial, filter_model=args.filter_model,
                   fixed_errors=args.fixed_errors)
    out = res.to_dict(per_run=args.per_run)
    out["warnings"] = validity.check(problem, schedule) + validity.consistency(res)
    out["assumed"] = assumed_values(problem)
    if args.format:
        out["recordings"] = _write_recordings(args, problem, schedule)
    if args.out:
        from .._io import atomic_write_text
        atomic_write_text(args.out, dumps(out) + "\n")
    if args.json:
        print_json(out)
        return 0
    w = problem.world
    print(f"schedule: {schedule!r}")
    print(f"{res.runs} runs, seed {res.seed}, {res.wall_s:.2f} s; simulated IMU: gyro bias "
          f"{w.gyro.bias.max() / units.DPH:g} deg/h, ARW {w.gyro.noise / units.DPSH:g} deg/sqrt(h), accel bias "
          f"{w.accel.bias.max() / units.UG:g} ug, VRW {w.accel.noise / units.UGPSHZ:g} ug/sqrt(Hz)"
          + ("; one IMU (constant errors fixed, noise redrawn)" if args.fixed_errors else ""))
    if res.world.get("differs"):
        print("the simulated world differs from the filter's model: " + "; ".join(
            validity.world_differences(problem)))
    fs = out["first_stage"]
    if fs.get("mode") == "heading_free":
        hand = fs.get("handover_s")
        print("first stage: heading-free until " + (f"{hand:g} s into the fine alignment (its heading 1-sigma then "
                                                     f"{fs['stage_heading_sigma_deg']:.3g} deg), then the linear filter"
                                                     if hand is not None else
                                                     f"the end (heading 1-sigma {fs['stage_heading_sigma_deg']:.3g} "
                                                     "deg: the linear filter never took over)"))
    mean_label, std_label = ("offset", "scatter") if args.fixed_errors else ("mean", "std")
    print("achieved (Monte Carlo errors) against predicted (the filter's 1-sigma; linear: the analysis core's):")
    print(f"{'error [arcsec]':16s} {mean_label:>10s} {std_label:>10s} {'rms':>10s} {'1-sigma':>10s} "
          f"{'predicted':>10s} {'linear':>10s}")
    lin = out.get("linear_prediction_arcsec", {})
    for name in ("heading", "pitch", "roll"):
        s = out[f"{name}_error_arcsec"]
        row = [s["mean"], s["std"], s["rms"], s["one_sigma"], out["predicted_sigma_arcsec"][name], lin.get(name)]
        print(f"{name:16s} " + " ".join("       n/a" if v is None else f"{v:10.3f}" for v in row))
    if out.get("predicted_note"):
        print(f"predicted: {out['predicted_note']}")
    matched = out["nees"]["filter_matches_world"]
    for label, n in (("NEES (all states)", out["nees"]), ("NEES (attitude)", out["nees"]["attitude"])):
        if not n["consistent"]:
            verdict = "OUTSIDE the bounds"
        elif matched:
            verdict = "consistent"
        else:
            verdict = "inside the bounds, but the world is not the filter's model: no check of the filter"
        print(f"{label}: mean {n['mean']:.3f} for {n['dof']} states, 95 % bounds "
              f"[{n['lower']:.3f}, {n['upper']:.3f}]: {verdict}")
    groups = out["nees"].get("groups", {})
    if groups:
        print("NEES by state group: " + ", ".join(
            f"{g} {v['mean']:.3g} [{v['lower']:.3g}, {v['upper']:.3g}]{'' if v['consistent'] else ' OUTSIDE'}"
            for g, v in groups.items()))
    print("assumptions: " + "; ".join(res.assumptions))
    if out.get("recordings"):
        print(f"recorded IMU data of {len(out['recordings'])} run(s) (align with schedopt align FILE --problem "
              f"{args.problem} --nominal problem to reproduce the simulator's quiet-base estimate): "
              + ", ".join(out["recordings"]))
    print_assumed(problem)
    for line in validity.format_warnings(out["warnings"]):
        print(line)
    return 0
