"""Alignment of a one-hour, 1 kHz recording (3.6 M samples): wall time and peak memory per format.

A turntable recording is synthesised once: a 60 s static lead-in, then positions 0, 90,
180 and 270 deg about z with 18 s turns between them (the turntable's profile of
:class:`schedopt.schedule.Schedule`), the Earth rate and gravity sensed through the
turning IMU, white noise (ARW 0.0005 deg/sqrt(h), VRW 5 ug/sqrt(Hz)) and constant biases.
It is written in each format into a temporary folder, and each file is aligned by
:func:`schedopt.align.align` with the paper's problem (60 s coarse alignment, 1 Hz filter
updates) in a fresh child process, so that the peak resident memory of the alignment is
measured alone (``VmHWM`` after the imports and the kernel's compilation, subtracted).
The time covers reading, the physical checks, the schedule detection, the filter and the
result. Budget: 10 s and 1 GB. The machine's load average is printed beside, since the
machine may be shared.

Run: ``python benchmarks/bench_align.py [--minutes 60] [--rate 1000] [--formats npz,hdf5,psins-mat,csv10]``.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BUDGET_S = 10.0
BUDGET_MB = 1024.0
EXT = {"csv": "csv", "csv10": "csv", "npz": "npz", "hdf5": "h5", "psins-mat": "mat"}
ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "paper_two_position.toml"


def _peak_mb():
    """This process's peak resident memory [MB] (``VmHWM``, reset at exec)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    return float("nan")


def _child(path):
    from schedopt.align import align
    from schedopt.problem import load_problem
    from schedopt.sim import engine
    engine.compiled_module().warm()
    problem = load_problem(PROBLEM)
    base = _peak_mb()
    c0, t0 = time.process_time(), time.perf_counter()
    res = align(path, problem, progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(json.dumps({"n": res.samples, "wall": wall, "cpu": cpu, "peak_mb": _peak_mb() - base,
                      "heading_deg": float(res.body_attitude[2] / np.pi * 180), "sigma_arcsec":
                      float(res.body_sigma[2] / np.pi * 180 * 3600), "positions": len(res.detected.positions)}))


def synthesise(minutes, rate, seed=0, heading_deg=30.0, block=1 << 18):
    """The recording of the module docstring, and its true base heading [deg]."""
    from schedopt import units
    from schedopt.problem import load_problem
    from schedopt.recording import Recording
    from schedopt.schedule import Schedule, mat_bs_from_gimbal, rate_bs_s_from_gimbal
    from schedopt.spec import Attitude, Mechanism
    problem = load_problem(PROBLEM)
    problem = problem.replace(attitude=Attitude(heading=heading_deg * units.DEG))
    dt = 1.0 / rate
    n = int(round(minutes * 60 * rate))
    lead = 60.0
    mech = Mechanism(axes=("z",), max_rate=10 * units.DPS, max_accel=50 * units.DPS2)
    turn = Schedule.from_angles([0.0, np.pi / 2], [0.0, 0.0], mech).total
    dwell = (n * dt - lead - 3 * turn) / 4
    sched = Schedule.from_angles(np.radians([0.0, 90.0, 180.0, 270.0]), [dwell] * 4, mech)
    # C_s^b = Rz(angle) and the turn rate +angle' about z: checked against the schedule module.
    a = 0.3
    assert np.allclose(mat_bs_from_gimbal(np.array([a, 0.0, 0.0])),
                       [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    assert np.allclose(rate_bs_s_from_gimbal(np.array([a, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])), [0, 0, 1])
    mat_bn = problem.attitude.mat_nb.T
    w_b = mat_bn @ problem.site.rate_n
    f_b = mat_bn @ -problem.site.gravity_n
    rng = np.random.default_rng(seed)
    bg = rng.standard_normal(3) * 0.005 * units.DPH
    ba = rng.standard_normal(3) * 30 * units.UG
    dth, dv = np.empty((n, 3)), np.empty((n, 3))
    for k0 in range(0, n, block):
        k = np.arange(k0, min(n, k0 + block))
        t0, t1 = k * dt - lead, (k + 1) * dt - lead
        g0, g1 = sched.gimbal(t0)[:, 0], sched.gimbal(t1)[:, 0]
        gm = sched.gimbal(0.5 * (t0 + t1))[:, 0]
        c, s = np.cos(gm), np.sin(gm)
        for out, v in ((dth, w_b), (dv, f_b)):
            out[k, 0] = (c * v[0] + s * v[1]) * dt
            out[k, 1] = (-s * v[0] + c * v[1]) * dt
            out[k, 2] = v[2] * dt
        dth[k, 2] += g1 - g0
    dth += bg * dt + 0.0005 * units.DPSH * np.sqrt(dt) * rng.standard_normal((n, 3))
    dv += ba * dt + 5.0 * units.UGPSHZ * np.sqrt(dt) * rng.standard_normal((n, 3))
    meta = {"site": {"latitude": problem.site.latitude, "longitude": 0.0, "height": problem.site.height}}
    return Recording((np.arange(n) + 1) * dt, dth, dv, dt, "bench", "memory", None, meta), heading_deg


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="IMU rate [Hz]")
    ap.add_argument("--formats", default="npz,hdf5,psins-mat,csv10")
    ap.add_argument("--child", metavar="PATH", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.child)
        return
    from schedopt.recording import write
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    t0 = time.perf_counter()
    rec, heading = synthesise(args.minutes, args.rate)
    print(f"recording: {len(rec)} samples ({args.minutes:g} min at {args.rate:g} Hz, 4 positions), synthesised in "
          f"{time.perf_counter() - t0:.1f} s; true base heading {heading:g} deg; {os.cpu_count()} CPUs, load "
          f"average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="bench_align_") as d:
        for fmt in formats:
            path = Path(d) / f"bench.{EXT[fmt]}"
            write(rec, path, digits=10 if fmt == "csv10" else 17)
            out = subprocess.run([sys.executable, __file__, "--child", str(path)], capture_output=True, text=True)
            if out.returncode:
                print(f"{fmt:10s} FAILED:\n{out.stderr}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            assert r["n"] == len(rec), (fmt, r["n"])
            ok = "ok" if r["wall"] <= BUDGET_S and r["peak_mb"] <= BUDGET_MB else "OVER BUDGET"
            print(f"{fmt:10s} align: {r['wall']:6.2f} s wall ({r['cpu']:6.2f} s CPU), peak +{r['peak_mb']:6.0f} MB  "
                  f"[budget {BUDGET_S:g} s, {BUDGET_MB:.0f} MB: {ok}]  heading error "
                  f"{(r['heading_deg'] - heading) * 3600:+.2f}\" (1-sigma {r['sigma_arcsec']:.2f}\"), "
                  f"{r['positions']} positions; load {os.getloadavg()[0]:.2f}")
            path.unlink()


if __name__ == "__main__":
    main()
