"""Observability: rank and null space of one static position (closed form), full
rank of two and more positions, TOM rank against the sampled Gramian, Fisher
information against the Riccati covariance, degrees, JSON and the CLI."""

import json

import numpy as np
import pytest
from conftest import PROBLEMS, make_problem
from numpy.testing import assert_allclose

from schedopt import covariance as cov
from schedopt import errormodel as em
from schedopt import observability as ob
from schedopt._xp import skew
from schedopt.cli import main
from schedopt.problem import load_problem, schedule_from_args


def _sched(problem, angles, dwells, ideal=False):
    return schedule_from_args(problem, None, angles, dwells, ideal_rotations=ideal)


def _analytic_null_space(problem, schedule):
    """Unobservable subspace of one static position, scaled: phi free, with the drift
    cancelling the Earth-rate coupling and the bias cancelling the tilt,
    eps^s = -C_n^s [w x] phi, nabla^s = -C_n^s [f x] phi."""
    c = em.constants(problem)
    c_sn = (problem.attitude.mat_nb @ schedule.mat_bs(0.0)).T
    null = np.vstack([np.zeros((3, 3)), np.eye(3), -c_sn @ skew(c.rate_ie_n), -c_sn @ skew(c.force_n)])
    scale = np.sqrt(np.diag(em.initial_covariance(problem, c)))
    return null / scale[:, None]


def _projector(a):
    q, _ = np.linalg.qr(a)
    return q @ q.T


@pytest.mark.parametrize("attitude", [(0.0, 0.0, 0.0), (-0.2093, 0.0941, 270.905873), (3.0, -2.0, 45.0)])
def test_single_position_rank_9_and_null_space(attitude):
    pitch, roll, heading = attitude
    p = make_problem(pitch=pitch, roll=roll, heading=heading)
    sched = _sched(p, [0.0], [240.0])
    r = ob.analyze(p, sched, covariance=False)
    assert (r.rank, r.stripped_rank, r.n_states) == (9, 9, 12)
    assert r.fisher.gramian_rank == 9
    assert r.singular_values[9] < 1e-15 * r.singular_values[0] < r.singular_values[8]
    # The numerical null space is the analytic one.
    expect = _projector(_analytic_null_space(p, sched))
    assert_allclose(_projector(r.right_vectors[:, 9:]), expect, rtol=0, atol=1e-9)


def test_single_position_unobservable_directions_are_named():
    """Level, heading 0 (IMU x east, y north): the null space is spanned by the east
    and north accelerometer biases (each with its level angle) and the east drift
    (with heading)."""
    p = make_problem()
    r = ob.analyze(p, _sched(p, [0.0], [240.0]), covariance=False)
    pivots = {max(d, key=lambda k: abs(d[k])): d for d in r.unobservable}
    assert set(pivots) == {"nabla_x", "nabla_y", "eps_x"}
    partner = {k: sorted(((abs(v), s) for s, v in d.items() if s != k), reverse=True)[0][1]
               for k, d in pivots.items()}
    assert partner == {"nabla_x": "phi_N", "nabla_y": "phi_E", "eps_x": "phi_U"}
    # Closed-form partner coefficients in prior sigmas: phi_N = nabla_E / g, phi_U = -eps_E / (W cos L).
    d = np.sqrt(np.diag(em.initial_covariance(p)))
    g = p.site.gravity
    w_cos = em.constants(p).rate_ie_n[1]
    assert_allclose(pivots["nabla_x"]["phi_N"], d[9] / g / d[4], rtol=1e-6, atol=0)
    assert_allclose(pivots["nabla_y"]["phi_E"], -d[10] / g / d[3], rtol=1e-6, atol=0)
    assert_allclose(pivots["eps_x"]["phi_U"], -d[6] / w_cos / d[5], rtol=1e-6, atol=0)
    for direction in r.unobservable:
        assert not set(direction) & {"dV_E", "dV_N", "dV_U", "nabla_z"}
    weak = {s: deg for s, deg in zip(r.states, r.degrees)}
    assert max(weak["nabla_x"], weak["nabla_y"], weak["eps_x"]) < 1e-15
    assert min(v for k, v in weak.items() if k not in ("nabla_x", "nabla_y", "eps_x")) > 1e-6


@pytest.mark.parametrize("ideal", [True, False])
@pytest.mark.parametrize("rotations", ob.ROTATION_MODES)
def test_two_positions_0_180_full_rank(ideal, rotations):
    p = make_problem()
    r = ob.analyze(p, _sched(p, [0.0, 180.0], [116.5, 116.5], ideal), rotations=rotations, covariance=False)
    assert (r.rank, r.stripped_rank) == (12, 12)
    assert r.observable and r.unobservable == []
    assert r.fisher.gramian_rank == 12
    assert r.min_degree > 1e-7


def test_three_positions_tilted_full_rank():
    p = load_problem(PROBLEMS / "three_position_single_axis.toml")
    r = ob.analyze(p, _sched(p, [0.0, 120.0, 240.0], [76.0, 76.0, 78.0]), covariance=False)
    assert r.rank == 12 and r.fisher.gramian_rank == 12


@pytest.mark.parametrize("case", [([0.0], [240.0], False, 9), ([0.0, 180.0], [120.0, 120.0], True, 13),
                                  ([0.0, 180.0], [116.5, 116.5], False, 16),
                                  ([0.0, 120.0, 240.0], [76.0, 76.0, 78.0], False, 16)])
def test_scale_factor_model_rank_matches_gramian(case):
    """18 states on a tilted base; two independent ranks (TOM, sampled Gramian) agree.

    One position: the gyro scale factors act as drifts and the accelerometer scale
    factors as biases: 9 null directions. An ideal flip about z adds the two
    horizontal drifts and biases only. A real rotation also excites the gyro scale
    factors through its rate; left are ka_z with nabla_z (the z axis keeps its
    angle to gravity) and the common horizontal scale factor ka_x = ka_y (it acts
    on the horizontal part of f^s, which stays vertical-equivalent in n)."""
    angles, dwells, ideal, rank = case
    p = make_problem(states="scale_factor", gyro_sf=10.0, accel_sf=10.0, pitch=2.0, roll=-3.0, heading=33.0)
    r = ob.analyze(p, _sched(p, angles, dwells, ideal), covariance=False)
    assert r.n_states == 18
    assert r.rank == rank
    assert r.fisher.gramian_rank == rank
    if not ideal and len(angles) > 1:
        dirs = {max(d, key=lambda k: abs(d[k])): d for d in r.unobservable}
        assert set(dirs) <= {"ka_x", "ka_y", "ka_z"} and "ka_z" in dirs
        common = next(d for k, d in dirs.items() if k != "ka_z")
        assert_allclose(common["ka_x"], common["ka_y"], rtol=1e-9, atol=0)
        f_z = p.site.gravity * np.cos(2.0 * np.pi / 180) * np.cos(3.0 * np.pi / 180)
        d = r.scale
        assert_allclose(dirs["ka_z"]["nabla_z"], -f_z * d[17] / d[11], rtol=1e-6, atol=0)


def test_fisher_information_equals_noise_free_riccati():
    p = make_problem(arw=0.0, vrw=0.0, pitch=1.0, heading=60.0)
    for angles, dwells in (([0.0], [120.0]), ([0.0, 180.0], [56.5, 56.5])):
        sched = _sched(p, angles, dwells)
        r = ob.analyze(p, sched, covariance=False)
        f = r.fisher
        d = r.scale
        expect = f.transition @ (d[:, None] * np.linalg.inv(f.matrix) * d[None, :]) @ f.transition.T
        got = cov.predict(p, sched).final
        norm = np.sqrt(np.outer(np.diag(got), np.diag(got)))
        assert_allclose(got / norm, expect / norm, rtol=0, atol=1e-7)
        assert_allclose(f.logdet, np.linalg.slogdet(f.matrix)[1], rtol=1e-10, atol=0)
        assert_allclose(f.gramian_singular_values ** 2, np.sort(f.eigenvalues - 1.0)[::-1],
                        rtol=1e-6, atol=1e-8 * f.eigenvalues.max())


def test_degrees_and_covariance_degrees():
    p = make_problem()
    single = ob.analyze(p, _sched(p, [0.0], [240.0]))
    two = ob.analyze(p, _sched(p, [0.0, 180.0], [116.5, 116.5]))
    for r in (single, two):
        assert np.all((r.degrees >= 0) & (r.degrees <= 1)) and r.degrees.max() == 1.0
        assert np.all((r.covariance_degrees >= 0) & (r.covariance_degrees <= 1))
        assert np.all(np.diff(r.singular_values) <= 0)
        assert_allclose(r.right_vectors.T @ r.right_vectors, np.eye(12), rtol=0, atol=1e-12)
    idx = {s: i for i, s in enumerate(single.states)}
    # Ham & Brown: a single position leaves the horizontal biases near their prior,
    # the flip learns them.
    for s in ("nabla_x", "nabla_y"):
        assert single.covariance_degrees[idx[s]] < 0.05
        assert two.covariance_degrees[idx[s]] > 0.99
    # The dominant state of the largest singular value is a level angle.
    assert single.dominant_state[0] in ("phi_E", "phi_N")


def test_result_to_dict_is_json():
    p = make_problem()
    r = ob.analyze(p, _sched(p, [0.0], [60.0]))
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["rank"] == 9 and d["n_states"] == 12 and len(d["states"]) == 12
    assert [s["name"] for s in d["states"]] == list(em.BASIC_STATES)
    assert len(d["unobservable"]) == 3 and len(d["singular_values"]) == 12
    with pytest.raises(ValueError):
        ob.segments(p, _sched(p, [0.0], [60.0]), rotations="midpoint")


def test_cli_json(capsys):
    path = str(PROBLEMS / "paper_single_position.toml")
    assert main(["observability", path, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rank"] == 9 and out["n_states"] == 12
    assert {"name", "degree", "predicted_sigma"} <= set(out["states"][0])
    assert set(out["predicted_sigma_arcsec"]) == {"heading", "pitch", "roll"}
    assert len(out["singular_values"]) == 12 and len(out["unobservable"]) == 3
    p = load_problem(path)
    sched = schedule_from_args(p)
    ref = cov.predict(p, sched).attitude_sigma[-1]
    assert_allclose(out["predicted_sigma_arcsec"]["heading"], ref[2] / 4.84813681109536e-06, rtol=1e-9, atol=0)


def test_cli_table_and_errors(capsys):
    path = str(PROBLEMS / "paper_two_position.toml")
    assert main(["observability", path, "--angles", "0,180", "--dwells", "120,120", "--ideal-rotations"]) == 0
    text = capsys.readouterr().out
    assert "rank 12 of 12" in text and "heading" in text and "nabla_x" in text
    assert main(["observability", path, "--angles", "0,180", "--dwells", "120"]) == 2
    assert "--dwells" in capsys.readouterr().err


def test_cli_schedule_file_and_rotation_mode(tmp_path, capsys):
    path = str(PROBLEMS / "paper_two_position.toml")
    p = load_problem(path)
    schedule_from_args(p, None, [0.0, 180.0], [100.0, 100.0]).save(tmp_path / "s.json")
    assert main(["observability", path, "--schedule", str(tmp_path / "s.json"), "--rotations", "transition",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rank"] == 12 and out["rotations"] == "transition"
    assert out["schedule"]["total_s"] == pytest.approx(207.0, abs=1e-9)


def test_zero_duration_schedule_is_rejected():
    from schedopt.schedule import Schedule
    from schedopt.spec import SpecError
    p = make_problem()
    sched = Schedule.from_angles([0.0], [0.0], p.mechanism)
    with pytest.raises(SpecError):
        ob.analyze(p, sched)
    with pytest.raises(SpecError):
        cov.predict(p, sched)


def test_segment_transitions_match_expm_and_the_measurement_intervals():
    """Dwell transitions equal expm(F tau) (the series form against scipy's Pade form), and
    the segments compose to the same Phi(T, 0) as the 1 s measurement intervals: two
    cuttings of one time line."""
    from scipy.linalg import expm
    p = make_problem(states="scale_factor", gyro_sf=10.0, accel_sf=10.0, pitch=2.0, heading=50.0)
    sched = _sched(p, [0.0, 180.0, 30.0], [50.25, 60.5, 40.0])
    segs = ob.segments(p, sched)
    assert len(segs) == 5 and [s[3] for s in segs] == [True] * 5
    assert_allclose(sum(s[1] for s in segs), sched.total, rtol=1e-14, atol=0)
    for f, tau, phi, _ in segs[::2]:
        ref = expm(f * tau)
        assert_allclose(phi, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
    total = np.eye(18)
    for _, _, phi, _ in segs:
        total = phi @ total
    fisher = ob.fisher_information(p, sched)
    assert_allclose(total, fisher.transition, rtol=0, atol=1e-11 * np.max(np.abs(total)))
    # The rotation segment's F is frozen at mid-rotation, orientation and rate.
    t_mid = sched.dwell_starts[0] + 50.25 + 0.5 * sched.transitions[0].duration
    c = em.constants(p)
    f_mid = em.system_matrix(c, p.attitude.mat_nb @ sched.mat_bs(t_mid), sched.rate_bs_s(t_mid))
    assert_allclose(segs[1][0], f_mid, rtol=0, atol=1e-12 * np.max(np.abs(f_mid)))


def test_information_root_of_runs_equals_the_rows_written_out():
    """A run of identical intervals folded by doubling gives the Gramian and the singular
    values of its rows written out, and the transition over the run; lengths with every
    binary digit, an unmeasured last interval, and stretches of single intervals."""
    rng = np.random.default_rng(3)
    n, p = 7, 3
    rows = rng.normal(size=(p, n))
    phis = 0.999 * np.linalg.qr(np.eye(n) + 0.05 * rng.normal(size=(4, n, n)))[0]
    repeat = np.array([1, 777, 1, 1, 256, 1])
    update = np.array([True, True, True, True, True, False])
    index = [0, 1, 2, 3, 1, 2]
    steps = cov.Intervals(np.arange(6.0), phis[index], np.zeros((6, n, n)), update, repeat)
    full = np.repeat(phis[index], repeat, axis=0)
    carry, stacked = np.eye(n), []
    for k, f in enumerate(full):
        carry = f @ carry
        if np.repeat(update, repeat)[k]:
            stacked.append(rows @ carry)
    stacked = np.vstack(stacked)
    r, transition = ob.information_root(steps, rows)
    gram = stacked.T @ stacked
    assert_allclose(r.T @ r, gram, rtol=0, atol=1e-11 * np.abs(gram).max())
    assert_allclose(np.linalg.svd(r, compute_uv=False), np.linalg.svd(stacked, compute_uv=False), rtol=1e-10)
    assert_allclose(transition, carry, rtol=0, atol=1e-12)
    # The intervals written out, one each, give the same factor's Gramian.
    each = cov.Intervals(np.arange(len(full)), full, np.zeros_like(full), np.repeat(update, repeat))
    r1, t1 = ob.information_root(each, rows)
    assert_allclose(r1.T @ r1, gram, rtol=0, atol=1e-11 * np.abs(gram).max())
    assert_allclose(t1, carry, rtol=0, atol=1e-12)
    # Nothing measured: no rows.
    none = cov.Intervals(np.arange(2.0), phis[:2], np.zeros((2, n, n)), np.array([False, False]), np.array([1, 300]))
    r0, t0 = ob.information_root(none, rows)
    assert r0.shape == (0, n)
    assert_allclose(t0, np.linalg.matrix_power(phis[1], 300) @ phis[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["paper_two_position", "psins_matched", "mems_north_finder", "tactical_fog"])
def test_fisher_information_of_runs_equals_that_of_every_measurement(name):
    """The Fisher information over final_intervals (runs by doubling) against the
    measurement intervals one by one: the matrix, log-determinant, rank, singular values
    and the transition over the schedule."""
    from schedopt.problem import reference_schedule
    prob = load_problem(PROBLEMS / f"{name}.toml")
    sched = reference_schedule(prob)
    runs = cov.final_intervals(prob, sched)
    every = cov.measurement_intervals(prob, sched)
    assert runs.repeat.sum() == len(every.phi) and runs.times[-1] == every.times[-1]
    # At 1 Hz no dwell reaches DOUBLING_RUN measurements; at 50 Hz the dwells are runs.
    assert (len(runs.phi) < len(every.phi) / 10) == (prob.alignment.measurement_rate >= 10.0)
    a = ob.fisher_information(prob, sched, steps=runs)
    b = ob.fisher_information(prob, sched, steps=every)
    assert_allclose(a.matrix, b.matrix, rtol=0, atol=1e-11 * np.abs(b.matrix).max())
    assert_allclose(a.logdet, b.logdet, rtol=1e-8)
    assert a.gramian_rank == b.gramian_rank
    s = b.gramian_singular_values
    strong = s > 1e-8 * s[0]
    assert_allclose(a.gramian_singular_values[strong], s[strong], rtol=1e-9)
    assert_allclose(a.transition, b.transition, rtol=0, atol=1e-11 * np.abs(b.transition).max())


def test_fisher_spectrum_keeps_its_accuracy_over_sixteen_decades(monkeypatch):
    """A square root with singular values from 1e-8 to 1e8 (eigenvalues of I from 1 to
    1e16): the eigenvalues, log-determinant and posterior sigmas come from its SVD, exact
    to rounding, where decomposing I itself is off by about eps * 1e16 near the prior's 1."""
    rng = np.random.default_rng(4)
    m = 6
    s = np.logspace(8, -8, m)
    u = np.linalg.qr(rng.normal(size=(9, m)))[0]
    v = np.linalg.qr(rng.normal(size=(m, m)))[0]
    rows = (u * s) @ v.T                                   # 9 x 6, singular values s
    prob = make_problem()
    c = em.constants(prob)
    p0 = em.initial_covariance(prob, c)
    keep = np.flatnonzero(em.estimated(p0))[:m]
    scale = np.sqrt(np.diag(p0))
    w = 1.0 / prob.alignment.velocity_noise ** 2
    # A factor whose kept, scaled columns are the rows above (the other states unseen).
    factor = np.zeros((9, c.n_states))
    factor[:, keep] = rows / (scale[keep] * np.sqrt(w))
    monkeypatch.setattr(ob, "information_root", lambda steps, h: (factor, np.eye(c.n_states)))
    monkeypatch.setattr(ob.em, "estimated", lambda p: np.isin(np.arange(c.n_states), keep))
    f = ob.fisher_information(prob, _sched(prob, [0.0], [60.0]))
    # The SVD's singular values carry an absolute error of about eps * s_max: an
    # eigenvalue 1 + s^2 is off by about eps s_max s, not eps s_max^2.
    assert_allclose(f.eigenvalues, np.sort(1.0 + s ** 2), rtol=1e-8)
    assert_allclose(f.logdet, np.sum(np.log1p(s ** 2)), rtol=1e-10)
    want = np.sqrt((v ** 2) @ (1.0 / (1.0 + s ** 2)))
    assert_allclose(f.posterior_sigma, want, rtol=1e-8)
    strong = s > 1e-6 * s[0]
    assert_allclose(f.gramian_singular_values[strong], s[strong], rtol=1e-8)
