"""Designs for what the datasheet does not say: robust and minimum-time plans.

The paper gives no noise densities. ``problems/paper_uncertain.toml`` holds the plausible
values as an ``[uncertainty]`` box (8 vertices). This script

1. designs the 3-position plan with the least worst-case heading 1-sigma over the box, and
   prints each plan's worst case and worst regret beside the standard plans;
2. finds the shortest 2-position fine alignment (up to 15 min) whose worst-case heading
   1-sigma meets 150 arcsec;
3. prints which datasheet number to measure first: d sigma / d parameter of the design.

Every sigma is the analysis core's (each scenario's filter matched to that scenario).
Run: ``python examples/robust_design.py`` (about a minute; SCHEDOPT_EXAMPLE_QUICK=1 fewer starts).
"""

import os
from pathlib import Path

from schedopt import units
from schedopt.design import design
from schedopt.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
QUICK = os.environ.get("SCHEDOPT_EXAMPLE_QUICK") == "1"


def main():
    problem = load_problem(ROOT / "problems" / "paper_uncertain.toml")
    starts = 2 if QUICK else None
    res = design(problem, positions=3, objective="robust_heading", starts=starts, progress=False)
    rob = res.robustness
    print(f"robust 3-position design ({res.status}): {res.schedule!r}")
    print(f"  over {len(rob['scenarios'])} scenarios of the noise box; heading 1-sigma [arcsec]:")
    for plan in rob["plans"]:
        worst = max(plan["heading_sigma_arcsec"])
        print(f"  {plan['name']:16s} worst {worst:8.2f}   worst regret {max(plan['regret']):.3f}")
    # Up to 15 minutes of fine alignment.
    longer = problem.replace(alignment=problem.alignment.replace(fine_time=900.0))
    best = design(longer, positions=2, objective="robust_heading", min_time=True,
                  heading_target=150.0 * units.ARCSEC, starts=starts, progress=False)
    if best.schedule is not None:
        print(f"shortest 2-position alignment meeting 150 arcsec in every scenario: {best.schedule.total:.0f} s "
              f"({best.status}): {best.schedule!r}")
    else:
        print(f"no 2-position alignment up to the bound meets 150 arcsec: {best.message}")
    sens = rob.get("sensitivities")
    if sens:
        print("which number to measure first: d sigma / d p of the designed plan and the swing over the range "
              "(CasADi derivative, checked against the core's finite differences):")
        for row in sens["items"]:
            print(f"  {row['key']:28s} {row['derivative']:12.6g} {row['derivative_unit']:20s} swing "
                  f"{row['swing_arcsec']:8.3f} arcsec  {'(agrees)' if row['fd_agrees'] else '(DISAGREES)'}")


if __name__ == "__main__":
    main()
