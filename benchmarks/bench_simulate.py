"""Time the Monte Carlo simulator on the paper's 5-minute alignment.

1000 runs of ``problems/paper_two_position.toml`` (1 min coarse + 4 min fine at 100 Hz,
0/180 deg with a 7 s flip), all runs vectorised in one process, then the same with two
worker processes, against a plain loop that simulates one run at a time with the same
filter (covariance and gains recomputed for every run, as a one-run program would). The
loop is timed on a few runs and scaled to the full count.

Run: ``python benchmarks/bench_simulate.py [--runs N] [--loop-runs M] [--workers W]``;
prints wall times, runs per second, the speed-up and the peak memory.
"""

import argparse
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from schedopt.problem import load_problem, reference_schedule  # noqa: E402
from schedopt.sim import simulate  # noqa: E402


def _rss_mb(who=resource.RUSAGE_SELF):
    return resource.getrusage(who).ru_maxrss / 1024.0          # Linux reports KiB


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--loop-runs", type=int, default=5, help="runs timed in the one-at-a-time loop")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the parallel case (0: skip)")
    args = ap.parse_args(argv)

    problem = load_problem(ROOT / "problems" / "paper_two_position.toml")
    schedule = reference_schedule(problem)
    n_samples = int(round((problem.alignment.coarse_time + schedule.total) * problem.imu.sample_rate))
    print(f"problem {problem.name}: {schedule!r}, coarse {problem.alignment.coarse_time:g} s, "
          f"IMU {problem.imu.sample_rate:g} Hz ({n_samples} samples per run), "
          f"updates {problem.alignment.measurement_rate:g} Hz")

    simulate(problem, schedule, runs=2, seed=0)                   # imports and caches
    rss_before = _rss_mb()
    t0 = time.perf_counter()
    res = simulate(problem, schedule, runs=args.runs, seed=0)
    t_vec = time.perf_counter() - t0
    rss_after = _rss_mb()
    d = res.to_dict()
    print(f"vectorised, 1 process : {args.runs} runs in {t_vec:7.2f} s ({args.runs / t_vec:7.1f} runs/s); "
          f"peak RSS {rss_after:.0f} MB ({rss_after - rss_before:+.0f} MB over the {rss_before:.0f} MB before)")
    print(f"    heading 1-sigma {d['heading_error_arcsec']['one_sigma']:.2f} arcsec, predicted "
          f"{d['predicted_sigma_arcsec']['heading']:.2f}; NEES {d['nees']['mean']:.3f} "
          f"[{d['nees']['lower']:.3f}, {d['nees']['upper']:.3f}]")

    if args.workers > 1:
        t0 = time.perf_counter()
        res_w = simulate(problem, schedule, runs=args.runs, seed=0, workers=args.workers)
        t_par = time.perf_counter() - t0
        same = bool((res_w.errors == res.errors).all())
        print(f"vectorised, {args.workers} workers: {args.runs} runs in {t_par:7.2f} s "
              f"({args.runs / t_par:7.1f} runs/s); worker peak RSS {_rss_mb(resource.RUSAGE_CHILDREN):.0f} MB; "
              f"identical numbers: {same}")

    t0 = time.perf_counter()
    for i in range(args.loop_runs):
        simulate(problem, schedule, runs=1, seed=i)
    t_loop = (time.perf_counter() - t0) / args.loop_runs
    print(f"one run at a time     : {t_loop:7.3f} s per run (timed on {args.loop_runs}), "
          f"{t_loop * args.runs:7.1f} s for {args.runs} runs  [speed-up {t_loop * args.runs / t_vec:6.1f} x]")
    # Common data (ideal increments, covariance and gains) once, then the runs one by one:
    # the gain from the run axis alone.
    t0 = time.perf_counter()
    simulate(problem, schedule, runs=args.loop_runs, seed=0, chunk_size=1)
    t_one = time.perf_counter() - t0
    t_chunk = t_one / args.loop_runs
    print(f"  same, common data once: {t_chunk:7.3f} s per run, {t_chunk * args.runs:7.1f} s for {args.runs} runs  "
          f"[speed-up {t_chunk * args.runs / t_vec:6.1f} x]")
    print(f"budget: {args.runs} runs in under 60 s -> {'met' if t_vec < 60.0 else 'NOT met'} ({t_vec:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
