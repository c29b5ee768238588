"""Report on the paper's problems: two-position plans against the single-position plan.

Builds the report of ``problems/paper_two_position.toml`` (its reference 0/180 plan,
the standard references and designed 2- and 3-position plans) with the
single-position plan of ``problems/paper_single_position.toml`` included, each plan
checked by a Monte Carlo run.

Usage::

    python examples/paper_report.py [OUT_DIR]      # default ./out/paper_report

With ``SCHEDOPT_EXAMPLE_QUICK=1`` it is a quick check: the two paper plans only (no
standard references, no designed plans) and 4 Monte Carlo runs each.
"""

import os
import sys
from pathlib import Path

from schedopt.compare import collect_plans
from schedopt.problem import load_problem
from schedopt.report import build_report

ROOT = Path(__file__).resolve().parents[1]
QUICK = os.environ.get("SCHEDOPT_EXAMPLE_QUICK", "") == "1"


def main(out_dir):
    problem = load_problem(ROOT / "problems" / "paper_two_position.toml")
    plans = collect_plans(problem, files=[ROOT / "problems" / "paper_single_position.toml"],
                          design_positions=() if QUICK else (2, 3), standard=not QUICK)
    report = build_report(problem, out_dir, plans, simulate=True, runs=4 if QUICK else 100, seed=1,
                          sort="predicted_sigma_arcsec.heading",
                          title="Two-position alignment of the paper's laser INS",
                          command="python examples/paper_report.py " + str(out_dir))
    print(f"{len(report.comparison.rows)} plans, {len(report.figures)} figures, {report.wall_s:.1f} s")
    for row in report.comparison.rows:
        mc = row.get("mc_heading_one_sigma_arcsec")
        print(f"  {row['name']:40s} predicted heading 1-sigma {row['predicted_sigma_arcsec']['heading']:7.2f} arcsec"
              + (f", Monte Carlo {mc:7.2f} arcsec" if mc is not None else ""))
    for s in report.comparison.skipped:
        print(f"  skipped {s['name']}: {s['reason']}")
    print(f"open {report.html}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out") / "paper_report"))
