"""``schedopt design``: the optimal schedule of a problem, with how sure the designer is."""

import math

from .. import budget, units, validity
from ..problem import ProblemError, assumed_values, load_problem
from ..spec import OBJECTIVES, SpecError
from ._common import (add_force_arg, add_json_arg, add_problem_arg, add_progress_args, check_out_path,
                      print_assumed, print_json)


def register(sub):
    p = sub.add_parser(
        "design", help="design the optimal rotation schedule of a problem",
        description="Optimal index angles and dwell times (and gimbal axes) for the problem's objective: "
                    "multi-start IPOPT on a CasADi model, convex (cvxpy) allocations as starts and checks. "
                    "Reports the status (optimal / locally_optimal / infeasible / failed), the schedule, "
                    "its metrics from the analysis core and solver statistics. Exit status 1 when the "
                    "problem is infeasible or the solver failed.")
    add_problem_arg(p)
    p.add_argument("--positions", type=int, metavar="N", help="number of positions (default: family.positions)")
    p.add_argument("--objective", choices=OBJECTIVES,
                   help="objective (default: objective.kind of the problem); robust_heading (worst case) and "
                        "expected_heading (mean) are over the scenarios of the problem's [uncertainty]")
    p.add_argument("--min-time", action="store_true",
                   help="the shortest fine alignment, at most alignment.fine_s, whose predicted heading 1-sigma "
                        "meets the target: nominally, in every scenario (robust_heading) or on their mean "
                        "(expected_heading)")
    p.add_argument("--heading-target", type=float, metavar="ARCSEC",
                   help="heading 1-sigma target of --min-time (default: objective.heading_target_arcsec)")
    p.add_argument("--ideal-rotations", action="store_true",
                   help="treat rotations as instantaneous, as the paper does (pass it to the other commands "
                        "too when they evaluate the designed schedule)")
    p.add_argument("--starts", type=int, metavar="K", help="seeded random IPOPT starts per axis sequence "
                                                           "(default: solver.starts)")
    p.add_argument("--seed", type=int, help="seed of the random starts (default: solver.seed)")
    p.add_argument("--pareto", type=int, metavar="POINTS",
                   help="instead, a Pareto front of POINTS designs between drift cancellation and heading "
                        "accuracy (epsilon constraint on the drift residual)")
    p.add_argument("--out", metavar="DIR", help="write DIR/design.json (DIR/pareto.json with --pareto)")
    add_progress_args(p)
    add_force_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def _print_result(res):
    print(f"status: {res.status}")
    print(f"  {res.message}")
    s = res.schedule
    if s is None:
        _print_robustness(res)
        return
    print(f"schedule ({s.n_positions} positions, total {s.total:.6g} s, rotations {s.rotation_time:.6g} s):")
    print(f"  {'pos':>3s} {'axis':>4s} {'angle [deg]':>12s} {'dwell [s]':>10s}   rotation to next")
    for k, pos in enumerate(s.positions):
        rot = ""
        if k < len(s.transitions):
            t = s.transitions[k]
            rot = f"{(t.end_angle - t.start_angle) / units.DEG:+.4f} deg in {t.duration:.4f} s"
        print(f"  {k + 1:3d} {pos.axis:>4s} {pos.angle / units.DEG:12.4f} {pos.dwell:10.4f}   {rot}")
    groups = res.distinct_orientations
    if groups:
        parts = "; ".join(
            "+".join(str(i) for i in g["positions"]) + ": gimbal z/x/y "
            + "/".join(f"{v:.2f}" for v in g["gimbal_deg"]) + f" deg, {g['dwell_s']:.4g} s" for g in groups)
        print(f"distinct orientations: {len(groups)} of {s.n_positions} positions ({parts})")
    m = res.metrics
    ps = m["predicted_sigma_arcsec"]
    print(f"metrics: horizontal drift residual r = {m['horizontal_drift_residual']:.6g}; predicted 1-sigma "
          f"heading {ps['heading']:.4f}, pitch {ps['pitch']:.4f}, roll {ps['roll']:.4f} arcsec; "
          f"observability rank {m['observability_rank']} of {m['n_states']}, "
          f"min degree {m['min_observability_degree']:.3g}")
    o = res.objective
    unit = f" {o['unit']}" if o.get("unit") else ""
    print(f"objective {o['kind']}: {o['value']:.9g}{unit}")
    sv = res.solver
    print(f"solver: {sv['starts']} starts, {sv['ipopt_runs']} IPOPT runs, {sv['iterations']} iterations, "
          f"{sv['wall_s']:.3g} s; IPOPT statuses {sv['ipopt_statuses']}")
    _print_robustness(res)


def _print_robustness(res):
    """The scenario table (worst, mean, regret) and the minimum time of every plan."""
    rob = res.robustness
    if not rob:
        return
    sc = rob["scenarios"]
    if len(sc) > 1 or sc[0]["name"] != "nominal":
        print(f"over {len(sc)} scenarios (each filter matched to its scenario; heading 1-sigma [arcsec]; regret: "
              "sigma / the least sigma of these plans in the scenario):")
        print(f"  {'plan':24s} {'worst':>9s}  {'in':12s} {'mean':>9s} {'worst regret':>13s} {'mean regret':>12s}")
        for p in rob["plans"]:
            print(f"  {p['name']:24s} {p['worst_arcsec']:9.3f}  {p['worst_scenario']:12s} {p['mean_arcsec']:9.3f} "
                  f"{p['worst_regret']:13.4f} {p['mean_regret']:12.4f}")
    mt = rob.get("min_time")
    if mt:
        print(f"minimum time for {mt['target_arcsec']:g} arcsec ({rob['rule']} heading 1-sigma), plan patterns "
              "with their dwell proportions:")
        print(f"  {'designed':24s} {mt['designed_s']:9.6g} s")
        for name, v in mt["plans"].items():
            text = f"{v['min_time_s']:9.6g} s" if v["feasible"] else \
                f"{'-':>9s}   ({v['bound_heading_sigma_arcsec']:.4g} arcsec at the bound)"
            print(f"  {name:24s} {text}")
    best = res.objective.get("best_at_bound_arcsec")
    if res.schedule is None and best is not None:
        print(f"best at the bound {res.objective['time_bound_s']:g} s: {best:.6g} arcsec")



def run(args):
    # CasADi and cvxpy load only when a design runs, not with every command.
    from ..design import design, design_pareto

    if args.out:
        check_out_path(args.out, "dir")
    problem = load_problem(args.problem)
    try:
        est = budget.design(problem, args.positions, args.starts, objective=args.objective,
                            min_time=True if args.min_time else None)
        if args.pareto:
            est = budget.Estimate(f"{est.what}, {args.pareto + 1} designs", est.seconds * (args.pareto + 1), est.bytes)
        budget.enforce(est, args.force)
        return _run(args, problem, design, design_pareto)
    except SpecError as e:
        # Options given on the command line are reported under their flag names.
        flag = {"positions": "--positions", "starts": "--starts", "seed": "--seed",
                "heading_target": "--heading-target", "min_time": "--min-time"}.get(e.key)
        if flag is None:
            raise
        allowed = {"--heading-target": "--heading-target ARCSEC > 0 (or objective.heading_target_arcsec)"}
        raise ProblemError("command line", flag, e.message, allowed.get(flag, "")) from None


def _run(args, problem, design, design_pareto):
    if args.pareto is not None and args.min_time:
        raise ProblemError("command line", "--pareto", "cannot be combined with --min-time",
                           "one of --pareto POINTS and --min-time")
    if args.pareto is not None:
        front = design_pareto(problem, args.pareto, positions=args.positions, ideal_rotations=args.ideal_rotations,
                              starts=args.starts, seed=args.seed, progress=args.progress)
        ok = all(r.success for r in front)
        out = {"status": "ok" if ok else "incomplete", "points": [r.to_dict() for r in front]}
        if args.out:
            from pathlib import Path

            from .._io import atomic_write_text
            from ._common import dumps
            atomic_write_text(Path(args.out) / "pareto.json", dumps(out) + "\n")
        if args.json:
            print_json(out)
        else:
            print(f"Pareto front, {len(front)} points (r: horizontal drift residual):")
            for r in front:
                if r.success:
                    print(f"  {r.status:16s} r = {r.metrics['horizontal_drift_residual']:.6g}  heading "
                          f"{r.metrics['predicted_sigma_arcsec']['heading']:.4f} arcsec  {r.schedule!r}")
                else:
                    print(f"  {r.status:16s} {r.message}")
        return 0 if ok else 1
    target = None
    if args.heading_target is not None:
        if not (args.min_time or problem.objective.min_time):
            # A design that is not minimum-time has no use for a target: refuse it rather
            # than design something else than what was asked.
            raise ProblemError("command line", "--heading-target", "only a minimum-time design uses a heading target",
                               "--min-time --heading-target ARCSEC (or objective.min_time = true in the file)")
        if not (math.isfinite(args.heading_target) and args.heading_target > 0):
            raise ProblemError("command line", "--heading-target", f"{args.heading_target!r}",
                               "a heading 1-sigma > 0 [arcsec]")
        target = args.heading_target * units.ARCSEC
    res = design(problem, positions=args.positions, objective=args.objective,
                 ideal_rotations=args.ideal_rotations, starts=args.starts, seed=args.seed, progress=args.progress,
                 min_time=True if args.min_time else None, heading_target=target)
    if args.out:
        path = res.save(args.out)
        if not args.json:
            print(f"wrote {path}")
    warnings = (res.metrics or {}).get("warnings") or validity.check(res.problem)
    if args.json:
        print_json(dict(res.to_dict(), warnings=warnings, assumed=assumed_values(res.problem)))
    else:
        _print_result(res)
        print_assumed(res.problem)
        for line in validity.format_warnings(warnings):
            print(line)
    return 0 if res.success else 1
