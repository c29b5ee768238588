"""Wall time of the schedule designer (python benchmarks/bench_design.py [--full]).

Prints: the 2-position design of the paper problem, the 3-position multi-start
designs of the single-axis three-position problem (drift with its heading
tie-break, and the problem's own heading objective), and how the time grows with
the number of positions N = 2 ... 8 (drift objective; heading objective up to N = 5,
or 8 with --full). Times are medians of repeated runs on this machine.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from schedopt import units  # noqa: E402
from schedopt.design import design  # noqa: E402
from schedopt.problem import load_problem  # noqa: E402


def _time(fn, repeats):
    walls, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), res


def _line(label, wall, res):
    sv = res.solver
    extra = ""
    if res.schedule is not None:
        angles = ", ".join(f"{a / units.DEG:.2f}" for a in res.schedule.angles)
        extra = (f" r={res.metrics['horizontal_drift_residual']:.5f} heading="
                 f"{res.metrics['predicted_sigma_arcsec']['heading']:.3f}\" angles=[{angles}] deg")
    print(f"{label:44s} {wall:8.3f} s  {res.status:15s} starts={sv['starts']:3d} runs={sv.get('ipopt_runs', 0):3d} "
          f"iters={sv['iterations']:5d}{extra}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="heading objective up to N = 8")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    paper = load_problem(ROOT / "problems" / "paper_two_position.toml")
    three = load_problem(ROOT / "problems" / "three_position_single_axis.toml")

    print("schedule designer wall time (median of", args.repeats, "runs)")
    w, r = _time(lambda: design(paper), args.repeats)
    _line("2 positions, drift (paper_two_position)", w, r)
    w, r = _time(lambda: design(paper, ideal_rotations=True), args.repeats)
    _line("2 positions, drift, ideal rotations", w, r)
    w, r = _time(lambda: design(three, objective="drift"), args.repeats)
    _line("3 positions, drift + heading tie-break", w, r)
    w, r = _time(lambda: design(three), args.repeats)
    _line("3 positions, heading (three_position_single_axis)", w, r)

    print("\ngrowth with N (three_position_single_axis, 8 seeded starts + deterministic + convex)")
    n_heading = 8 if args.full else 5
    for n in range(2, 9):
        w, r = _time(lambda: design(three, positions=n, objective="observability"), 1)
        _line(f"N={n} observability (no tie-break)", w, r)
        w, r = _time(lambda: design(three, positions=n, objective="drift"), 1)
        _line(f"N={n} drift", w, r)
        if n <= n_heading:
            w, r = _time(lambda: design(three, positions=n), 1)
            _line(f"N={n} heading", w, r)


if __name__ == "__main__":
    main()
