"""Align recorded turntable data: an independent tool's recording, and a simulated one.

1. The PSINS toolbox's 0/180 deg turntable recording (tests/data/psins), aligned with
   PSINS's own alignvn settings: schedopt's heading and 1-sigma beside PSINS's result on
   the same data and beside the truth.
2. A run of the paper's two-position plan written by the simulator as a CSV file (the
   format a turntable logger would write), aligned again: the simulator's estimate is
   reproduced to rounding, and the recorded error is compared with the predicted sigma.

Run: ``python examples/align_recording.py`` (a few seconds).
"""

import tempfile
from pathlib import Path

from schedopt import units
from schedopt.align import align
from schedopt.problem import load_problem, reference_schedule
from schedopt.recording import write
from schedopt.sim.recorder import record

ROOT = Path(__file__).resolve().parents[1]


def main():
    data = ROOT / "tests" / "data" / "psins" / "d2_two_position.mat"
    if data.exists():
        res = align(data, load_problem(ROOT / "tests" / "data" / "psins" / "alignvn.toml"), progress=False)
        ref = res.reference
        print(f"PSINS recording {data.name}: detected {len(res.detected.positions)} positions "
              f"({', '.join(f'{a / units.DEG:.3f}' for a in res.detected.angles)} deg)")
        print(f"  heading {res.attitude[2] / units.DEG:.6f} deg +- {res.sigma[2] / units.ARCSEC:.2f}\" (1-sigma); "
              f"PSINS {ref['attitude'][2] / units.DEG:.6f} deg +- {ref['sigma'][2] / units.ARCSEC:.2f}\"; "
              f"difference {ref['difference'][2] / units.ARCSEC:+.3f}\"")
        print(f"  error against the truth {res.truth['error'][2] / units.ARCSEC:+.2f}\" "
              f"({res.truth['in_sigmas'][2]:+.2f} sigma; one recording is one draw of the error)")
    else:
        print(f"{data} is absent: skipping the PSINS recording")

    problem = load_problem(ROOT / "problems" / "paper_two_position.toml")
    rec = record(problem, reference_schedule(problem), runs=(3,), seed=11)[0]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "run3.csv"
        write(rec, path)
        same = align(path, problem, nominal="problem", progress=False)
        own = align(path, problem, progress=False)
    print(f"simulated run 3 written as {path.name} and aligned again:")
    print(f"  with the simulator's nominal: {abs(same.reference['difference'][2]) / units.ARCSEC:.2e}\" from the "
          "simulator's own estimate")
    print(f"  as a user would (nominal from the coarse alignment): heading error "
          f"{own.truth['error'][2] / units.ARCSEC:+.2f}\", predicted 1-sigma {own.sigma[2] / units.ARCSEC:.2f}\" "
          f"(assumed noise densities of the paper problem)")


if __name__ == "__main__":
    main()
