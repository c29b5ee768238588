"""Throughput of ``schedopt study``: points per second with 1 and 2 workers (and Dask).

    python benchmarks/bench_study.py [--points 16] [--objective drift] [--dask]

The study sweeps the latitude of the paper's two-position problem (N = 2, short
starts) so that every point costs about the same. Each run starts from an empty
output folder; the wall time includes starting the worker processes (or the Dask
cluster's workers' first imports) and writing the table and figures, i.e. what a
user waits for. The tables of all runs must be byte-identical.

The serial run uses this process's BLAS threads; for the small matrices of a study
one thread is faster (run with ``OPENBLAS_NUM_THREADS=1`` to see it). Worker
processes default to one thread each.
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from schedopt.study import load_study, run_study
from schedopt.study.runner import TABLE

ROOT = Path(__file__).resolve().parents[1]

_STUDY = """
[study]
name = "bench"
base = "{base}"
seed = 1

[set]
"objective.kind" = "{objective}"
"solver.starts" = 2
"alignment.fine_s" = 120.0
"family.positions" = 2

[sweep]
"site.latitude_deg" = {{start = 0.0, stop = {stop}, num = {points}}}
"""


def main():
    # As the process started (BLAS read it on import; Dask changes it later for its workers).
    env = ", ".join(f"{k}={os.environ.get(k, 'unset')}" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=16, help="number of study points")
    ap.add_argument("--objective", default="drift", help="objective kind of every point")
    ap.add_argument("--dask", action="store_true", help="also run on a local Dask cluster with 2 workers")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / "bench.toml"
        path.write_text(_STUDY.format(base=(ROOT / "problems" / "paper_two_position.toml").as_posix(),
                                      objective=args.objective, points=args.points,
                                      stop=min(75.0, 5.0 * (args.points - 1))), encoding="utf-8")
        study = load_study(path)
        import schedopt.design  # noqa: F401 - imports are not part of the serial figure

        runs = [("serial", {"workers": 1}), ("process", {"workers": 2})]
        cluster = None
        if args.dask:
            from distributed import LocalCluster
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
            runs.append(("dask", {"scheduler": cluster.scheduler_address}))
        try:
            results = []
            for name, kw in runs:
                out = tmp / name
                t0 = time.perf_counter()
                res = run_study(study, out, progress=False, **kw)
                wall = time.perf_counter() - t0
                results.append((name, res, wall, (out / TABLE).read_bytes()))
        finally:
            if cluster is not None:
                cluster.close()

    n = len(study.points)
    base = results[0][2]
    print(f"study: {n} points (site.latitude_deg sweep, N = 2, objective {args.objective}, 120 s fine alignment)")
    print(f"{'backend':<8} {'workers':>7} {'wall [s]':>9} {'points/s':>9} {'speed-up':>9}  per-point mean [s]")
    for name, res, wall, _ in results:
        per = sum(r["timing"]["wall_s"] or 0.0 for r in res.records) / n
        print(f"{name:<8} {res.workers:>7d} {wall:>9.2f} {n / wall:>9.3f} {base / wall:>9.2f}  {per:.3f}")
    same = all(r[3] == results[0][3] for r in results)
    print(f"tables identical across backends: {same}")
    print(f"serial run in this process with {env}; worker processes use one BLAS thread each unless set")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
