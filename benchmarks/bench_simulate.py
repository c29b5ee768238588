"""Time the Monte Carlo simulator on the paper's 5-minute alignment, against its budgets.

1000 runs of ``problems/paper_two_position.toml`` (1 min coarse + 4 min fine at 100 Hz,
0/180 deg with a 7 s flip): the compiled kernel in one process (budget 4 s) and with two
worker processes (budget 2 s), and the NumPy reference path (``kernel="numpy"``) in the
same run for the speed-up. Every figure is printed beside its budget, with runs per
second, CPU times (the machine may be shared: CPU time is the steadier figure) and the
peak memory. ``--calibrate`` measures the per-sample-run constants of
:func:`schedopt.sim.montecarlo.estimate` and prints them beside the values in the code.

Run: ``python benchmarks/bench_simulate.py [--runs N] [--numpy-runs M] [--workers W] [--calibrate]``
(about 30 s with the defaults, most of it the NumPy reference).
"""

import argparse
import os
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

from schedopt import units
from schedopt.problem import load_problem, reference_schedule
from schedopt.sim import montecarlo, simulate

ROOT = Path(__file__).resolve().parents[1]
BUDGET_ONE = 4.0        # s, 1000 runs in one process
BUDGET_TWO = 2.0        # s, 1000 runs on 2 workers
BUDGET_MEMS = 60.0      # s, 1000 runs of the MEMS problem (1 + 10 min, heading-free stage, 21 states)


def _rss_mb(who=resource.RUSAGE_SELF):
    return resource.getrusage(who).ru_maxrss / 1024.0          # Linux reports KiB


def _cpu_children():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _verdict(value, budget, runs, full):
    if runs != full:
        scaled = value * full / runs
        return f"{scaled:6.2f} s scaled to {full} runs, budget {budget:g} s: {'met' if scaled <= budget else 'NOT met'}"
    return f"budget {budget:g} s: {'met' if value <= budget else 'NOT met'}"


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--numpy-runs", type=int, default=None,
                    help="runs timed on the NumPy reference path (default --runs; 0: skip)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the parallel case (0: skip)")
    ap.add_argument("--calibrate", action="store_true", help="measure the constants of montecarlo.estimate")
    args = ap.parse_args(argv)

    problem = load_problem(ROOT / "problems" / "paper_two_position.toml")
    schedule = reference_schedule(problem)
    n_samples = int(round((problem.alignment.coarse_time + schedule.total) * problem.imu.sample_rate))
    print(f"problem {problem.name}: {schedule!r}, coarse {problem.alignment.coarse_time:g} s, "
          f"IMU {problem.imu.sample_rate:g} Hz ({n_samples} samples per run), "
          f"updates {problem.alignment.measurement_rate:g} Hz; {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start")

    _, t_first, _ = _timed(lambda: simulate(problem, schedule, runs=2, seed=0, progress=False))
    print(f"first call (imports, kernel compile or cache load): {t_first:.2f} s")
    rss_before = _rss_mb()
    res, t_one, c_one = _timed(lambda: simulate(problem, schedule, runs=args.runs, seed=0, progress=False))
    tracemalloc.start()                   # a second run for the memory: tracing slows allocations
    simulate(problem, schedule, runs=args.runs, seed=0, progress=False)
    traced = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    est = montecarlo.estimate(problem, schedule, args.runs)
    d = res.to_dict()
    print(f"compiled, 1 process  : {args.runs} runs in {t_one:6.2f} s wall, {c_one:6.2f} s CPU "
          f"({args.runs / t_one:7.1f} runs/s); {_verdict(t_one, BUDGET_ONE, args.runs, 1000)}")
    print(f"    peak memory: {traced / 1e6:.0f} MB allocated by simulate (estimate {est['bytes'] / 1e6:.0f} MB), "
          f"process RSS {_rss_mb():.0f} MB ({rss_before:.0f} MB before); estimated time {est['seconds']:.2f} s")
    print(f"    heading 1-sigma {d['heading_error_arcsec']['one_sigma']:.2f} arcsec, predicted "
          f"{d['predicted_sigma_arcsec']['heading']:.2f}; NEES {d['nees']['mean']:.3f} "
          f"[{d['nees']['lower']:.3f}, {d['nees']['upper']:.3f}]; by group: "
          + ", ".join(f"{g} {v['mean']:.2f}" for g, v in d["nees"]["groups"].items()))

    if args.workers > 1:
        simulate(problem, schedule, runs=2 * args.workers, seed=0, workers=args.workers, progress=False)
        c0 = _cpu_children()
        res_w, t_par, c_par = _timed(lambda: simulate(problem, schedule, runs=args.runs, seed=0,
                                                      workers=args.workers, progress=False))
        same = bool(np.array_equal(res_w.errors, res.errors) and np.array_equal(res_w.nees["per_run"],
                                                                                res.nees["per_run"]))
        est_w = montecarlo.estimate(problem, schedule, args.runs, workers=args.workers)
        print(f"compiled, {args.workers} workers  : {args.runs} runs in {t_par:6.2f} s wall "
              f"({args.runs / t_par:7.1f} runs/s), CPU {c_par:.2f} s here + {_cpu_children() - c0:.2f} s in the "
              f"workers; {_verdict(t_par, BUDGET_TWO, args.runs, 1000) if args.workers == 2 else ''}")
        print(f"    identical numbers to 1 process: {same}; worker peak RSS {_rss_mb(resource.RUSAGE_CHILDREN):.0f} MB;"
              f" estimated {est_w['seconds']:.2f} s, {est_w['bytes'] / 1e6:.0f} MB")

    n = args.runs if args.numpy_runs is None else args.numpy_runs
    if n > 0:
        ref, t_np, c_np = _timed(lambda: simulate(problem, schedule, runs=n, seed=0, kernel="numpy", progress=False))
        agree = np.max(np.abs(ref.errors - res.errors[:n])) if n <= args.runs else float("nan")
        if n == args.runs:
            t_c, c_c = t_one, c_one
        else:
            _, t_c, c_c = _timed(lambda: simulate(problem, schedule, runs=n, seed=0, progress=False))
        print(f"NumPy reference      : {n} runs in {t_np:6.2f} s wall, {c_np:6.2f} s CPU; compiled on the same "
              f"runs {t_c:.2f} s wall, {c_c:.2f} s CPU: speed-up {t_np / t_c:.1f} x wall, {c_np / c_c:.1f} x CPU")
        print(f"    largest difference of the final errors, compiled vs NumPy: {agree / units.ARCSEC:.2e} arcsec")
    mems = load_problem(ROOT / "problems" / "mems.toml")
    ms = reference_schedule(mems)
    simulate(mems, ms, runs=2, seed=0, progress=False)
    w = max(args.workers, 1)
    res_m, t_m, c_m = _timed(lambda: simulate(mems, ms, runs=args.runs, seed=0, workers=w, progress=False))
    dm = res_m.to_dict()
    print(f"MEMS problem ({mems.name}, {ms!r}, {montecarlo.em.constants(mems).n_states} states, "
          f"{dm['first_stage']['mode']} first stage): {args.runs} runs on {w} worker(s) in {t_m:6.2f} s wall; "
          f"{_verdict(t_m, BUDGET_MEMS, args.runs, 1000)}")
    print(f"    beside the matched paper case above: heading RMS / predicted {dm['heading_error_arcsec']['rms']:.0f} / "
          f"{dm['predicted_sigma_arcsec']['heading']:.0f} arcsec (paper: {d['heading_error_arcsec']['rms']:.1f} / "
          f"{d['predicted_sigma_arcsec']['heading']:.1f})")
    if args.calibrate:
        calibrate(problem, schedule)
    return 0


def _cpu(fn, repeat=3):
    """Median CPU time [s] of ``fn()``."""
    out = []
    for _ in range(repeat):
        c0 = time.process_time()
        fn()
        out.append(time.process_time() - c0)
    return float(np.median(out))


def calibrate(problem, schedule):
    """Measure the constants of :func:`montecarlo.estimate` on this machine (CPU time)."""
    from schedopt.sim import _compiled, kalman, strapdown, truth
    c = montecarlo._COST
    print("calibration (median CPU times; in the code -> measured now):")

    def show(name, value):
        print(f"    {name:28s} {c[name]:10.3g} -> {value:10.3g}")

    ctx = montecarlo._context(problem, schedule, 0, montecarlo._options({}))
    tl = ctx.ideal.timeline
    show("setup_s_per_sample", _cpu(lambda: montecarlo._context(problem, schedule, 0, montecarlo._options({})))
         / tl.n_total)
    # What one call costs beyond the common data and the work of its one run.
    sched_short = schedule.__class__.from_angles([0.0, np.pi], [26.5, 26.5], problem.mechanism)
    p_short = problem.replace(alignment=problem.alignment.replace(fine_time=60.0))
    t_call = _cpu(lambda: simulate(p_short, sched_short, runs=1, progress=False), repeat=5)
    show("call_s", t_call - (montecarlo.estimate(p_short, sched_short, 1)["seconds"] - c["call_s"]))
    runs = 500

    def source(enabled=True):
        streams = [truth.run_streams(1, i) for i in range(runs)]
        errs = truth.draw_errors(problem, [s[0] for s in streams], enabled)
        src = truth.ImuSource(problem, ctx.ideal, errs, [s[1] for s in streams], [s[2] for s in streams], enabled)
        return _compiled.ImuArrays(src, ctx.ideal)

    n = 5000                       # samples per timed call; three calls fit in one alignment
    quiet, noisy = source(False), source(True)
    t_quiet = _cpu(lambda: _compiled.imu_sums(quiet, n)) / (n * runs)
    t_noise = _cpu(lambda: _compiled.imu_sums(noisy, n)) / (n * runs)
    show("coarse_s_per_sample_run", t_quiet)
    show("normal_s", (t_noise - t_quiet) / 6)
    fr = strapdown.interval_frames(100, 100, tl.dt, problem.site.rate_n, problem.site.gravity_n)
    a = source(False)
    comp = _compiled.Compensation(np.zeros((3, runs)), np.zeros((3, runs)))
    q = np.zeros((4, runs))
    q[0] = 1.0
    v, pt, pv = (np.zeros((3, runs)) for _ in range(3))

    def nav():
        for _ in range(n // 100):
            _compiled.navigate_imu(a, fr, comp, q, v, pt, pv)
    show("fine_s_per_sample_run", _cpu(nav) / (n * runs))
    # Whole chunks: what is left over the kernel and the per-run set-up is the Python work
    # per interval (fixed per chunk, and per run).
    def setup_runs():
        streams = [truth.run_streams(0, i) for i in range(runs)]
        errs = truth.draw_errors(problem, [s[0] for s in streams])
        src = truth.ImuSource(problem, ctx.ideal, errs, [s[1] for s in streams], [s[2] for s in streams])
        _compiled.ImuArrays(src, ctx.ideal)
        np.stack([s[3].standard_normal((ctx.plan.n_intervals, 3)) for s in streams], -1)
    show("run_s", _cpu(setup_runs) / runs)
    j = ctx.plan.n_intervals
    kernel_run = tl.n_coarse * (c["coarse_s_per_sample_run"] + 6 * c["normal_s"]) \
        + tl.n_fine * (c["fine_s_per_sample_run"] + 6 * c["normal_s"]) + c["run_s"]
    t1 = _cpu(lambda: montecarlo._run_chunk(ctx, 0, 1))
    t400 = _cpu(lambda: montecarlo._run_chunk(ctx, 0, 401))
    per_run = (t400 - t1) / 400
    show("chunk_s_per_interval", (t1 - per_run) / j)
    show("run_s_per_interval", (per_run - kernel_run) / j)
    t_rec = _cpu(lambda: montecarlo._run_chunk(ctx, 0, 401, record=True))
    show("record_s_per_run_interval", (t_rec - t400) / (401 * j))
    ctx_np = montecarlo._context(problem, schedule, 0, montecarlo._options({"kernel": "numpy"}))
    t_np = _cpu(lambda: montecarlo._run_chunk(ctx_np, 0, 100), repeat=1)
    show("numpy_s_per_sample_run", (t_np - 100 * (j * c["run_s_per_interval"] + c["run_s"])) / (100 * tl.n_total))
    # Per-run filter model: one covariance per run, discretised piece by piece.
    ctx_pr = montecarlo._context(p_short, sched_short, 0, montecarlo._options({"filter_model": "per_run"}))
    ctx_nom = montecarlo._context(p_short, sched_short, 0, montecarlo._options({}))
    pieces = len(kalman.PerRunFilter(p_short, sched_short, ctx_pr.plan, 1).pieces.length)
    extra = {r: _cpu(lambda: montecarlo._run_chunk(ctx_pr, 0, r), repeat=1)
             - _cpu(lambda: montecarlo._run_chunk(ctx_nom, 0, r), repeat=1) for r in (2, 32)}
    per_piece_run = (extra[32] - extra[2]) / (30 * pieces)
    show("per_run_s_per_piece", (extra[2] - 2 * pieces * per_piece_run) / pieces)
    show("per_run_s_per_piece_run", per_piece_run)

    print("memory (tracemalloc peaks; in the code -> measured now):")

    def peak(fn):
        tracemalloc.start()
        fn()
        out = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return out
    n_pieces = tl.n_fine + 4 * len(schedule.transitions)
    show("context_bytes_per_piece", peak(lambda: montecarlo._context(problem, schedule, 0,
                                                                     montecarlo._options({}))) / n_pieces)
    b1, b201 = peak(lambda: montecarlo._run_chunk(ctx, 0, 1)), peak(lambda: montecarlo._run_chunk(ctx, 0, 201))
    per_run_bytes = (b201 - b1) / 200 - j * c["bytes_per_run_interval"]
    show("bytes_per_run", per_run_bytes)
    b_rec = peak(lambda: montecarlo._run_chunk(ctx, 0, 201, record=True))
    show("record_bytes_per_run_interval", (b_rec - b201) / (200 * j))
    b_np = peak(lambda: montecarlo._run_chunk(ctx_np, 0, 201))
    show("numpy_bytes_per_run", (b_np - b201) / 201)


if __name__ == "__main__":
    sys.exit(main())
