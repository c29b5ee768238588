"""Plans judged over what the user does not know: heading 1-sigma per scenario, regret, minimum time.

The scenarios come from a problem's ``[uncertainty]`` section (:mod:`schedopt.uncertainty`).
Every scenario is a *matched filter*: its filter assumes the scenario's own noise, biases,
latitude and attitude, so a scenario answers "what does this plan give if the IMU (or the
site) turns out to be like this, and the filter is tuned to it". Every number here is the
analysis core's (:func:`schedopt.covariance.predict`).

``heading sigma``
    The predicted final heading 1-sigma of a schedule in each scenario.
``regret``
    A plan's sigma in a scenario divided by the best sigma any plan of the comparison
    reaches in that scenario (1 for the best plan there, >= 1 otherwise).
``worst``, ``mean``
    The largest and the mean sigma over the scenarios (the ``robust_heading`` and
    ``expected_heading`` objectives of the designer).
``minimum time``
    The shortest fine alignment, in whole measurement intervals, at which a plan's
    pattern (its angles and axes, its dwells in the same proportions, its rotations) meets
    a heading target: nominally, in every scenario, or on the mean. The filter measures
    at ``dt, 2 dt, ...``; between two measurements the heading 1-sigma only grows, so the
    shortest time meeting a target is a measurement instant. Found over the measurement
    instants by regula falsi in (log time, log sigma), safeguarded by bisection, taking the
    sigma to fall with the alignment time: the result meets the target and the instant
    before it does not.
"""

from dataclasses import replace

import numpy as np

from . import covariance, kalman, units
from . import errormodel as em
from .schedule import Schedule

#: Rules that reduce the sigma of several scenarios to one number.
RULES = ("nominal", "worst", "mean")
#: Relative slack of a target comparison (rounding of the core) [-].
TARGET_RTOL = 1e-9


def rule_of(kind):
    """The rule of an objective kind: ``worst`` for ``robust_heading``, ``mean`` for
    ``expected_heading``, ``nominal`` otherwise.

    Parameters
    ----------
    kind : str
        Objective kind (:data:`schedopt.spec.OBJECTIVES`).

    Returns
    -------
    str
        One of :data:`RULES`.
    """
    return {"robust_heading": "worst", "expected_heading": "mean"}.get(kind, "nominal")


def heading_sigma(problem, schedule):
    """Predicted final heading 1-sigma [rad] of a schedule under one problem (the analysis core).

    Parameters
    ----------
    problem : Problem
    schedule : Schedule

    Returns
    -------
    float
        Heading 1-sigma at the end of the schedule [rad] (:func:`schedopt.covariance.predict`).
    """
    return float(covariance.predicted_attitude_sigma(problem, schedule)[2])


def _group_key(problem, c):
    """What decides the transition matrices of the core for a schedule: the site, the attitude,
    the state model and its Gauss-Markov parameters, the measurement rate (not the white noise,
    the priors or the measurement noise)."""
    parts = [c.rate_ie_n, c.force_n, np.array([c.r_m, c.r_n, c.tan_lat, problem.alignment.measurement_rate]),
             np.asarray(problem.attitude.mat_nb)]
    if c.markov:
        parts += [c.markov_tau, c.markov_sigma]
    return (c.states, b"".join(np.ascontiguousarray(v, dtype=float).tobytes() for v in parts))


def scenario_sigmas(problems, schedule):
    """Predicted final heading 1-sigma [rad] of a schedule in every scenario.

    The analysis core (:func:`schedopt.covariance.predict`) of every scenario. Scenarios that
    differ only in their white noises, priors and measurement noise share the transition
    matrices (:func:`schedopt.covariance.intervals`), whose discrete noise is linear in
    ``ARW^2`` and ``VRW^2``: it is built once for unit gyro and unit accelerometer noise and
    combined per scenario, then every scenario runs its own Riccati recursion
    (:func:`schedopt.kalman.riccati`), equal to ``predict`` to rounding.

    Parameters
    ----------
    problems : sequence of Problem
        One per scenario (:attr:`schedopt.uncertainty.Scenario.problem`).
    schedule : Schedule

    Returns
    -------
    ndarray (S,)
        [rad].
    """
    out = np.empty(len(problems))
    groups = {}
    consts = [em.constants(q) for q in problems]
    for i, (q, c) in enumerate(zip(problems, consts)):
        groups.setdefault(_group_key(q, c), []).append(i)
    for idx in groups.values():
        if len(idx) == 1:
            out[idx[0]] = heading_sigma(problems[idx[0]], schedule)
            continue
        q0, c0 = problems[idx[0]], consts[idx[0]]
        mat_nb = q0.attitude.mat_nb
        dt = 1.0 / q0.alignment.measurement_rate
        unit_g = covariance.intervals(replace(c0, arw=1.0, vrw=0.0), schedule, mat_nb, dt)
        unit_a = covariance.intervals(replace(c0, arw=0.0, vrw=1.0), schedule, mat_nb, dt)
        h = em.measurement_matrix(c0)
        jac = em.euler_error_jacobian(mat_nb)
        for i in idx:
            q, c = problems[i], consts[i]
            qd = c.arw ** 2 * unit_g.qd + c.vrw ** 2 * unit_a.qd
            covs, _ = kalman.riccati(em.initial_covariance(q, c), unit_g.phi, qd, h, em.measurement_noise(q),
                                     unit_g.update)
            out[i] = kalman.attitude_sigma(covs[-1], jac)[2]
    return out


def reduce(sigmas, rule):
    """One number [rad] from the scenario sigmas (S,): their maximum (``worst``), their mean
    (``mean``) or the only one (``nominal``).

    Parameters
    ----------
    sigmas : array_like (S,)
        Heading 1-sigma in every scenario [rad].
    rule : str
        One of :data:`RULES`.

    Returns
    -------
    float
        The reduced sigma [rad].

    Raises
    ------
    ValueError
        For an unknown rule, or the ``nominal`` rule with other than one sigma.
    """
    s = np.asarray(sigmas, dtype=float)
    if rule == "worst":
        return float(s.max())
    if rule == "mean":
        return float(s.mean())
    if rule == "nominal":
        if s.size != 1:
            raise ValueError("the nominal rule takes the sigma of one problem")
        return float(s[0])
    raise ValueError(f"rule must be one of {RULES}")


def regret_table(scenarios, plans):
    """Heading 1-sigma of every plan in every scenario, and its regret.

    Parameters
    ----------
    scenarios : sequence of Scenario
        :func:`schedopt.uncertainty.scenarios`.
    plans : sequence of (name, source, Schedule) or (name, source, Schedule, sigmas)
        The plans; ``sigmas`` (S,) [rad] when already computed.

    Returns
    -------
    dict
        JSON-ready: ``scenarios`` (``[{"name", "values"}]``, values in engineering
        units), ``matched_filter`` (True: every scenario's filter assumes its own
        values), ``best_arcsec`` (S,) and ``best_plan`` (S,) (the least sigma any plan
        reaches in each scenario, and which), and ``plans``: per plan ``name``,
        ``source``, ``heading_sigma_arcsec`` (S,), ``regret`` (S,) [-],
        ``worst_arcsec``, ``worst_scenario``, ``mean_arcsec``, ``worst_regret`` and
        ``mean_regret``.
    """
    problems = [s.problem for s in scenarios]
    rows = []
    for item in plans:
        name, source, schedule = item[:3]
        sig = np.asarray(item[3], dtype=float) if len(item) > 3 else scenario_sigmas(problems, schedule)
        rows.append((name, source, sig))
    if not rows:
        raise ValueError("a regret table needs at least one plan")
    table = np.array([r[2] for r in rows])
    best = table.min(axis=0)
    who = table.argmin(axis=0)
    regret = table / best
    out_plans = []
    for (name, source, sig), reg in zip(rows, regret):
        k = int(np.argmax(sig))
        out_plans.append({"name": name, "source": source,
                          "heading_sigma_arcsec": (sig / units.ARCSEC).tolist(), "regret": reg.tolist(),
                          "worst_arcsec": float(sig.max() / units.ARCSEC), "worst_scenario": scenarios[k].name,
                          "mean_arcsec": float(sig.mean() / units.ARCSEC), "worst_regret": float(reg.max()),
                          "mean_regret": float(reg.mean())})
    return {"scenarios": [{"name": s.name, "values": dict(s.values)} for s in scenarios], "matched_filter": True,
            "best_arcsec": (best / units.ARCSEC).tolist(), "best_plan": [rows[int(i)][0] for i in who],
            "plans": out_plans}


def _shares(schedule):
    d = np.asarray(schedule.dwells, dtype=float)
    return d / d.sum()


def scaled_schedule(schedule, total, mechanism=None):
    """The schedule's pattern over another total time: same angles and axes, the dwells in the
    same proportions filling ``total`` less the rotations [s]; None if no time is left to dwell.

    Parameters
    ----------
    schedule : Schedule
    total : float
        Fine-alignment time [s].
    mechanism : Mechanism, optional
        Rotation limits (default the schedule's).

    Returns
    -------
    Schedule or None
        The scaled schedule on ``mechanism``, lasting ``total``; None if the rotations
        alone take ``total`` or more.
    """
    mech = schedule.mechanism if mechanism is None else mechanism
    probe = Schedule.from_angles(schedule.angles, np.zeros(schedule.n_positions), mech, schedule.axes)
    free = float(total) - probe.rotation_time
    if free <= 0:
        return None
    return Schedule.from_angles(schedule.angles, _shares(schedule) * free, mech, schedule.axes)


def plan_min_time(problems, schedule, target, rule, bound, min_dwell, dt, mechanism=None):
    """Shortest fine alignment at which a plan's pattern meets a heading target (module docstring).

    Parameters
    ----------
    problems : sequence of Problem
        The scenarios' problems (one for the ``nominal`` rule).
    schedule : Schedule
        The plan; its angles, axes and dwell proportions are kept.
    target : float
        Heading 1-sigma to meet [rad].
    rule : str
        One of :data:`RULES`.
    bound : float
        Longest fine alignment allowed [s] (``alignment.fine_time``).
    min_dwell : float
        Shortest dwell allowed [s] (``family.min_dwell``).
    dt : float
        Measurement interval [s].
    mechanism : Mechanism, optional
        Rotation limits (default the schedule's).

    Returns
    -------
    dict
        ``feasible``; ``min_time_s`` [s] (None when not feasible); ``heading_sigma_arcsec``
        (by the rule, at the minimum time; at the bound when not feasible);
        ``bound_s``; ``bound_heading_sigma_arcsec`` (at the bound); ``evaluations``.
    """
    mech = schedule.mechanism if mechanism is None else mechanism
    probe = Schedule.from_angles(schedule.angles, np.zeros(schedule.n_positions), mech, schedule.axes)
    lo_time = probe.rotation_time + min_dwell / float(_shares(schedule).min())
    count = [0]

    def metric(t):
        count[0] += 1
        s = scaled_schedule(schedule, t, mech)
        return reduce(scenario_sigmas(problems, s), rule)

    k_hi = int(np.floor(bound / dt + 1e-9))
    k_lo = int(np.ceil(lo_time / dt - 1e-9))
    out = {"feasible": False, "min_time_s": None, "heading_sigma_arcsec": None, "bound_s": float(bound),
           "bound_heading_sigma_arcsec": None, "evaluations": 0}
    if k_hi < max(k_lo, 1):
        out["reason"] = (f"the pattern needs at least {lo_time:.6g} s (rotations and {min_dwell:g} s dwells) "
                         f"but the bound is {bound:g} s")
        return out
    k_lo = max(k_lo, 1)
    hi = metric(k_hi * dt)
    out["bound_heading_sigma_arcsec"] = hi / units.ARCSEC
    limit = target * (1 + TARGET_RTOL)
    if hi > limit:
        out.update(heading_sigma_arcsec=hi / units.ARCSEC, evaluations=count[0],
                   reason=f"{hi / units.ARCSEC:.6g} arcsec at the bound {k_hi * dt:g} s > target "
                          f"{target / units.ARCSEC:.6g} arcsec")
        return out
    side = None
    lo = metric(k_lo * dt)
    best_k, best = (k_lo, lo) if lo <= limit else (k_hi, hi)
    a, b = k_lo, k_hi
    fa, fb = np.log(lo / target), np.log(hi / target)
    same = 0
    # Invariant: a fails (or is the lower end), b meets the target. Regula falsi in
    # (log t, log sigma), a bisection after two steps that moved the same end.
    while lo > limit and b - a > 1:
        if same >= 2:
            k, same = (a + b) // 2, 0
        else:
            la, lb = np.log(a), np.log(b)
            k = int(np.ceil(np.exp(la + (lb - la) * fa / (fa - fb)) - 1e-9))
        k = min(max(k, a + 1), b - 1)
        v = metric(k * dt)
        if v <= limit:
            same = same + 1 if side == "b" else 1
            side = "b"
            b, fb, best_k, best = k, np.log(v / target), k, v
        else:
            same = same + 1 if side == "a" else 1
            side = "a"
            a, fa = k, np.log(v / target)
    out.update(feasible=True, min_time_s=float(best_k * dt), heading_sigma_arcsec=best / units.ARCSEC,
               evaluations=count[0])
    return out
