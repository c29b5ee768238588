"""The paper's experiment, from its tables and in the simulator.

Guo et al. (2016) report ten alignments of a single-axis rotary laser INS with the
optimal two-position plan (Table 1, 0/180 deg) and ten with a single position (Table 2),
each against a prism truth, and quote the heading 1-sigma sqrt(sum e^2 / (n - 1)):
36.4414 and 79.3383 arcsec. This script recomputes both numbers from the tables, then
runs the two plans of ``problems/paper_two_position.toml`` and
``problems/paper_single_position.toml`` through the Monte Carlo simulator and prints the
results side by side with the assumptions the paper does not state (noise densities,
latitude, turntable limits: see the problem files).

Like with like. The paper aligns one IMU ten times: its tables hold a repeatable offset
(the table mean about the prism, set by that unit's constant drift and bias) and a
scatter (the noise). The 1-sigma about the truth mixes the two. The script therefore also
simulates single IMUs (``fixed_errors``: one unit's constant errors, only the noise
redrawn) and compares offset with offset and scatter with scatter.

The noise densities are assumptions, chosen so that the predictions fall near the
experiment: the paper gives none, and over plausible values for its laser INS the 0/180 deg
prediction spans a wide range, which the script prints.

Usage::

    python examples/reproduce_paper.py [RUNS]        # default 100 runs per plan

With ``SCHEDOPT_EXAMPLE_QUICK=1`` it runs 8 runs per plan.
"""

import os
import sys
from pathlib import Path

import numpy as np

from schedopt import units
from schedopt.problem import load_problem, reference_schedule
from schedopt.sim import one_sigma, simulate

ROOT = Path(__file__).resolve().parents[1]
QUICK = os.environ.get("SCHEDOPT_EXAMPLE_QUICK", "") == "1"

# Attitude solved at the end of each fine alignment: pitch, roll, heading [deg].
TABLE_1_TWO_POSITION = np.array([
    [-0.20928, 0.09404, 270.74396], [-0.20931, 0.09405, 270.75142], [-0.20928, 0.09403, 270.74461],
    [-0.20940, 0.09408, 270.74619], [-0.20940, 0.09407, 270.74985], [-0.20949, 0.09409, 270.73614],
    [-0.20943, 0.09421, 270.72569], [-0.20951, 0.09406, 270.74268], [-0.20959, 0.09410, 270.73987],
    [-0.20957, 0.09403, 270.74424]])
TABLE_2_SINGLE_POSITION = np.array([
    [0.16405, 0.03963, 270.92335], [0.16392, 0.03958, 270.92670], [0.16381, 0.03954, 270.92559],
    [0.16372, 0.03942, 270.93041], [0.16369, 0.03935, 270.93305], [0.16371, 0.03934, 270.93649],
    [0.16358, 0.03939, 270.92073], [0.16361, 0.03917, 270.92212], [0.16360, 0.03919, 270.92080],
    [0.16343, 0.03916, 270.92193]])
#: Prism headings [deg]: 270 deg 44' 9.12" and 270 deg 54' 21.14".
TRUTH_TWO_POSITION = 270.735867
TRUTH_SINGLE_POSITION = 270.905873
#: The 1-sigma values the paper quotes [arcsec].
PAPER_QUOTED = {"two": 36.4414, "single": 79.3383}


def table_one_sigma(table, truth_deg):
    """Heading 1-sigma [arcsec] of a table about the prism truth."""
    return one_sigma((table[:, 2] - truth_deg) * 3600.0)


def main(runs):
    rows = []
    for key, table, truth_deg, file in (
            ("two", TABLE_1_TWO_POSITION, TRUTH_TWO_POSITION, "paper_two_position.toml"),
            ("single", TABLE_2_SINGLE_POSITION, TRUTH_SINGLE_POSITION, "paper_single_position.toml")):
        problem = load_problem(ROOT / "problems" / file)
        schedule = reference_schedule(problem)
        res = simulate(problem, schedule, runs=runs, seed=1)
        stats = res.to_dict()
        rows.append((key, problem, schedule, table_one_sigma(table, truth_deg), res, stats))

    print("Heading 1-sigma = sqrt(sum e^2 / (n - 1)) [arcsec]")
    print(f"{'plan':26s} {'paper table':>12s} {'quoted':>8s} {'simulated':>10s} {'predicted':>10s} {'runs':>5s}")
    for key, problem, schedule, table_sigma, res, stats in rows:
        name = "/".join(f"{a / units.DEG:g}" for a in schedule.angles) + " deg"
        print(f"{name:26s} {table_sigma:12.2f} {PAPER_QUOTED[key]:8.4f} "
              f"{stats['heading_error_arcsec']['one_sigma']:10.2f} {stats['predicted_sigma_arcsec']['heading']:10.2f} "
              f"{res.runs:5d}")
    two, single = rows[0], rows[1]
    print(f"ratio single/two: paper tables {single[3] / two[3]:.2f}, simulated "
          f"{single[5]['heading_error_arcsec']['one_sigma'] / two[5]['heading_error_arcsec']['one_sigma']:.2f}")
    print()
    print("Level (pitch, roll) in the simulator [arcsec]: 1-sigma / predicted")
    for key, problem, schedule, table_sigma, res, stats in rows:
        print(f"  {key:8s} pitch {stats['pitch_error_arcsec']['one_sigma']:.3f} / "
              f"{stats['predicted_sigma_arcsec']['pitch']:.3f}, roll {stats['roll_error_arcsec']['one_sigma']:.3f} / "
              f"{stats['predicted_sigma_arcsec']['roll']:.3f}; NEES {stats['nees']['mean']:.2f} "
              f"[{stats['nees']['lower']:.2f}, {stats['nees']['upper']:.2f}]")
    print()
    units_per_plan = 3 if QUICK else 20
    per_unit = 4 if QUICK else 10
    print(f"One IMU aligned {per_unit} times (as in the paper), {units_per_plan} simulated units per plan [arcsec]:")
    print(f"{'plan':26s} {'paper offset':>12s} {'paper scatter':>13s} {'sim offsets rms':>15s} "
          f"{'sim scatter':>11s}")
    for key, problem, schedule, table_sigma, res, stats in rows:
        table = TABLE_1_TWO_POSITION if key == "two" else TABLE_2_SINGLE_POSITION
        truth_deg = TRUTH_TWO_POSITION if key == "two" else TRUTH_SINGLE_POSITION
        e = (table[:, 2] - truth_deg) * 3600.0
        offsets, scatters = [], []
        for unit in range(units_per_plan):
            one = simulate(problem, schedule, runs=per_unit, seed=1000 + unit, fixed_errors=True, progress=False)
            h = one.errors[:, 2] / units.ARCSEC
            offsets.append(np.mean(h))
            scatters.append(np.std(h, ddof=1))
        name = "/".join(f"{a / units.DEG:g}" for a in schedule.angles) + " deg"
        print(f"{name:26s} {np.mean(e):+12.2f} {np.std(e, ddof=1):13.2f} {np.sqrt(np.mean(np.square(offsets))):15.2f} "
              f"{np.sqrt(np.mean(np.square(scatters))):11.2f}")
    print("  (one unit's offset is one draw of the 'sim offsets rms' spread; the scatters compare directly)")
    print()
    problem, schedule = two[1], two[2]
    print("The noise densities are assumed (the paper states none); the 0/180 deg prediction over plausible values:")
    from schedopt.covariance import predict
    from schedopt.problem import with_values
    span = []
    for arw in (0.0005, 0.002):
        for vrw in (2.0, 10.0):
            for vn in (0.0001, 0.001):
                q = with_values(problem, {"imu.gyro.arw_dpsh": arw, "imu.accel.vrw_ugpshz": vrw,
                                          "filter.velocity_noise_mps": vn})
                span.append(predict(q, schedule).attitude_sigma[-1, 2] / units.ARCSEC)
    print(f"  ARW 0.0005-0.002 deg/sqrt(h), VRW 2-10 ug/sqrt(Hz), zero-velocity noise 0.1-1 mm/s: "
          f"{min(span):.1f} to {max(span):.1f} arcsec; the problem files take the low corner, near the experiment")
    print()
    g, a, al = problem.imu.gyro, problem.imu.accel, problem.alignment
    print("Assumptions (the paper states only the drift, the bias and the timing):")
    print(f"  gyro: constant drift {g.bias[0] / units.DPH:g} deg/h (1-sigma per axis), "
          f"ARW {g.noise / units.DPSH:g} deg/sqrt(h)")
    print(f"  accelerometers: bias {a.bias[0] / units.UG:g} ug, VRW {a.noise / units.UGPSHZ:g} ug/sqrt(Hz)")
    print(f"  site latitude {problem.site.latitude / units.DEG:g} deg; IMU {problem.imu.sample_rate:g} Hz; "
          f"coarse {al.coarse_time:g} s + fine {al.fine_time:g} s")
    print(f"  zero-velocity measurement at {al.measurement_rate:g} Hz with {al.velocity_noise * 1e3:g} mm/s noise; "
          f"flip {schedule.rotation_time:g} s (trapezoidal, {problem.mechanism.max_rate / units.DPS:g} deg/s)")
    for s in two[4].assumptions:
        print(f"  {s}")
    return 0


if __name__ == "__main__":
    default = 8 if QUICK else 100
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else default))
