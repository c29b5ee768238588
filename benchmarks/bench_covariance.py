"""Time the predicted heading sigma of a 3-position, 240 s schedule.

The designer evaluates it in its inner loop, so it must stay well under 50 ms.
Run: ``python benchmarks/bench_covariance.py``; prints median and best of repeated
runs for the Riccati prediction and, for reference, the full observability
analysis and ``metrics.evaluate``.
"""

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from schedopt import covariance, metrics, observability, units  # noqa: E402
from schedopt.problem import load_problem, reference_schedule  # noqa: E402


def _time(func, repeat):
    func()  # warm caches and imports
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        func()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs), min(runs)


def main():
    problem = load_problem(ROOT / "problems" / "three_position_single_axis.toml")
    schedule = reference_schedule(problem)
    print(f"schedule: {schedule!r}, rotations {schedule.rotation_time:g} s, "
          f"{problem.alignment.measurement_rate:g} Hz updates, rotation sub-step {covariance.ROTATION_STEP} s")
    sigma = covariance.predicted_attitude_sigma(problem, schedule)
    print(f"predicted heading 1-sigma: {sigma[2] / units.ARCSEC:.3f} arcsec")
    cases = [
        ("covariance.predicted_attitude_sigma (12 states)", lambda: covariance.predicted_attitude_sigma(problem, schedule), 30),
        ("covariance.predicted_attitude_sigma (18 states)",
         lambda: covariance.predicted_attitude_sigma(problem, schedule, "scale_factor"), 20),
        ("observability.analyze (TOM, Gramian, Riccati)", lambda: observability.analyze(problem, schedule), 10),
        ("metrics.evaluate", lambda: metrics.evaluate(problem, schedule), 10),
    ]
    for name, func, repeat in cases:
        med, best = _time(func, repeat)
        print(f"{name:50s} median {med * 1e3:7.2f} ms   best {best * 1e3:7.2f} ms   ({repeat} runs)")


if __name__ == "__main__":
    main()
