"""Simulated runs as recorded IMU data: the files a turntable logger would write.

:func:`record` regenerates the IMU output of chosen Monte Carlo runs — the very samples
:func:`schedopt.sim.simulate` feeds its filter for those runs (same seed, same run
streams) — and returns them as :class:`schedopt.recording.Recording` objects with their
truth and the simulator's own estimate in the metadata:

``site``
    Latitude, longitude (0) and height of the problem.
``truth``
    ``initial_attitude`` and ``mat_nb`` (the base), ``final_attitude`` (the IMU at the
    last sample), ``index_angles`` [rad], ``dwells`` [s], ``lead_in`` [s] (the coarse
    period), the run's drawn ``gyro_bias`` [rad/s] and ``accel_bias`` [m/s^2], ``arw``
    [rad/sqrt(s)] and ``vrw`` [m/s/sqrt(s)].
``schedule``
    The plan the turntable ran (:meth:`schedopt.schedule.Schedule.to_dict`): the
    turntable log that :func:`schedopt.align.align` uses.
``reference_result``
    The simulator's estimate of the run (``final_attitude`` of the IMU) on a quiet base:
    a recording holds the IMU data only, not the zero-velocity measurement's
    disturbance that a Monte Carlo run adds, so the estimate is that of the run with
    ``measurement_noise=False``, linearised about the true attitude (``align`` with
    ``nominal="problem"`` reproduces it to rounding).
``simulation``
    Problem name, seed, run index and options.

Samples end at ``(k + 1) / sample_rate`` seconds from the start of the coarse period.
"""

import numpy as np

from .. import _interrupt
from .._progress import Progress
from ..rotation import euler_from_mat, mat_from_euler
from . import engine, montecarlo

#: Samples regenerated per kernel call.
BLOCK = 1 << 18


def _output(feed, n):
    """The raw IMU output of a one-run feed: dtheta, dvel (n, 3)."""
    th, dv = np.empty((n, 3)), np.empty((n, 3))
    done = 0
    while done < n:
        m = min(BLOCK, n - done)
        if feed.arrays is not None:
            a, b = engine.compiled_module().imu_output(feed.arrays, m, _interrupt.check)
        else:
            a, b = feed.src.next(m)
        th[done:done + m] = a[:, :, 0].T
        dv[done:done + m] = b[:, :, 0].T
        done += m
        _interrupt.check()
    return th, dv


def _attitude(e):
    return {"pitch": float(e[0]), "roll": float(e[1]), "heading": float(e[2])}


def record(problem, schedule, runs=(0,), seed=0, progress=None, **options):
    """The IMU data of Monte Carlo runs as recordings.

    Parameters
    ----------
    problem : Problem
        Site, IMU model, attitude and the simulated world, as for :func:`schedopt.sim.simulate`.
    schedule : Schedule
        The fine-alignment schedule the turntable runs.
    runs : sequence of int
        Run indices (as in :func:`schedopt.sim.simulate` with the same ``seed``).
    seed : int
        Seed of the Monte Carlo runs.
    progress : bool or None
        Progress on stderr (None: automatic, see :func:`schedopt.sim.simulate`).
    **options : dict
        :func:`schedopt.sim.simulate` options (``imu_errors``, ``fixed_errors``,
        ``initial``, ``kernel``, ...).

    Returns
    -------
    list of Recording
        One :class:`schedopt.recording.Recording` per run, in the order of ``runs``:
        samples ``(N, 3)`` of angle [rad] and velocity [m/s] increments over the coarse
        period and the schedule, with the metadata described in the module docstring.
    """
    from ..recording import Recording
    runs = [montecarlo._check_int("record.runs", r, 0) for r in runs]
    opts = montecarlo._options(options)
    ctx = montecarlo._context(problem, schedule, seed, opts)
    quiet = montecarlo._context(problem, schedule, seed, dict(opts, measurement_noise=False))
    tl = ctx.ideal.timeline
    fs = tl.sample_rate
    times = (np.arange(tl.n_total) + 1.0) / fs
    true_body = np.array(euler_from_mat(problem.attitude.mat_nb))
    mat_bs_end = ctx.ideal.mat_bs_fine[-1]
    final = np.array(euler_from_mat(ctx.ideal.mat_ns_fine[-1]))
    w = ctx.world
    out = []
    with Progress(len(runs), "record", enabled=progress, unit="run") as bar:
        for i in runs:
            _, errs, _, feed = montecarlo._chunk_imu(ctx, i, i + 1)
            th, dv = _output(feed, tl.n_total)
            est = true_body + montecarlo._run_chunk(quiet, i, i + 1)["errors"][0]
            est_imu = np.array(euler_from_mat(mat_from_euler(*est) @ mat_bs_end))
            meta = {
                "site": {"latitude": problem.site.latitude, "longitude": 0.0, "height": problem.site.height},
                "truth": {"initial_attitude": _attitude(true_body), "mat_nb": problem.attitude.mat_nb,
                          "final_attitude": _attitude(final), "index_angles": schedule.angles,
                          "dwells": schedule.dwells, "lead_in": tl.coarse_time,
                          "gyro_bias": errs.gyro_bias[:, 0], "accel_bias": errs.accel_bias[:, 0],
                          "arw": w.gyro.noise, "vrw": w.accel.noise},
                "schedule": schedule.to_dict(),
                "reference_result": {"name": f"schedopt simulate (seed {seed}, run {i}, quiet base)",
                                     "final_attitude": _attitude(est_imu)},
                "simulation": {"problem": problem.name, "seed": seed, "run": i,
                               "options": {k: v for k, v in opts.items()}},
            }
            out.append(Recording(times, th, dv, 1.0 / fs, f"{problem.name} run {i}", "memory", None, meta))
            bar.update(1)
    return out
