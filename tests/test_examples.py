"""Every script in examples/ runs headless with reduced settings (SCHEDOPT_EXAMPLE_QUICK=1)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from schedopt import units
from schedopt.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def _run(script, cwd):
    env = dict(os.environ, SCHEDOPT_EXAMPLE_QUICK="1", MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.run([sys.executable, str(script)], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def run_example(tmp_path_factory):
    """Run each script once per module, in a fresh folder (scripts may write output there)."""
    done = {}

    def run(script):
        if script not in done:
            done[script] = _run(script, tmp_path_factory.mktemp(script.stem))
        return done[script]
    return run


def test_there_are_examples():
    assert any(p.name == "reproduce_paper.py" for p in EXAMPLES)


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs_headless(script, run_example):
    proc = run_example(script)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert proc.stdout.strip()


def test_reproduce_paper_recomputes_the_tables(run_example):
    # sqrt(sum e^2 / (n - 1)) of Tables 1 and 2 about the prism headings: 36.44 and 79.34 arcsec.
    proc = run_example(ROOT / "examples" / "reproduce_paper.py")
    assert proc.returncode == 0, proc.stderr[-4000:]
    lines = {ln.split()[0]: ln.split() for ln in proc.stdout.splitlines() if ln.endswith(" 8") and "deg" in ln}
    assert lines["0/180"][2] == "36.44"
    assert lines["0"][2] == "79.34"
    imu = load_problem(ROOT / "problems" / "paper_two_position.toml").imu
    assert f"ARW {imu.gyro.noise / units.DPSH:g} deg/sqrt(h)" in proc.stdout
    assert f"VRW {imu.accel.noise / units.UGPSHZ:g} ug/sqrt(Hz)" in proc.stdout
    # The simulated 0/180 deg plan beats the single position, as in the paper.
    two, single = float(lines["0/180"][4]), float(lines["0"][4])
    assert two < single
