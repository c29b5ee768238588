"""Compiled kernels of the simulator against their NumPy references (truth.ImuSource,
strapdown.navigate): the same error model and mechanisation, the same numbers to rounding."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import make_problem
from schedopt import rotation, units
from schedopt.problem import reference_schedule
from schedopt.schedule import Schedule
from schedopt.sim import _compiled, strapdown, truth


def _full_error_problem(**kw):
    """Every error source of the IMU model at once: constant biases, scale factors,
    misalignments, white noise and Gauss-Markov biases."""
    p = make_problem(gyro_sf=40.0, accel_sf=60.0, arw=0.002, vrw=20.0, **kw)
    g = p.imu.gyro.replace(misalignment=np.full(6, 8 * units.ARCSEC), bias_instability=np.full(3, 0.003 * units.DPH),
                           bias_instability_tau=30.0)
    a = p.imu.accel.replace(misalignment=np.full(6, 12 * units.ARCSEC), bias_instability=np.full(3, 5 * units.UG),
                            bias_instability_tau=50.0)
    return p.replace(imu=p.imu.replace(gyro=g, accel=a))


def _sources(problem, ideal, runs=4, seed=3, first=0, enabled=True):
    """Two independent sources of the same runs (one per path)."""
    out = []
    for _ in range(2):
        streams = [truth.run_streams(seed, i) for i in range(first, first + runs)]
        errs = truth.draw_errors(problem, [s[0] for s in streams], enabled)
        out.append(truth.ImuSource(problem, ideal, errs, [s[1] for s in streams], [s[2] for s in streams], enabled))
    return out


def _ideal(problem, dwell=5.0):
    sched = Schedule.from_angles(np.radians([0.0, 180.0]), [dwell, dwell], problem.mechanism)
    return truth.ideal_increments(problem, sched)


def test_compiled_imu_output_is_the_reference_output_bit_for_bit():
    # Same streams, same order of the normals, same arithmetic: numba's Generator draws
    # NumPy's numbers, so the outputs are identical, not merely close.
    p = _full_error_problem()
    ideal = _ideal(p)
    ref, src = _sources(p, ideal)
    arrays = _compiled.ImuArrays(src, ideal)
    for n in (700, 1300, 1):                  # across NumPy's noise blocks of 1000 samples
        th_r, dv_r = ref.next(n)
        th_c, dv_c = _compiled.imu_output(arrays, n)
        assert_allclose(th_c, th_r, rtol=0, atol=0)
        assert_allclose(dv_c, dv_r, rtol=0, atol=0)
    # The Gauss-Markov state carried between calls is the same too.
    assert_allclose(src.markov_now, ref.markov_now, rtol=0, atol=0)
    # The generators were advanced exactly as far as NumPy's blocks had drawn, up to the
    # block NumPy drew ahead: the next white normal of the compiled source is the one
    # NumPy's buffer holds next.
    buf, off = ref._white
    assert src.white_rngs[0].standard_normal() == buf[0, off, 0]


def test_quantised_output_agrees_to_rounding_and_keeps_the_running_sum():
    base = make_problem(arw=0.001, vrw=5.0)
    q_g, q_a = 0.5 * units.ARCSEC, 1e-4
    p = base.replace(imu=base.imu.replace(gyro=base.imu.gyro.replace(quantization=q_g),
                                          accel=base.imu.accel.replace(quantization=q_a)))
    ideal = _ideal(p)
    ref, src = _sources(p, ideal, runs=3)
    arrays = _compiled.ImuArrays(src, ideal)
    th_r = np.concatenate([ref.next(n)[0] for n in (300, 700)], axis=1)
    th_c = np.concatenate([_compiled.imu_output(arrays, n)[0] for n in (300, 700)], axis=1)
    # The reference quantises a running sum per call, the kernel sample by sample: the
    # same quanta unless a sum falls within rounding of a half quantum.
    assert_allclose(th_c / q_g, th_r / q_g, rtol=0, atol=1e-6)
    assert_allclose(th_c / q_g, np.round(th_c / q_g), rtol=0, atol=1e-6)


def test_sums_of_the_coarse_period_agree_with_the_reference():
    p = _full_error_problem()
    ideal = _ideal(p)
    ref, src = _sources(p, ideal)
    th, dv = ref.next(1500)
    s_th, s_dv, last_th, last_dv = _compiled.imu_sums(_compiled.ImuArrays(src, ideal), 1500)
    assert_allclose(s_th, th.sum(axis=1), rtol=1e-13, atol=0)
    assert_allclose(s_dv, dv.sum(axis=1), rtol=1e-13, atol=0)
    assert_allclose(last_th, th[:, -1], rtol=0, atol=0)
    assert_allclose(last_dv, dv[:, -1], rtol=0, atol=0)


def test_sums_in_pieces_are_the_sums_at_once(monkeypatch):
    p = _full_error_problem()
    ideal = _ideal(p)
    _, src = _sources(p, ideal, runs=3)
    whole = _compiled.imu_sums(_compiled.ImuArrays(src, ideal), 1000)
    monkeypatch.setattr(_compiled, "CALL_SAMPLES", 300)      # pieces of 300 samples, one run per call
    _, src = _sources(p, ideal, runs=3)
    cut = _compiled.imu_sums(_compiled.ImuArrays(src, ideal), 1000)
    for a, b in zip(whole, cut):
        assert_allclose(b, a, rtol=0, atol=0)


def test_a_source_feeds_one_path_only():
    p = make_problem()
    ideal = _ideal(p)
    ref, _ = _sources(p, ideal)
    ref.next(10)
    with pytest.raises(RuntimeError, match="next"):
        _compiled.imu_output(_compiled.ImuArrays(ref, ideal), 10)
    _, src = _sources(p, ideal)
    with pytest.raises(ValueError, match="past the end"):
        _compiled.imu_output(_compiled.ImuArrays(src, ideal), ideal.timeline.n_total + 1)


@pytest.mark.parametrize("segment", [100, 37])
def test_compiled_mechanisation_matches_the_numpy_reference_across_the_flip(paper_problem, segment):
    sched = reference_schedule(paper_problem)
    ideal = truth.ideal_increments(paper_problem, sched)
    tl = ideal.timeline
    rng = np.random.default_rng(5)
    k0, k1 = tl.n_coarse + 11600, tl.n_coarse + 12500          # the 7 s flip and both sides
    runs = 3
    dth = ideal.dtheta[k0:k1].T[:, :, None] + rng.normal(scale=1e-7, size=(3, k1 - k0, runs))
    dv = ideal.dvel[k0:k1].T[:, :, None] + rng.normal(scale=1e-5, size=(3, k1 - k0, runs))
    q0 = np.repeat(rotation.quat_from_mat(ideal.mat_ns_fine[11600])[:, None], runs, 1)
    prev = rng.normal(scale=1e-7, size=(3, runs)), rng.normal(scale=1e-5, size=(3, runs))
    rate, grav = paper_problem.site.rate_n, paper_problem.site.gravity_n
    q_r, v_r = strapdown.integrate(q0, np.zeros((3, runs)), dth, dv, tl.dt, rate, grav, segment=segment, prev=prev)
    frames = strapdown.interval_frames(k1 - k0, segment, tl.dt, rate, grav)
    q_c, v_c = _compiled.navigate_increments(q0, np.zeros((3, runs)), dth, dv, *prev, frames)
    # The same operations in the same order: equal to the last bit but for sin/cos of
    # the rotation samples, which come from different libraries.
    assert_allclose(q_c, q_r, rtol=0, atol=2e-16)
    assert_allclose(v_c, v_r, rtol=0, atol=1e-15)


def test_interval_frames_stack_the_segment_frames():
    rate, grav = [0.0, 6e-5, 4e-5], [0.0, 0.0, -9.8]
    f = strapdown.interval_frames(250, 100, 0.01, rate, grav)
    assert f.seg_ends.tolist() == [0, 100, 200, 250]
    last = strapdown.segment_frame(50, 0.01, rate, grav)
    assert_allclose(f.q_frames[2], last.q_frame, rtol=0, atol=0)
    assert_allclose(f.vel_transitions[2], last.vel_transition, rtol=0, atol=0)
    assert_allclose(f.vel_matrices[200:], np.moveaxis(last.vel_matrices, -1, 0), rtol=0, atol=0)
    assert strapdown.interval_frames(250, 100, 0.01, np.array(rate), tuple(grav)) is f


def test_kernel_calls_are_cut_into_run_ranges_that_cover_every_run():
    ranges = _compiled.run_ranges(1000, 6000)
    per = _compiled.CALL_SAMPLES // 6000
    assert ranges[0] == (0, per) and ranges[-1][1] == 1000
    assert all(b == c for (_, b), (c, _) in zip(ranges[:-1], ranges[1:]))
    assert _compiled.run_ranges(3, 10 * _compiled.CALL_SAMPLES) == [(0, 1), (1, 2), (2, 3)]


def test_a_run_does_not_depend_on_the_runs_computed_with_it():
    p = _full_error_problem()
    ideal = _ideal(p)
    _, all_runs = _sources(p, ideal, runs=5, seed=8)
    _, two = _sources(p, ideal, runs=2, seed=8, first=3)
    a = _compiled.imu_output(_compiled.ImuArrays(all_runs, ideal), 800)
    b = _compiled.imu_output(_compiled.ImuArrays(two, ideal), 800)
    assert_allclose(b[0], a[0][..., 3:], rtol=0, atol=0)
    assert_allclose(b[1], a[1][..., 3:], rtol=0, atol=0)


def test_long_intervals_are_cut_at_segment_boundaries_without_changing_a_number(monkeypatch):
    p = _full_error_problem()
    ideal = _ideal(p)
    frames = strapdown.interval_frames(1000, 100, ideal.timeline.dt, p.site.rate_n, p.site.gravity_n)
    kernel = _compiled._kernel
    _compiled.warm()

    def run(limit):
        calls = []

        def counted(*args):
            calls.append(args[2:5])                  # r0, r1, first sample
            return kernel(*args)
        counted.signatures = kernel.signatures
        monkeypatch.setattr(_compiled, "CALL_SAMPLES", limit)
        monkeypatch.setattr(_compiled, "_kernel", counted)
        _, src = _sources(p, ideal, runs=3)
        arrays = _compiled.ImuArrays(src, ideal)
        q = np.zeros((4, 3))
        q[0] = 1.0
        state = [q] + [np.zeros((3, 3)) for _ in range(3)]
        comp = _compiled.Compensation(np.full((3, 3), 1e-7), np.full((3, 3), 1e-4))
        _compiled.navigate_imu(arrays, frames, comp, *state)
        return state, calls

    whole, calls_whole = run(1 << 18)
    cut, calls_cut = run(250)                # groups of two segments, one run per call
    assert calls_whole == [(0, 3, 0)]
    assert calls_cut == [(r, r + 1, k) for k in range(0, 1000, 200) for r in range(3)]
    for a, b in zip(whole, cut):
        assert_allclose(b, a, rtol=0, atol=0)


def test_the_kernels_run_as_python_under_numba_disable_jit(tmp_path):
    # numba's debugging switch turns the kernels into plain functions: the simulator and
    # the covariance loop must run them as such, and give the compiled kernels' numbers.
    import json
    import os
    import subprocess
    import sys
    from conftest import PROBLEMS
    argv = [sys.executable, "-m", "schedopt", "simulate", str(PROBLEMS / "paper_two_position.toml"), "--runs", "2",
            "--json"]
    out = {}
    for flag in ("0", "1"):
        proc = subprocess.run(argv, env=dict(os.environ, NUMBA_DISABLE_JIT=flag), capture_output=True, text=True,
                              timeout=300, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr[-2000:]
        out[flag] = json.loads(proc.stdout)
    for key in ("heading_error_arcsec", "pitch_error_arcsec", "roll_error_arcsec"):
        assert_allclose(out["1"][key]["rms"], out["0"][key]["rms"], rtol=1e-9)
