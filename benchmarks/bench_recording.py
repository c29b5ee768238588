"""Read time and peak memory of a one-hour, 1 kHz IMU recording (3.6 M samples) per format.

A synthetic recording (static base, noise, one 180 deg turn) is written once per format
into a temporary folder; each file is then read in a fresh child process, so the peak
resident memory of the read is measured alone (``ru_maxrss`` of the child less its
size after the imports, from ``VmHWM``). Two readings per format: :func:`schedopt.recording.read`
(the whole recording in memory) and :func:`schedopt.recording.iter_chunks` (chunks
summed and dropped, as a filter consuming the data would). Budgets: 3 s and 1 GB per
read. Then the schedule detection and the physical checks of the same recording are
timed. The machine's load average is printed beside, since the machine may be shared.

``csv10`` is a CSV file with 10 significant digits (as IMU loggers write), ``csv`` the
exact 17-digit file schedopt writes by default.

Run: ``python benchmarks/bench_recording.py [--minutes 60] [--rate 1000] [--formats csv,csv10,npz,hdf5,psins-mat]``.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BUDGET_S = 3.0
BUDGET_MB = 1024.0
EXT = {"csv": "csv", "csv10": "csv", "npz": "npz", "hdf5": "h5", "psins-mat": "mat"}


def _peak_mb():
    """This process's peak resident memory [MB].

    ``VmHWM`` belongs to the process image and starts afresh at exec; ``ru_maxrss`` of a
    child would carry the parent's peak over the fork.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0     # Linux reports KiB


def _child(fmt, path, mode):
    from schedopt.recording import iter_chunks, read
    base = _peak_mb()
    c0, t0 = time.process_time(), time.perf_counter()
    if mode == "read":
        rec = read(path)
        n = len(rec)
        check = float(rec.dtheta[:, 2].sum())
    else:
        n, check = 0, 0.0
        for chunk in iter_chunks(path):
            n += len(chunk)
            check += float(chunk.dtheta[:, 2].sum())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(json.dumps({"n": n, "wall": wall, "cpu": cpu, "peak_mb": _peak_mb() - base, "base_mb": base, "check": check}))


def _make(minutes, rate, seed=0):
    from schedopt import earth, units
    from schedopt.recording import Recording
    dt = 1.0 / rate
    n = int(round(minutes * 60 * rate))
    rng = np.random.default_rng(seed)
    w = np.array([0.0, earth.RATE * 0.8, earth.RATE * 0.6])
    dth = w * dt + 0.001 * units.DPSH * np.sqrt(dt) * rng.standard_normal((n, 3))
    dv = np.array([0.0, 0.0, 9.8]) * dt + 10 * units.UGPSHZ * np.sqrt(dt) * rng.standard_normal((n, 3))
    # One 180 deg turn at 20 deg/s halfway (the detector is not timed here, only the reading).
    k0, k1 = n // 2, n // 2 + int(round(9.0 * rate))
    dth[k0:k1, 2] += 20 * units.DPS * dt
    return Recording((np.arange(n) + 1) * dt, dth, dv, dt, "bench")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="IMU rate [Hz]")
    ap.add_argument("--formats", default=",".join(EXT))
    ap.add_argument("--child", nargs=3, metavar=("FORMAT", "PATH", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(*args.child)
        return
    from schedopt.recording import write
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    rec = _make(args.minutes, args.rate)
    print(f"recording: {len(rec)} samples ({args.minutes:g} min at {args.rate:g} Hz), "
          f"{(rec.times.nbytes + rec.dtheta.nbytes + rec.dvel.nbytes) / 2**20:.0f} MB in memory; "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="bench_recording_") as d:
        for fmt in formats:
            path = Path(d) / f"bench.{EXT[fmt]}"
            t0 = time.perf_counter()
            # csv10: the same CSV layout with 10 significant digits, as IMU loggers write;
            # "csv" is schedopt's exact 17-digit dump, whose parsing costs 2.5 times more.
            write(rec, path, digits=10 if fmt == "csv10" else 17)
            t_write = time.perf_counter() - t0
            size = path.stat().st_size / 2**20
            print(f"{fmt:10s} file {size:7.0f} MB, written in {t_write:6.1f} s")
            for mode in ("read", "iter_chunks"):
                out = subprocess.run([sys.executable, __file__, "--child", fmt, str(path), mode],
                                     capture_output=True, text=True, check=True)
                r = json.loads(out.stdout.strip().splitlines()[-1])
                assert r["n"] == len(rec), (fmt, mode, r["n"])
                ok = "ok" if r["wall"] <= BUDGET_S and r["peak_mb"] <= BUDGET_MB else "OVER BUDGET"
                print(f"    {mode:11s}: {r['wall']:6.2f} s wall ({r['cpu']:6.2f} s CPU), peak +{r['peak_mb']:6.0f} MB  "
                      f"[budget {BUDGET_S:g} s, {BUDGET_MB:.0f} MB: {ok}]  load {os.getloadavg()[0]:.2f}")
            path.unlink()
    from schedopt import units
    from schedopt.recording import check_recording, detect_schedule
    c0, t0 = time.process_time(), time.perf_counter()
    det = detect_schedule(rec)
    t_det, c_det = time.perf_counter() - t0, time.process_time() - c0
    c0, t0 = time.process_time(), time.perf_counter()
    report = check_recording(rec, detected=det, raise_on_failure=False)
    t_chk, c_chk = time.perf_counter() - t0, time.process_time() - c0
    print(f"detect_schedule: {t_det:6.2f} s wall ({c_det:6.2f} s CPU), {len(det.transitions)} turn(s) of "
          f"{', '.join(f'{t.angle / units.DEG:.3f}' for t in det.transitions)} deg")
    print(f"check_recording: {t_chk:6.2f} s wall ({c_chk:6.2f} s CPU), {'passed' if report.passed else 'FAILED'}")


if __name__ == "__main__":
    main()
