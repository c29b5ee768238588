"""Time the predicted attitude sigma of a 3-position, 240 s schedule against its budget.

The designer evaluates the prediction in its inner loop. Budgets: 3 ms for the
12-state model, 5 ms for the 18-state one. The figures are medians of CPU time
(``time.process_time``) over repeated runs, printed beside the budget, with the
speed-up over the previous implementation (per-piece Van Loan discretisation of the
full model, sub-steps composed by pairwise reduction, and a Python Riccati loop),
which is kept here, and only here, for that comparison, timed in the same run. The
24-state Gauss-Markov models of ``mems_north_finder`` and ``tactical_fog_indexing`` (the
core's general path, no budget; its series runs on the blocks of the triangular model)
are timed beside the series of the whole ``n x n`` matrix and the previous
discretisation, the Taylor series of the whole ``2n x 2n`` Van Loan matrix, and the
final covariance of the 50 Hz ``psins_matched`` case beside its whole history.

Run: ``python benchmarks/bench_covariance.py`` (imports the installed package).
"""

import contextlib
import os
import statistics
import time
from pathlib import Path

import numpy as np

from schedopt import covariance, kalman, metrics, observability, units
from schedopt import errormodel as em
from schedopt.problem import load_problem, reference_schedule
from schedopt.sim import kalman as sim_kalman

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "three_position_single_axis.toml"
BUDGET_MS = {"basic": 3.0, "scale_factor": 5.0}


# -- the previous implementation, for the speed-up and the agreement ------------------
def _old_compose(phi_a, qd_a, phi_b, qd_b):
    return phi_b @ phi_a, phi_b @ qd_a @ np.swapaxes(phi_b, -1, -2) + qd_b


def _old_reduce(phi, qd):
    while phi.shape[1] > 1:
        if phi.shape[1] % 2:
            n = phi.shape[-1]
            pad = np.broadcast_to(np.eye(n), phi.shape[:1] + (1, n, n))
            phi = np.concatenate([phi, pad], 1)
            qd = np.concatenate([qd, np.zeros_like(pad)], 1)
        phi, qd = _old_compose(phi[:, 0::2], qd[:, 0::2], phi[:, 1::2], qd[:, 1::2])
    return phi[:, 0], qd[:, 0]


def _old_intervals(c, schedule, mat_nb, dt, rotation_step):
    n = c.n_states
    total = schedule.total
    n_meas = int(np.floor(total / dt + 1e-9))
    times = dt * np.arange(1, n_meas + 1)
    if total - (times[-1] if n_meas else 0.0) > 1e-9:
        times = np.append(times, total)
    update = np.abs(times / dt - np.round(times / dt)) < 1e-9
    segs = [s for s in schedule.segments() if s[3] > s[2]]
    inner = [s[3] for s in segs[:-1] if s[3] < total - 1e-9]
    cuts = np.unique(np.concatenate([[0.0], times, inner]))
    cuts = cuts[np.concatenate([[True], np.diff(cuts) > 1e-9])]
    cuts[-1] = total
    starts, ends = cuts[:-1], cuts[1:]
    seg_ends = np.array([s[3] for s in segs])
    seg_of = np.minimum(np.searchsorted(seg_ends, 0.5 * (starts + ends)), len(segs) - 1)
    phis = np.empty((len(starts), n, n))
    qds = np.empty((len(starts), n, n))
    cache, rot = {}, []
    for i in range(len(starts)):
        kind, k, s0, s1 = segs[seg_of[i]]
        if kind == "rotation":
            rot.append(i)
            continue
        h = ends[i] - starts[i]
        key = (k, round(h, 9))
        if key not in cache:
            c_ns = mat_nb @ schedule.mat_bs(0.5 * (s0 + s1))
            sq = max(0, int(np.ceil(np.log2(max(h, 1e-300) * 16.0))))
            cache[key] = _full_van_loan(em.system_matrix(c, c_ns), em.noise_matrix(c, c_ns), h, squarings=sq)
        phis[i], qds[i] = cache[key]
    if rot:
        rot = np.array(rot)
        h = ends[rot] - starts[rot]
        m = np.maximum(1, np.ceil(h / rotation_step - 1e-9)).astype(int)
        j = np.arange(int(m.max()))
        valid = j[None, :] < m[:, None]
        tv = (starts[rot, None] + (j[None, :] + 0.5) * (h / m)[:, None])[valid]
        c_ns = mat_nb @ schedule.mat_bs(tv)
        f = em.system_matrix(c, c_ns, schedule.rate_bs_s(tv).T)
        hs = np.broadcast_to((h / m)[:, None], valid.shape)[valid]
        p_v, q_v = _full_van_loan(f, em.noise_matrix(c, c_ns), hs[:, None, None], order=6, squarings=0)
        sub_phi = np.broadcast_to(np.eye(n), valid.shape + (n, n)).copy()
        sub_qd = np.zeros(valid.shape + (n, n))
        sub_phi[valid], sub_qd[valid] = p_v, q_v
        phis[rot], qds[rot] = _old_reduce(sub_phi, sub_qd)
    owner = np.searchsorted(times, ends - 1e-9)
    out_phi = np.empty((len(times), n, n))
    out_qd = np.empty((len(times), n, n))
    first = np.ones(len(times), dtype=bool)
    for i in range(len(starts)):
        o = owner[i]
        if first[o]:
            out_phi[o], out_qd[o] = phis[i], qds[i]
            first[o] = False
        else:
            out_phi[o], out_qd[o] = _old_compose(out_phi[o], out_qd[o], phis[i], qds[i])
    return out_phi, 0.5 * (out_qd + np.swapaxes(out_qd, -1, -2)), update


def _full_van_loan(f, q, dt, xp=None, order=10, squarings=4):
    """The previous :func:`schedopt.errormodel.discretize` (NumPy): the Taylor series of the
    whole ``2n x 2n`` Van Loan matrix, squared as a whole."""
    f = np.asarray(f, dtype=float)
    q = np.broadcast_to(np.asarray(q, dtype=float), f.shape)
    n = f.shape[-1]
    a = np.concatenate([np.concatenate([-f, q], -1),
                        np.concatenate([np.zeros_like(f), np.swapaxes(f, -1, -2)], -1)], -2)
    a = a * (dt / 2.0**squarings)
    e = term = np.eye(2 * n)
    for k in range(1, order + 1):
        term = term @ a * (1.0 / k)
        e = e + term
    for _ in range(squarings):
        e = e @ e
    phi = np.swapaxes(e[..., n:, n:], -1, -2)
    return phi, phi @ e[..., :n, n:]


@contextlib.contextmanager
def _previous_discretisation(whole=True):
    """Run the core with the series of the whole ``n x n`` matrix (``whole=False``), or
    with :func:`_full_van_loan` of the whole ``2n x 2n`` matrix (``whole=True``), in place
    of the series on the blocks of a triangular model."""
    kept, kept_tri = em.discretize, em.triangular
    em.triangular = lambda *a: False
    if whole:
        em.discretize = _full_van_loan
    try:
        yield
    finally:
        em.discretize, em.triangular = kept, kept_tri


def _old_predict(problem, schedule, states):
    c = em.constants(problem, states)
    mat_nb = problem.attitude.mat_nb
    p = em.initial_covariance(problem, c)
    r = em.measurement_noise(problem)
    phi, qd, update = _old_intervals(c, schedule, mat_nb, 1.0 / problem.alignment.measurement_rate,
                                     covariance.ROTATION_STEP)
    covs = [p]
    for i in range(len(phi)):
        p = phi[i] @ p @ phi[i].T + qd[i]
        if update[i]:
            hp = p[:3]
            p = p - hp.T @ np.linalg.solve(hp[:, :3] + r, hp)
            p = 0.5 * (p + p.T)
        covs.append(p)
    covs = np.array(covs)
    jac = em.euler_error_jacobian(mat_nb)
    att = np.einsum("ij,kjl,ml->kim", jac, covs[:, 3:6, 3:6], jac)
    return covs, np.sqrt(np.maximum(np.diagonal(att, axis1=1, axis2=2), 0.0))


# -- timing ------------------------------------------------------------------------------
def _old_metrics(problem, schedule):
    """The previous final metrics' work: every measurement interval, the whole history and
    the Fisher information over every measurement (the figures' other parts cost little)."""
    steps = covariance.measurement_intervals(problem, schedule)
    hist = covariance.predict(problem, schedule, steps=steps)
    return hist, observability.analyze(problem, schedule, history=hist, steps=steps)


def _cpu_ms(func, repeat):
    """Median and best CPU time [ms] of ``repeat`` calls after one warm-up call."""
    func()
    runs = []
    for _ in range(repeat):
        t0 = time.process_time()
        func()
        runs.append(time.process_time() - t0)
    return 1e3 * statistics.median(runs), 1e3 * min(runs)


def main():
    problem = load_problem(PROBLEM)
    schedule = reference_schedule(problem)
    print(f"schedule: {schedule!r}, rotations {schedule.rotation_time:g} s, "
          f"{problem.alignment.measurement_rate:g} Hz updates, rotation sub-step {covariance.ROTATION_STEP} s")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; CPU-time medians")
    t0 = time.perf_counter()
    kalman.riccati(np.eye(2), np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), np.eye(1, 2), np.eye(1))
    print(f"first Riccati run in this process (compiled loop loaded or compiled): "
          f"{time.perf_counter() - t0:.2f} s")
    sigma = covariance.predicted_attitude_sigma(problem, schedule)
    print(f"predicted heading 1-sigma: {sigma[2] / units.ARCSEC:.3f} arcsec")
    print(f"{'covariance.predict':34s} {'median':>9s} {'best':>9s} {'budget':>8s}  {'old median':>10s} "
          f"{'speed-up':>8s}  agreement with the old path")
    for states, n in (("basic", 12), ("scale_factor", 18)):
        new = covariance.predict(problem, schedule, states)
        old_covs, old_sigma = _old_predict(problem, schedule, states)
        d = np.sqrt(np.einsum("kii->ki", old_covs))
        d = np.where(d > 0, d, 1.0)
        diff = np.max(np.abs(new.covariance - old_covs) / (d[:, :, None] * d[:, None, :]))
        sig_diff = np.max(np.abs(new.attitude_sigma / old_sigma - 1.0))
        med, best = _cpu_ms(lambda: covariance.predict(problem, schedule, states), 50)
        old_med, _ = _cpu_ms(lambda: _old_predict(problem, schedule, states), 20)
        budget = BUDGET_MS[states]
        verdict = "within" if med <= budget else "OVER"
        print(f"{f'{n} states ({states})':34s} {med:7.2f}ms {best:7.2f}ms {budget:6.1f}ms  {old_med:8.2f}ms "
              f"{old_med / med:7.1f}x  P {diff:.1e}, sigma {sig_diff:.1e} relative  [{verdict} budget]")
    # A model with sensor dynamics (Gauss-Markov biases, 24 states) takes the general
    # discretisation path of the core: every distinct sub-step by its own Van Loan series,
    # on the blocks of the triangular model; the series of the whole n x n matrix and the
    # previous one of the whole 2n x 2n matrix are timed beside it.
    for name in ("mems_north_finder", "tactical_fog_indexing"):
        gm = load_problem(PROBLEM.parent / f"{name}.toml")
        gm_plan = reference_schedule(gm)
        med, best = _cpu_ms(lambda: covariance.predict(gm, gm_plan), 10)
        new_sigma = covariance.predict(gm, gm_plan).attitude_sigma
        old = []
        for whole in (False, True):
            with _previous_discretisation(whole):
                old_med, _ = _cpu_ms(lambda: covariance.predict(gm, gm_plan), 5)
                old_sigma = covariance.predict(gm, gm_plan).attitude_sigma
            old.append(f"{old_med:.2f} ms: {old_med / med:.1f}x, sigma "
                       f"{np.max(np.abs(new_sigma / old_sigma - 1.0)):.1e} relative")
        print(f"{f'{name} (Gauss-Markov, general path)':50s} median {med:7.2f} ms   best {best:7.2f} ms   "
              f"(no budget; 10 runs; {gm_plan.n_positions} positions, {gm_plan.total:g} s); whole n x n series "
              f"{old[0]}; whole 2n x 2n Van Loan matrix {old[1]}")
    # Fast updates: psins_matched measures at 50 Hz, 12 000 intervals; the final
    # covariance alone (the designer's core evaluations) composes its dwells by doubling.
    ps = load_problem(PROBLEM.parent / "psins_matched.toml")
    ps_plan = reference_schedule(ps)
    full = covariance.predict(ps, ps_plan)
    end = covariance.predict(ps, ps_plan, final_only=True)
    # The two in turn, so that a change of the host's speed during the run hits both.
    pairs = [(_cpu_ms(lambda: covariance.predict(ps, ps_plan), 1)[0],
              _cpu_ms(lambda: covariance.predict(ps, ps_plan, final_only=True), 1)[0]) for _ in range(15)]
    full_med, end_med = (statistics.median(x) for x in zip(*pairs))
    print(f"{'psins_matched, 50 Hz updates, final only':50s} median {end_med:7.2f} ms   (no budget; 15 runs, in turn "
          f"with the whole history) whole history {full_med:.2f} ms: {full_med / end_med:.2f}x, heading sigma "
          f"{abs(end.attitude_sigma[-1, 2] / full.attitude_sigma[-1, 2] - 1.0):.1e} relative")
    # Its Fisher information takes the transitions from the start at every interval: the
    # compiled loop beside the same loop interpreted (the previous path), in turn.
    phi = covariance.measurement_intervals(ps, ps_plan).phi
    out = np.empty_like(phi)
    kalman.transition_products(phi)
    pairs = [(_cpu_ms(lambda: kalman.transition_products(phi), 1)[0],
              _cpu_ms(lambda: kalman._products_loop(phi, out), 1)[0]) for _ in range(7)]
    comp_med, interp_med = (statistics.median(x) for x in zip(*pairs))
    agree = np.max(np.abs(kalman.transition_products(phi) - out)) / np.max(np.abs(out))
    print(f"{'psins_matched, transition products (50 Hz)':50s} median {comp_med:7.2f} ms   (no budget; 7 runs, in "
          f"turn with the interpreted loop; {len(phi)} intervals) interpreted {interp_med:.2f} ms: "
          f"{interp_med / comp_med:.1f}x, products {agree:.1e} relative")
    # The final metrics take the final covariance and the Fisher information from the runs
    # of identical intervals (covariance.final_intervals); beside them, in turn, the
    # previous path: every measurement interval, the whole history, the Fisher
    # information over every measurement.
    m = metrics.evaluate(ps, ps_plan)
    old_hist, old_obs = _old_metrics(ps, ps_plan)
    pairs = [(_cpu_ms(lambda: metrics.evaluate(ps, ps_plan), 1)[0], _cpu_ms(lambda: _old_metrics(ps, ps_plan), 1)[0])
             for _ in range(7)]
    med, old_med = (statistics.median(x) for x in zip(*pairs))
    walls = []
    for _ in range(5):
        t0 = time.perf_counter()
        metrics.evaluate(ps, ps_plan)
        walls.append(time.perf_counter() - t0)
    head = abs(m["predicted_sigma_arcsec"]["heading"] * units.ARCSEC / old_hist.attitude_sigma[-1, 2] - 1.0)
    logdet = abs(m["fisher_logdet"] / old_obs.fisher.logdet - 1.0)
    print(f"{'psins_matched, metrics.evaluate (50 Hz)':50s} median {med:7.2f} ms   (no budget; 7 runs, in turn with "
          f"the previous path; wall median {1e3 * statistics.median(walls):.2f} ms) previous path {old_med:.2f} ms: "
          f"{old_med / med:.1f}x, heading sigma {head:.1e}, Fisher log-det {logdet:.1e} relative")
    plan = sim_kalman.measurement_plan(int(round(schedule.total * 100)), 100.0, problem.alignment.measurement_rate)
    for name, func, repeat in [
        ("simulator NominalFilter (100 Hz sub-steps)", lambda: sim_kalman.NominalFilter(problem, schedule, plan), 10),
        ("observability.analyze (TOM, Gramian, Riccati)", lambda: observability.analyze(problem, schedule), 10),
        ("metrics.evaluate", lambda: metrics.evaluate(problem, schedule), 10),
    ]:
        med, best = _cpu_ms(func, repeat)
        print(f"{name:50s} median {med:7.2f} ms   best {best:7.2f} ms   (no budget; {repeat} runs)")


if __name__ == "__main__":
    main()
