"""``schedopt compare``: one table of plans, ranked by any column."""

import argparse

from .. import budget
from ..compare import DEFAULT_DESIGN_POSITIONS, collect_plans, compare, format_robustness, format_table
from ..problem import ProblemError, assumed_values, load_problem
from ._common import (add_force_arg, add_json_arg, add_problem_arg, add_progress_args, print_assumed,
                      print_json)


def _positions(text):
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ProblemError("command line", "--design", f"cannot read {text!r}",
                           "comma-separated numbers of positions, e.g. 2,3") from None
    if not out or any(not 1 <= n <= 32 for n in out):
        raise ProblemError("command line", "--design", f"bad numbers of positions {text!r}",
                           "integers from 1 to 32, e.g. 2,3")
    return out


class _Intermixed(argparse.ArgumentParser):
    """A sub-command parser that takes its file arguments before, between or after the flags.

    Plain argparse fills every positional at the first group of them, so
    ``compare P.toml --no-design a.json`` would reject ``a.json``.
    """

    _inside = False

    def parse_known_args(self, args=None, namespace=None):
        if self._inside:
            return super().parse_known_args(args, namespace)
        self._inside = True
        try:
            return self.parse_known_intermixed_args(args, namespace)
        finally:
            self._inside = False


def add_plan_args(p):
    """Arguments that choose the plans (shared by ``compare`` and ``report``).

    Also lets the plan files stand anywhere among the flags.
    """
    p.__class__ = _Intermixed
    p.add_argument("plans", nargs="*", metavar="PROBLEM_OR_SCHEDULE",
                   help="extra plans: a schedule JSON is evaluated under PROBLEM.toml; a problem TOML "
                        "contributes its [reference] plan, evaluated under that problem")
    g = p.add_argument_group("plans")
    d = g.add_mutually_exclusive_group()
    d.add_argument("--design", metavar="N,...",
                   help="include designed plans with these numbers of positions (default "
                        + ",".join(map(str, DEFAULT_DESIGN_POSITIONS)) + ")")
    d.add_argument("--no-design", action="store_true", help="no designed plans (fast)")
    g.add_argument("--no-standard", action="store_true",
                   help="leave out the standard references 0/180, 0/120/240, 0/180/0, 0/90/180/270, z0/z180/x90")
    g.add_argument("--no-reference", action="store_true", help="leave out the problem's own [reference] plan")
    g.add_argument("--ideal-rotations", action="store_true",
                   help="treat rotations as instantaneous, as the paper does")
    g.add_argument("--design-seed", type=int, metavar="S",
                   help="seed of the designer's starts (default: the problem's)")


def add_robust_args(p):
    """``--robust`` / ``--no-robust``: the robustness section (default: where the problem has
    an ``[uncertainty]`` section or a heading target)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--robust", dest="robust", action="store_true", default=None,
                   help="add the robustness section (sigma per scenario, regret, minimum time, sensitivities); "
                        "default: where the problem has [uncertainty] or objective.heading_target_arcsec")
    g.add_argument("--no-robust", dest="robust", action="store_false", help="leave the robustness section out")


def add_rank_args(p):
    p.add_argument("--sort", metavar="COLUMN",
                   help="rank by a numeric row key, dotted for nested ones, e.g. rotation_s, "
                        "horizontal_drift_residual, predicted_sigma_arcsec.heading, mc_heading_rms_arcsec")
    p.add_argument("--descending", action="store_true", help="largest first")


def add_mc_args(p, default_runs=100):
    p.add_argument("--runs", type=int, default=default_runs, metavar="N",
                   help=f"Monte Carlo runs per plan (default {default_runs})")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="Monte Carlo seed (default 0)")
    p.add_argument("--workers", type=int, default=1, metavar="W", help="simulation worker processes (default 1)")


def check_mc_args(args):
    if args.runs < 1:
        raise ProblemError("command line", "--runs", f"{args.runs}", "an integer >= 1")
    if args.seed < 0:
        raise ProblemError("command line", "--seed", f"{args.seed}", "an integer >= 0")
    if args.workers < 1:
        raise ProblemError("command line", "--workers", f"{args.workers}", "an integer >= 1")


def plans_from_args(args):
    """Main problem and the :class:`~schedopt.compare.PlanSet` the arguments name."""
    problem = load_problem(args.problem)
    positions = [] if args.no_design else (_positions(args.design) if args.design else DEFAULT_DESIGN_POSITIONS)
    for n in positions:
        budget.enforce(budget.design(problem, n), args.force)
    plans = collect_plans(problem, args.plans, positions, standard=not args.no_standard,
                          reference=not args.no_reference, ideal_rotations=args.ideal_rotations,
                          seed=args.design_seed, progress=args.progress)
    if not plans.plans:
        raise ProblemError("command line", "plans", "no plan to compare",
                           "drop --no-standard/--no-reference/--no-design, or name schedule or problem files")
    return problem, plans


def enforce_simulations(plans, args):
    """Refuse Monte Carlo runs of all plans whose estimate is past the limit (unless --force)."""
    total = None
    for p in plans.plans:
        e = budget.simulate(p.problem, p.schedule, args.runs, args.workers)
        total = e if total is None else budget.Estimate(f"Monte Carlo runs of {len(plans.plans)} plans",
                                                        total.seconds + e.seconds, max(total.bytes, e.bytes))
    if total is not None:
        budget.enforce(total, args.force)


def register(sub):
    p = sub.add_parser(
        "compare", help="compare standard, reference, designed and given plans in one ranked table",
        description="Evaluate plans (standard references, the problem's reference plan, designed plans and "
                    "the given schedule/problem files) and print one table: rotation time, horizontal drift "
                    "residual, observability rank and weakest degree, predicted heading/pitch/roll 1-sigma "
                    "and, with --simulate, the Monte Carlo heading RMS and 1-sigma. --json prints "
                    '{"problem": name, "sort": {"column", "descending"} or null, "rows": [...], '
                    '"skipped": [...]}.')
    add_problem_arg(p)
    add_plan_args(p)
    p.add_argument("--simulate", action="store_true", help="run a Monte Carlo simulation of every plan")
    add_mc_args(p)
    add_rank_args(p)
    add_robust_args(p)
    add_progress_args(p)
    add_force_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def run(args):
    check_mc_args(args)
    problem, plans = plans_from_args(args)
    if args.simulate:
        enforce_simulations(plans, args)
    result = compare(problem, plans, simulate=args.simulate, runs=args.runs, seed=args.seed,
                     workers=args.workers, sort=args.sort, descending=args.descending,
                     progress=args.progress, robust=args.robust)
    if args.json:
        print_json(dict(result.to_dict(), assumed=assumed_values(problem)))
        return 0
    print(f"problem: {problem.name} ({problem.source})")
    if result.sort:
        print(f"ranked by {result.sort['column']} ({'largest' if result.sort['descending'] else 'smallest'} first)")
    print(format_table(result.rows))
    for s in result.skipped:
        print(f"skipped {s['name']} ({s['source']}): {s['reason']}")
    if result.robustness is not None:
        print(format_robustness(result.robustness))
    print_assumed(problem)
    for w in result.warnings:
        print(f"warning ({', '.join(w['plans'])}): {w['message']} [{w['code']}]")
    return 0
