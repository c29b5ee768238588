"""Time of the robust and minimum-time designs (python benchmarks/bench_robust.py [--repeats R]).

Prints, for each case, the median wall and CPU (process) time of repeated designs in one
process beside its budget, and the first (cold) call:

* a robust (worst-case) 3-position design of the paper problem over 16 scenarios (a seeded
  Latin hypercube of the issue's ARW, VRW and zero-velocity-noise ranges): budget 10 s;
* a minimum-time 2-position design of the paper problem (30 arcsec, bound 600 s): budget 5 s;
* the expected (mean) 3-position design over the same 16 scenarios and the sensitivities of
  one schedule, without a budget.

The old code paths still in the package are timed in the same run: the heading sigma of a
schedule in 16 scenarios by one :func:`schedopt.covariance.predict` each against
:func:`schedopt.robust.scenario_sigmas` (shared transition matrices), and the epigraph over
all 16 scenarios solved in one programme against the constraint generation the designer uses.
Run it on a quiet machine; under load compare the CPU column.
"""

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import schedopt
from schedopt import covariance, units
from schedopt import robust as rb
from schedopt.design import design
from schedopt.problem import loads_problem
from schedopt.sensitivity import heading_sensitivities
from schedopt.uncertainty import scenarios

#: The repository's problem files (the benchmark runs from a checkout).
PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
UNCERTAINTY = """
[uncertainty]
sampling = "latin_hypercube"
samples = 16
seed = 3
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"imu.accel.vrw_ugpshz" = {min = 2, max = 10}
"filter.velocity_noise_mps" = {min = 0.0001, max = 0.001}
"""


def _paper(fine=None, uncertainty=False):
    text = (PROBLEMS / "paper_two_position.toml").read_text()
    text = text[:text.index("[reference]")] + text[text.index("[objective]"):]
    if fine is not None:
        text = text.replace("fine_s = 240.0", f"fine_s = {fine}")
    return loads_problem(text + (UNCERTAINTY if uncertainty else ""), "paper.toml")


def _timed(fn, repeats):
    walls, cpus, res = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), res


def _case(label, run, repeats, budget, describe):
    c0, t0 = time.process_time(), time.perf_counter()
    run()
    cold_wall, cold_cpu = time.perf_counter() - t0, time.process_time() - c0
    wall, cpu, res = _timed(run, repeats)
    if budget is None:
        verdict, btext = "", "   -  "
    else:
        verdict = "ok" if wall <= budget else ("cpu ok" if cpu <= budget else "OVER")
        btext = f"{budget:5.1f} "
    print(f"{label:52s} wall {wall:6.2f}  cpu {cpu:6.2f}  budget {btext} {verdict:6s}  cold {cold_wall:6.2f}  "
          f"{describe(res)}", flush=True)


def _design_text(res):
    o = res.objective
    unit = o.get("unit", "")
    return f"{res.status:15s} {o['kind']} {o['value']:.6g} {unit}  runs {res.solver['ipopt_runs']}"


def _scenario_core(problem, repeats=10):
    """One predict per scenario against the shared transition matrices of scenario_sigmas."""
    probs = [s.problem for s in scenarios(problem)]
    from schedopt.compare import standard_plans
    sch = next(p for p in standard_plans(problem).plans if p.name == "0/180/0").schedule
    _, old, a = _timed(lambda: [covariance.predict(q, sch).attitude_sigma[-1, 2] for q in probs], repeats)
    _, new, b = _timed(lambda: rb.scenario_sigmas(probs, sch), repeats)
    print(f"  heading sigma of a 3-position plan in 16 scenarios: one predict each {old * 1e3:.1f} ms, "
          f"shared transitions {new * 1e3:.1f} ms ({old / new:.1f}x; agree to "
          f"{np.max(np.abs(np.array(a) / b - 1)):.1e}; CPU medians)")


def _full_epigraph(problem):
    """The epigraph over all 16 scenarios in one programme, from the same start, against the
    designer's constraint generation (which solves it over the scenarios that are worst)."""
    from schedopt import symbolic as sy
    from schedopt.design import evaluation
    from schedopt.design.scenario_nlp import ScenarioNLP
    prob = problem.replace(family=problem.family.replace(positions=3))
    probs = [s.problem for s in scenarios(prob)]
    href = evaluation.heading_reference_variance(prob.replace(uncertainty=None))
    c0 = time.process_time()
    nlp = ScenarioNLP(prob, ("z",) * 3, [(q, sy.RiccatiModel(q)) for q in probs], "worst", href)
    build = time.process_time() - c0
    x0 = nlp.x_of(np.radians([0.0, 180.0, 0.0]), [75.33] * 3)
    c0 = time.process_time()
    sol = nlp.solve(x0, "benchmark")
    solve = time.process_time() - c0
    print(f"  epigraph over all 16 scenarios, one start: build {build:.2f} s, solve {solve:.2f} s CPU "
          f"({sol.status}, {sol.iterations} iterations, worst {np.sqrt(np.exp(sol.objective) * href) / units.ARCSEC:.3f}"
          " arcsec in the model); the designer's constraint generation holds only the worst scenarios")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"robust and minimum-time designs, median of {args.repeats} runs after one cold run "
          f"(schedopt {schedopt.__version__})")
    box = _paper(uncertainty=True)
    _case("robust 3-position, 16 scenarios (paper_two_position)",
          lambda: design(box, positions=3, objective="robust_heading", progress=False), args.repeats, 10.0,
          _design_text)
    long = _paper(fine=600.0)
    _case("min-time 2-position, 30 arcsec, bound 600 s",
          lambda: design(long, positions=2, objective="heading", min_time=True, heading_target=30 * units.ARCSEC,
                         progress=False), args.repeats, 5.0, _design_text)
    _case("expected 3-position, 16 scenarios", lambda: design(box, positions=3, objective="expected_heading",
                                                              progress=False), 1, None, _design_text)
    from schedopt.compare import standard_plans
    sch = next(p for p in standard_plans(box).plans if p.name == "0/180/0").schedule
    _case("sensitivities of 0/180/0 to the 3 noise densities",
          lambda: heading_sensitivities(box, sch), args.repeats, None,
          lambda r: " ".join(f"{i.key} {i.derivative:.4g}" for i in r.items))
    print()
    _scenario_core(box)
    _full_epigraph(box)
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
