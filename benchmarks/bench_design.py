"""Time of the schedule designer (python benchmarks/bench_design.py [--repeats R] [--full]).

The default cases are those the budgets were set on: the paper's 2-position problem
(every objective), a dual-axis 2-position design, and the single-axis three-position
problem at 3 and 8 positions. ``--full`` adds every shipped problem file at 2 and 3
positions with every objective, and counts the cases within budget. Prints, for each case, the median wall and CPU time (this process and the child a
design with several axis sequences forks, :mod:`schedopt.design.parallel`) of repeated
designs in one process beside its budget (2 positions <= 0.2 s, 3 positions <= 1 s, N = 8 <=
3 s, any objective), the first (cold) call of the process, and the status, heading
sigma and the share of the time spent in the final metrics
(:func:`schedopt.metrics.evaluate`, outside the designer). Where the old code path
still exists in the package it is timed in the same run: the designer's Riccati
model (:class:`schedopt.symbolic.RiccatiModel`, whose dwells are tabulated filter
steps) against the filter of the analysis core (:func:`schedopt.covariance.predict`)
it replaces in the refinement, and a Gauss-Markov design whose second refinement runs
ahead in a forked child against the same design in one process. Run it on a quiet
machine; under load compare the CPU column.
"""

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

import schedopt
from schedopt import metrics as metrics_mod
from schedopt import units
from schedopt.design import design
from schedopt.problem import load_problem

#: The repository's problem files (the benchmark runs from a checkout).
PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
#: Budgets [s] by number of positions.
BUDGET = {2: 0.2, 3: 1.0, 8: 3.0}


#: Whether the wall time of every case printed so far was within its budget.
_VERDICTS = []
#: The objectives a design can have (every one is timed by ``--full``).
OBJECTIVES = ("drift", "observability", "heading", "drift_estimation")


def _cpu():
    # This process (process_time: os.times() counts in clock ticks of 10 ms, too coarse
    # for a model evaluation) and its finished children: a design screens part of its
    # sequences or starts in a forked child (schedopt.design.parallel).
    t = os.times()
    return time.process_time() + t.children_user + t.children_system


def _timed(fn, repeats):
    walls, cpus, res = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), _cpu()
        res = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(_cpu() - c0)
    return statistics.median(walls), statistics.median(cpus), res


def _metrics_share(problem, res):
    """CPU time of the final metrics of a result [s] (they are part of every design)."""
    if res.schedule is None:
        return 0.0
    c0 = time.process_time()
    metrics_mod.evaluate(res.problem, res.schedule)
    return time.process_time() - c0


def _case(label, problem, n, objective, repeats, budget):
    run = lambda: design(problem, positions=n, objective=objective, progress=False)  # noqa: E731
    t0 = time.perf_counter()
    run()
    cold_wall = time.perf_counter() - t0
    wall, cpu, res = _timed(run, repeats)
    h = res.metrics["predicted_sigma_arcsec"]["heading"] if res.schedule is not None else float("nan")
    verdict = "ok" if wall <= budget else ("cpu ok" if cpu <= budget else "OVER")
    _VERDICTS.append(verdict == "ok")
    print(f"{label:46s} wall {wall:6.3f}  cpu {cpu:6.3f}  budget {budget:4.1f}  {verdict:6s}  cold {cold_wall:6.3f}"
          f"  metrics {_metrics_share(problem, res):5.3f}  {res.status:15s} heading {h:10.4f}\"  "
          f"runs {res.solver['ipopt_runs']:3d} iters {res.solver['iterations']:4d}", flush=True)


def _model_versus_core(problem, repeats=20):
    """Heading sigma of one schedule: the designer's model (CasADi, with gradient) and the core."""
    import casadi as ca

    from schedopt import covariance
    from schedopt.design.nlp import FamilyNLP
    from schedopt.problem import reference_schedule

    s = reference_schedule(problem)
    nlp = FamilyNLP(problem, s.axes, {"heading": 1.0})
    x = nlp.x_of(s.angles, s.dwells * (problem.alignment.fine_time - s.rotation_time) / s.dwells.sum())
    grad = ca.Function("g", [nlp._xv, nlp._par], [ca.gradient(nlp._f, nlp._xv)])
    par = nlp._params(x, None, None)
    _, model_f, _ = _timed(lambda: nlp.evaluate(x), repeats)
    _, model_g, _ = _timed(lambda: grad(x, par), repeats)
    _, core, _ = _timed(lambda: covariance.predict(problem, s), repeats)
    print(f"  heading of {problem.name}'s reference plan: designer model {model_f * 1e3:.2f} ms (with gradient "
          f"{model_g * 1e3:.2f} ms), analysis core {core * 1e3:.2f} ms: model {core / model_f:.0f}x faster "
          f"(CPU medians)")


def _refinement_ahead(problem, repeats=3):
    """A Gauss-Markov design with its second refinement run ahead in a child, and in one process.

    The one-process path (:func:`schedopt.design.designer._refine_ahead` false) is the
    previous one; the two run in turn, so that a change of the host's speed hits both.
    """
    from schedopt.design import designer

    real = designer._refine_ahead
    times = {True: [], False: []}
    sigma = {}
    try:
        for _ in range(repeats):
            for ahead in (True, False):
                designer._refine_ahead = real if ahead else (lambda prob: False)
                wall, _, res = _timed(lambda: design(problem, positions=2, objective="heading", progress=False), 1)
                times[ahead].append(wall)
                sigma[ahead] = res.metrics["predicted_sigma_arcsec"]["heading"]
    finally:
        designer._refine_ahead = real
    new, old = statistics.median(times[True]), statistics.median(times[False])
    same = "the same heading sigma" if sigma[True] == sigma[False] else "heading sigma DIFFERS"
    print(f"  2-position heading design of {problem.name}, second refinement ahead in a child: {new:.3f} s, "
          f"in one process {old:.3f} s: {old / new:.2f}x ({same}; wall medians of {repeats}, in turn)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--full", action="store_true", help="also every shipped problem at 2 and 3 positions, every objective")
    args = ap.parse_args(argv)
    paper = load_problem(PROBLEMS / "paper_two_position.toml")
    three = load_problem(PROBLEMS / "three_position_single_axis.toml")
    print(f"schedule designer, median of {args.repeats} runs after one cold run (schedopt {schedopt.__version__})")
    print("before this designer (recorded on this machine): 2 positions 0.13 s drift, 1.28 s heading; "
          "3 positions 2.67 s drift, 2.33 s heading; N = 8 about 10 s")
    for obj in OBJECTIVES:
        _case(f"2 positions, {obj} (paper_two_position)", paper, 2, obj, args.repeats, BUDGET[2])
    # The drift of the rotation axis is estimable only with a second axis: two axis
    # sequences, each with its own multi-start.
    _case("2 positions, drift_estimation (dual axis)", load_problem(PROBLEMS / "three_position_dual_axis.toml"),
          2, "drift_estimation", args.repeats, BUDGET[2])
    for obj in ("drift", "observability", "heading"):
        _case(f"3 positions, {obj} (three_position_single_axis)", three, 3, obj, args.repeats, BUDGET[3])
    for obj in ("drift", "observability", "heading"):
        _case(f"N=8, {obj} (three_position_single_axis)", three, 8, obj, 1, BUDGET[8])
    print(f"  {sum(_VERDICTS)} of {len(_VERDICTS)} cases within budget (wall time)")
    if args.full:
        print()
        print("every shipped problem (problems/*.toml), 2 and 3 positions, every objective:")
        _VERDICTS.clear()
        for path in sorted(PROBLEMS.glob("*.toml")):
            p = load_problem(path)
            for n in (2, 3):
                for obj in OBJECTIVES:
                    _case(f"{n} positions, {obj} ({path.stem})", p, n, obj, args.repeats if n == 2 else 1,
                          BUDGET[n])
        print(f"  {sum(_VERDICTS)} of {len(_VERDICTS)} cases within budget (wall time)")
    print()
    _refinement_ahead(load_problem(PROBLEMS / "mems_north_finder.toml"))
    _model_versus_core(paper)
    _model_versus_core(three)
    print(f"  (1 arcsec = {units.ARCSEC:.3e} rad)")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
