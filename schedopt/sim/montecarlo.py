"""Monte Carlo validation of a schedule: many simulated alignments, seeded and vectorised.

Time line of one run: coarse alignment at position 1 for ``alignment.coarse_time``
(IMU static at the first position's gimbal angles), then the schedule, which is the fine
alignment (``schedule.total`` seconds). At the end the navigated ``C_s^n`` is turned into
the body attitude with the gimbal angles, ``C^_b^n = C^_s^n (C_s^b)^T`` (the turntable's
angle readout is taken as exact), and compared with the true ``C_b^n``.

All runs advance together: every quantity carries a run axis, and what is common to all
runs (ideal increments, the filter's covariance and gains) is computed once. Chunks of
runs may go to worker processes; a run's numbers depend only on the seed and its index.

Kernels
    Between two filter updates, the IMU output, its compensation with the filter's
    estimates and the strapdown mechanisation run in the compiled kernel of
    :mod:`schedopt.sim._compiled` (default, ``kernel="compiled"``) or in the NumPy
    reference of :mod:`schedopt.sim.truth` and :mod:`schedopt.sim.strapdown`
    (``kernel="numpy"``); both give the same numbers to rounding. The updates, the
    feedback and the statistics are the same NumPy code for both.
Interrupts and progress
    :func:`simulate` checks :func:`schedopt._interrupt.check` after every filter
    interval and kernel call (each a few milliseconds), ends its worker processes at
    once on an interrupt (the workers ignore SIGINT themselves), and reports progress
    through :class:`schedopt._progress.Progress`. :func:`estimate` predicts its wall
    time and memory.
"""

import math
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, fields

import numpy as np

from .. import _interrupt, _jit
from .. import errormodel as em
from .. import kalman as kalman_core
from .. import units
from .._progress import Progress
from ..rotation import euler_from_mat, mat_from_rotvec, small_angle_from_mat
from ..spec import SpecError
from . import engine, kalman, strapdown, truth

#: Options accepted by :func:`simulate` with their allowed values.
OPTIONS = {
    "initial": ("coarse", "sampled"),
    "filter_model": ("nominal", "per_run"),
    "imu_errors": (True, False),
    "measurement_noise": (True, False),
    "chunk_size": "an integer >= 1",
    "segment": "an integer >= 1",
    "kernel": ("compiled", "numpy"),
    "fixed_errors": (True, False),
}
_DEFAULTS = {"initial": "coarse", "filter_model": "nominal", "imu_errors": True,
             "measurement_noise": True, "chunk_size": 1000, "segment": 100, "kernel": "compiled",
             "fixed_errors": False}

#: State groups of the NEES breakdown (``nees["groups"]``): name and the groups of
#: :func:`schedopt.errormodel.state_slices` it holds; ``extras`` are the scale-factor and
#: misalignment states of extended models, ``markov`` the Gauss-Markov bias states.
NEES_GROUPS = (("velocity", ("velocity",)), ("attitude", ("attitude",)), ("drift", ("drift",)),
               ("bias", ("bias",)),
               ("extras", ("gyro_scale", "accel_scale", "gyro_misalignment", "accel_misalignment")),
               ("markov", ("gyro_markov", "accel_markov")))
_NEES_KEYS = ("mean", "lower", "upper", "dof", "consistent")

#: Statements printed with every result: what the simulation takes for granted.
ASSUMPTIONS = (
    "static base, no lever arm, position known (transport rate zero)",
    "turntable angle readout exact: C_b^n = C_s^n (C_s^b)^T",
    "zero-velocity measurement = computed velocity + white noise of filter.velocity_noise "
    "per update (base disturbance)",
    "filter model on the nominal C_s^n = C_b^n C_s^b(t); covariance and gains shared by all runs",
    "closed-loop feedback of attitude, velocity and sensor errors after every update",
    "Gauss-Markov biases held constant over each IMU sample",
)


def one_sigma(errors):
    """The paper's statistic ``sqrt(sum e^2 / (n - 1))`` of errors about the truth.

    Parameters
    ----------
    errors : array_like, shape (n,) or (n, k)
        Errors relative to the truth [any unit]; statistics along the first axis.

    Returns
    -------
    float or ndarray (k,)
        The statistic [unit of ``errors``].
    """
    e = np.asarray(errors, dtype=float)
    n = e.shape[0]
    if n < 2:
        raise ValueError("one_sigma needs at least two errors")
    out = np.sqrt(np.sum(e * e, axis=0) / (n - 1))
    return float(out) if out.ndim == 0 else out


def _wrap(a):
    """Angle wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def _stats(e):
    n = len(e)
    return {"mean": float(np.mean(e)),
            "std": float(np.std(e, ddof=1)) if n > 1 else None,
            "rms": float(np.sqrt(np.mean(e * e))),
            "one_sigma": one_sigma(e) if n > 1 else None}


_ANGLES = ("pitch", "roll", "heading")


@dataclass
class SimulationResult:
    """Outcome of :func:`simulate`.

    Parameters
    ----------
    runs, seed : int
        Number of runs and the seed of the simulation.
    errors : ndarray (runs, 3)
        Final pitch, roll, heading errors, computed minus true [rad]; roll and heading
        wrapped to (-pi, pi].
    predicted_sigma : ndarray (3,)
        Filter 1-sigma of pitch, roll, heading at the end [rad] (per-run model: RMS over runs).
    nees : dict
        ``mean``, ``lower``, ``upper`` (95 % chi-square bounds of the mean), ``dof``,
        ``consistent`` and ``per_run`` (runs,) of the full error state at the end;
        ``attitude``: the same for the three misalignment states; ``groups``: the same
        for every group of :data:`NEES_GROUPS` that holds an estimated state (``velocity``,
        ``attitude``, ``drift``, ``bias``, ``extras``, ``markov``), so an inconsistency can be traced
        to its states; with ``record``, ``per_time`` (K,) and ``attitude_per_time`` (K,)
        run means.
    wall_s : float
        Wall-clock time [s].
    history : dict or None
        With ``record``: ``times`` (K,) [s] from the start of the fine alignment,
        ``error_mean``, ``error_std`` (K, 3) [rad] over runs, ``predicted_sigma`` (K, 3)
        [rad], ``errors`` (runs, K, 3) [rad].
    truth : dict
        Drawn constants per run (SI, IMU frame): ``gyro_bias``, ``accel_bias``,
        ``gyro_scale``, ``accel_scale`` (runs, 3), ``gyro_misalignment``,
        ``accel_misalignment`` (runs, 6) [rad] in the order of
        :data:`schedopt.errormodel.MISALIGNMENT_PAIRS`.
    estimates : dict
        Final filter estimates per run, same keys and units as ``truth``.
    covariance : ndarray (n, n) or None
        Filter covariance of the error states at the end [state units^2] (per-run model:
        mean over runs; an alignment that ends in the heading-free stage: the stage's
        covariance of its attitude and sensor errors, ``states`` then empty).
    states : tuple of str
        Names of the error states, in the order of ``covariance``.
    problem : str
        Problem name.
    schedule : dict
        :meth:`schedopt.schedule.Schedule.to_dict` of the simulated schedule.
    options : dict
        Options in force.
    assumptions : tuple of str
        What the simulation takes for granted (:data:`ASSUMPTIONS`, adapted to the options
        and the simulated world).
    converged : bool
        False when the alignment ended in the heading-free first stage with a heading
        1-sigma beyond :data:`schedopt.headingfree.PREDICTION_LIMIT`: no linear model
        predicts it (``predicted_sigma`` holds NaN; ``first_stage`` says why). An
        alignment that ends in the stage below that limit is predicted by the stage's
        own covariance.
    first_stage : dict
        ``mode`` (``"coarse"``, ``"sampled"`` or ``"heading_free"``), and for the heading-free
        stage ``handover_s`` (fine-alignment time at which the linear filter took over, None if
        never) and ``stage_heading_sigma_rad`` (the stage's heading 1-sigma at the handover or
        at the end).
    linear_prediction : ndarray (3,) or None
        The analysis core's prediction (:func:`schedopt.covariance.predict`, the designer's
        number) of pitch, roll, heading 1-sigma [rad], beside the filter's own.
    world : dict
        ``differs`` (a ``[truth]`` section makes the simulated world differ from the filter's
        model), ``differences`` (what differs, in words) and ``unmodelled`` (error sources of
        the IMU the filter's states leave out); ``nees.filter_matches_world`` in
        :meth:`to_dict` is False when either holds, and the chi-square verdict is then no
        check of the filter.
    """

    runs: int
    seed: int
    errors: np.ndarray
    predicted_sigma: np.ndarray
    nees: dict
    wall_s: float
    history: dict | None = None
    truth: dict = field(default_factory=dict)
    estimates: dict = field(default_factory=dict)
    covariance: np.ndarray | None = None
    states: tuple = ()
    problem: str = ""
    schedule: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    assumptions: tuple = ASSUMPTIONS
    converged: bool = True
    first_stage: dict = field(default_factory=dict)
    linear_prediction: np.ndarray | None = None
    world: dict = field(default_factory=dict)

    def statistics(self):
        """``{angle: {mean, std, rms, one_sigma}}`` of the errors [rad].

        Returns
        -------
        dict
            For ``"pitch"``, ``"roll"`` and ``"heading"``: ``mean``, ``std`` (ddof 1),
            ``rms`` and ``one_sigma`` (:func:`one_sigma`) of the final errors over the runs
            [rad], as floats (``std`` and ``one_sigma`` None for a single run).
        """
        return {a: _stats(self.errors[:, i]) for i, a in enumerate(_ANGLES)}

    def to_dict(self, per_run=False):
        """JSON-ready summary in arcsec.

        Parameters
        ----------
        per_run : bool
            Also store every run's errors [rad], NEES and the drawn constants, which
            :meth:`from_dict` needs to rebuild the result.

        Returns
        -------
        dict
            JSON-serialisable: ``<angle>_error_arcsec`` (:meth:`statistics` in arcsec),
            ``predicted_sigma_arcsec`` and ``linear_prediction_arcsec`` per angle,
            ``converged``, ``first_stage`` (``_rad`` keys turned into ``_deg``), ``world``,
            ``nees`` (summaries without the per-run values, plus ``filter_matches_world``),
            ``wall_s``, ``options``, ``assumptions``, ``schedule``; ``history`` in arcsec
            when recorded; ``per_run`` (SI) with ``per_run=True``.
        """
        out = {"runs": self.runs, "seed": self.seed, "problem": self.problem}
        for a, s in self.statistics().items():
            out[f"{a}_error_arcsec"] = {k: (None if v is None else v / units.ARCSEC) for k, v in s.items()}
        out["predicted_sigma_arcsec"] = {a: (float(self.predicted_sigma[i] / units.ARCSEC) if self.converged
                                             else None) for i, a in enumerate(_ANGLES)}
        out["converged"] = bool(self.converged)
        stage_sigma = self.first_stage.get("stage_heading_sigma_rad", float("nan")) / units.DEG
        if not self.converged:
            out["predicted_note"] = ("the heading-free first stage ended with a heading 1-sigma of "
                                     f"{stage_sigma:.3g} deg, beyond what a linear model describes: no prediction "
                                     "of this alignment is possible")
        elif self.first_stage.get("mode") == "heading_free" and self.first_stage.get("handover_s") is None:
            out["predicted_note"] = ("the alignment ended in the heading-free first stage (heading 1-sigma "
                                     f"{stage_sigma:.3g} deg, never small enough for the linear filter): the "
                                     "predicted sigma is the stage's own")
        out["first_stage"] = {k: (v / units.DEG if k.endswith("_rad") else v) for k, v in self.first_stage.items()}
        out["first_stage"] = {k.replace("_rad", "_deg"): v for k, v in out["first_stage"].items()}
        if self.linear_prediction is not None:
            out["linear_prediction_arcsec"] = {a: float(self.linear_prediction[i] / units.ARCSEC)
                                               for i, a in enumerate(_ANGLES)}
        out["world"] = dict(self.world)
        nees = {k: self.nees[k] for k in _NEES_KEYS}
        nees["attitude"] = {k: self.nees["attitude"][k] for k in _NEES_KEYS}
        nees["groups"] = {g: {k: v[k] for k in _NEES_KEYS} for g, v in self.nees.get("groups", {}).items()}
        # The chi-square test checks the filter only where the world is its model.
        nees["filter_matches_world"] = not self.world.get("differs", False) and not self.world.get("unmodelled")
        out["nees"] = nees
        out["wall_s"] = self.wall_s
        out["options"] = dict(self.options)
        out["assumptions"] = list(self.assumptions)
        out["schedule"] = self.schedule
        if self.history is not None:
            h = self.history
            out["history"] = {"times_s": h["times"].tolist(),
                              "error_mean_arcsec": (h["error_mean"] / units.ARCSEC).tolist(),
                              "error_std_arcsec": (h["error_std"] / units.ARCSEC).tolist(),
                              "predicted_sigma_arcsec": (h["predicted_sigma"] / units.ARCSEC).tolist(),
                              "nees_mean": self.nees["per_time"].tolist(),
                              "nees_attitude_mean": self.nees["attitude_per_time"].tolist()}
        if per_run:
            out["per_run"] = {"errors_rad": self.errors.tolist(),
                              "nees": self.nees["per_run"].tolist(),
                              "nees_attitude": self.nees["attitude"]["per_run"].tolist(),
                              "nees_groups": {g: v["per_run"].tolist()
                                              for g, v in self.nees.get("groups", {}).items()},
                              "predicted_sigma_rad": self.predicted_sigma.tolist(),
                              "truth": {k: v.tolist() for k, v in self.truth.items()},
                              "estimates": {k: v.tolist() for k, v in self.estimates.items()}}
        return out

    @classmethod
    def from_dict(cls, data):
        """Rebuild from ``to_dict(per_run=True)`` output (the history is not restored).

        Parameters
        ----------
        data : dict
            Output of :meth:`to_dict` with ``per_run=True`` (or its JSON, loaded).

        Returns
        -------
        SimulationResult
            Errors, NEES, predicted sigma, truth and estimates of every run, with the
            problem name, schedule, options, assumptions, ``converged``, ``first_stage``
            (back in radians), ``linear_prediction`` and ``world``; ``history``,
            ``covariance`` and ``states`` (not written by :meth:`to_dict`) keep their
            defaults.

        Raises
        ------
        SpecError
            ``data`` has no ``per_run`` section.
        """
        if "per_run" not in data:
            raise SpecError("per_run", "needs a result written with to_dict(per_run=True)")
        pr = data["per_run"]
        nees = dict(data["nees"])
        nees["per_run"] = np.array(pr["nees"])
        nees["attitude"] = dict(nees["attitude"], per_run=np.array(pr["nees_attitude"]))
        per_group = pr.get("nees_groups", {})
        nees["groups"] = {g: dict(v, per_run=np.array(per_group[g])) if g in per_group else dict(v)
                          for g, v in nees.get("groups", {}).items()}
        return cls(runs=int(data["runs"]), seed=int(data["seed"]), errors=np.array(pr["errors_rad"]),
                   predicted_sigma=np.array(pr["predicted_sigma_rad"]), nees=nees,
                   wall_s=float(data["wall_s"]),
                   truth={k: np.array(v) for k, v in pr["truth"].items()},
                   estimates={k: np.array(v) for k, v in pr["estimates"].items()},
                   problem=data.get("problem", ""), schedule=data.get("schedule", {}),
                   options=data.get("options", {}), assumptions=tuple(data.get("assumptions", ASSUMPTIONS)),
                   converged=bool(data.get("converged", True)),
                   first_stage={(k[:-4] + "_rad" if k.endswith("_deg") else k):
                                (v * units.DEG if k.endswith("_deg") and v is not None else v)
                                for k, v in data.get("first_stage", {}).items()},
                   linear_prediction=(None if data.get("linear_prediction_arcsec") is None else
                                      np.array([data["linear_prediction_arcsec"][a] for a in _ANGLES])
                                      * units.ARCSEC),
                   world=dict(data.get("world", {})))


# -- common data ------------------------------------------------------------------------

@dataclass
class _Context(engine.Setup):
    """The loop's :class:`schedopt.sim.engine.Setup` plus what the simulator adds: the
    seed, the simulated world and its ideal increments, and the truth to compare with."""

    seed: int = 0
    world: object = None          # the simulated world (spec.Truth)
    truth_problem: object = None  # the problem with the world's IMU, for drawing errors and noise
    ideal: truth.IdealIncrements = None
    jac: np.ndarray = None        # Euler-error Jacobian at the true attitude
    euler_true: np.ndarray = None
    sigma_v: float = 0.0          # 1-sigma of the measurement disturbance [m/s]

    @property
    def n_states(self):
        return self.c.n_states


def _measurement_sigma(problem, world, opts):
    if not opts["measurement_noise"] or world.measurement == "none":
        return 0.0
    return world.measurement_noise if world.measurement == "white" else problem.alignment.velocity_noise


def _context(problem, schedule, seed, opts):
    world = problem.world
    truth_problem = problem.replace(imu=problem.imu.replace(gyro=world.gyro, accel=world.accel), truth=None)
    ideal = truth.ideal_increments(problem, schedule)
    st = engine.setup(problem, schedule, ideal.timeline, opts, ideal.mat_bs_fine)
    mat_nb = problem.attitude.mat_nb
    return _Context(**{f.name: getattr(st, f.name) for f in fields(engine.Setup)}, seed=seed, world=world,
                    truth_problem=truth_problem, ideal=ideal, jac=em.euler_error_jacobian(mat_nb),
                    euler_true=np.array(euler_from_mat(mat_nb)),
                    sigma_v=_measurement_sigma(problem, world, opts))


def _true_attitude(ctx, k):
    """True ``C_b^n`` at fine sample ``k`` (the base may sway)."""
    seq = getattr(ctx.ideal, "mat_nb_fine", None)
    return ctx.problem.attitude.mat_nb if seq is None else seq[k]


def _true_velocity(ctx, k):
    """True velocity in n at fine sample ``k`` [m/s], (3, 1) (the base may vibrate)."""
    seq = getattr(ctx.ideal, "velocity_fine", None)
    return np.zeros((3, 1)) if seq is None else np.asarray(seq[k], dtype=float)[:, None]


def _euler_of(ctx, c_nb, k):
    """Computed minus true Euler angles (R, 3) [rad] of body attitudes (R, 3, 3) at fine sample k."""
    e = np.stack(euler_from_mat(c_nb), -1) - np.array(euler_from_mat(_true_attitude(ctx, k)))
    e[:, 1] = _wrap(e[:, 1])
    e[:, 2] = _wrap(e[:, 2])
    return e


def _euler_errors(ctx, q, k):
    """Computed minus true Euler angles (R, 3) [rad] from ``q_ns`` (4, R) at fine sample k."""
    c_ns = np.moveaxis(strapdown.mat_from_quat_c(q), -1, 0)
    return _euler_of(ctx, c_ns @ ctx.ideal.mat_bs_fine[k].T, k)


def _attitude_sigma(ctx, p):
    return kalman_core.attitude_sigma(p, ctx.jac)


# -- one chunk of runs ------------------------------------------------------------------

def _sampled_start(ctx, errs):
    """``start`` of :func:`schedopt.sim.engine.run` for ``initial="sampled"``: the true
    attitude and velocity perturbed by errors drawn from the filter's ``P0``."""
    def start(sum_th, sum_dv):
        sd = np.sqrt(np.diag(em.initial_covariance(ctx.problem)))     # P0 is diagonal
        phi0 = sd[3:6, None] * errs.initial_phi
        c_ns = mat_from_rotvec(-phi0.T) @ ctx.ideal.mat_ns_fine[0]
        return c_ns, sd[0:3, None] * errs.initial_velocity + _true_velocity(ctx, 0)
    return start


def _group_nees(ctx, e, p):
    """``{group: (nees (R,), dof)}`` of the groups of :data:`NEES_GROUPS` with an estimated state."""
    d = np.diagonal(p, axis1=-2, axis2=-1)
    d = d if d.ndim == 1 else d.max(0)
    out = {}
    for name, members in NEES_GROUPS:
        idx = np.concatenate([np.arange(ctx.c.n_states)[ctx.slices[m]] for m in members if m in ctx.slices] or
                             [np.zeros(0, dtype=int)])
        if not len(idx) or not np.any(d[idx] > 0.0):
            continue                      # no state of the group is estimated (or the model has none)
        vals, dof = _nees(e[idx], p[..., idx[:, None], idx[None, :]])
        out[name] = vals, dof
    return out


def _nees(e, p):
    """:func:`kalman.nees` with values of their own: its result is a view into an
    (R, m^2) work array, which a kept history would otherwise keep alive."""
    vals, dof = kalman.nees(e, p)
    return vals.copy(), dof


def _draw(ctx, streams, enabled):
    """The runs' IMU constants from the world's 1-sigma (or its fixed biases); with
    ``fixed_errors`` every run has the constants of run 0 (one IMU, only the noise redrawn)."""
    errs = truth.draw_errors(ctx.truth_problem, [s[0] for s in streams], enabled)
    if ctx.opts["fixed_errors"]:
        one = truth.draw_errors(ctx.truth_problem, [truth.run_streams(ctx.seed, 0)[0] for _ in streams], enabled)
        for name in ("gyro_bias", "accel_bias", "gyro_scale", "accel_scale", "gyro_matrix", "accel_matrix"):
            setattr(errs, name, getattr(one, name))
    w = ctx.world
    on = 1.0 if enabled else 0.0
    if w.gyro_bias_value is not None:
        errs.gyro_bias = np.repeat(w.gyro_bias_value[:, None] * on, len(streams), axis=1)
    if w.accel_bias_value is not None:
        errs.accel_bias = np.repeat(w.accel_bias_value[:, None] * on, len(streams), axis=1)
    return errs


def _chunk_imu(ctx, first, last):
    """Streams, drawn constants, IMU source and feed of runs ``first:last``."""
    enabled = ctx.opts["imu_errors"]
    streams = [truth.run_streams(ctx.seed, i) for i in range(first, last)]
    errs = _draw(ctx, streams, enabled)
    src = truth.ImuSource(ctx.truth_problem, ctx.ideal, errs, [s[1] for s in streams], [s[2] for s in streams],
                          enabled)
    arrays = engine.compiled_module().ImuArrays(src, ctx.ideal) if ctx.opts["kernel"] == "compiled" else None
    return streams, errs, src, engine.ModelFeed(src, arrays)


def _run_chunk(ctx, first, last, record=False, tick=None):
    problem = ctx.problem
    runs = last - first
    streams, errs, src, feed = _chunk_imu(ctx, first, last)
    plan = ctx.plan
    meas = np.stack([s[3].standard_normal((plan.n_intervals, 3)) for s in streams], -1)
    meas = np.transpose(meas, (1, 0, 2)) * ctx.sigma_v                        # (3, J, R)
    sl = ctx.slices
    ext = "gyro_scale" in sl
    mis = "gyro_misalignment" in sl
    true_mg = errs.gyro_matrix[engine.OFF_ROW, engine.OFF_COL]        # (6, R)
    true_ma = errs.accel_matrix[engine.OFF_ROW, engine.OFF_COL]
    hist_err, hist_nees, hist_att, hist_sig = [], [], [], []

    def on_stage(nav, gj, j):
        from .. import headingfree
        x = nav.x
        mat_hat = headingfree.attitude(problem, x[0:3].T, x[3:6].T)
        att = ctx.stage.attitude_covariance(ctx.stage.covariances[gj + 1])
        phi = small_angle_from_mat(_true_attitude(ctx, plan.bounds[j + 1]), mat_hat).T
        hist_err.append(_euler_of(ctx, mat_hat, plan.bounds[j + 1]))
        hist_att.append(_nees(phi, att)[0])
        hist_nees.append(np.full(runs, np.nan))
        hist_sig.append(np.sqrt(np.maximum(np.diagonal(ctx.jac @ att @ ctx.jac.T), 0.0)))

    def error_state(nav, k):
        est = nav.est
        phi = small_angle_from_mat(ctx.ideal.mat_ns_fine[k], nav.mat_ns()).T
        gm_true = src.markov_now
        if est.markov:
            parts = [nav.v - _true_velocity(ctx, k), phi, errs.gyro_bias - est.eps, errs.accel_bias - est.nab]
        else:
            parts = [nav.v - _true_velocity(ctx, k), phi, errs.gyro_bias + gm_true[:3] - est.eps,
                     errs.accel_bias + gm_true[3:] - est.nab]
        if ext:
            parts += [errs.gyro_scale - est.kg, errs.accel_scale - est.ka]
        if mis:
            parts += [true_mg - est.mg, true_ma - est.ma]
        if est.markov:
            parts += [gm_true[:3] - est.bg, gm_true[3:] - est.ba]
        return np.concatenate(parts)

    def on_interval(nav, j, k):
        e = error_state(nav, k)
        p = nav.filt.covariance(j)
        hist_err.append(_euler_errors(ctx, nav.q, k))
        hist_nees.append(_nees(e, p)[0])
        hist_att.append(_nees(e[3:6], p[..., 3:6, 3:6])[0])
        if not nav.filt.per_run:
            hist_sig.append(_attitude_sigma(ctx, p))

    start = _sampled_start(ctx, errs) if ctx.opts["initial"] == "sampled" else None
    nav = engine.run(ctx, feed, meas, start=start, on_stage=on_stage if record else None,
                     on_interval=on_interval if record else None, tick=tick)
    if nav.stage_only:
        return _stage_result(ctx, errs, nav.handover, nav.x, record, hist_err, hist_att, hist_nees, hist_sig,
                             true_mg, true_ma, src)
    filt = nav.filt
    j_last = plan.n_intervals - 1
    k_end = plan.bounds[-1]
    e = error_state(nav, k_end)
    p_end = filt.covariance(j_last)
    nees_all, _ = _nees(e, p_end)
    nees_att, _ = _nees(e[3:6], p_end[..., 3:6, 3:6])
    groups = _group_nees(ctx, e, p_end)
    out = {
        "errors": _euler_errors(ctx, nav.q, k_end),
        "nees": nees_all, "nees_attitude": nees_att,
        "nees_groups": {g: vals for g, (vals, _) in groups.items()},
        "nees_group_dof": {g: dof for g, (_, dof) in groups.items()},
        "truth": _truth_record(errs, true_mg, true_ma),
        "estimates": nav.est.to_dict(),
    }
    if filt.per_run:
        out["sigma_sq"] = _attitude_sigma(ctx, p_end) ** 2                      # (R, 3)
        out["p_end"] = p_end
        if record:
            out["hist_sigma_sq"] = np.stack([_attitude_sigma(ctx, filt.covariance(i)) ** 2
                                             for i in range(-1, plan.n_intervals)], 1)     # (R, K, 3)
    if record:
        out["hist_err"] = np.stack(hist_err, 1)
        out["hist_nees"] = np.stack(hist_nees, 1)
        out["hist_att"] = np.stack(hist_att, 1)
        if hist_sig:
            out["hist_sigma"] = np.stack(hist_sig)
    return out


def _truth_record(errs, true_mg, true_ma):
    return {"gyro_bias": errs.gyro_bias.T, "accel_bias": errs.accel_bias.T,
            "gyro_scale": errs.gyro_scale.T, "accel_scale": errs.accel_scale.T,
            "gyro_misalignment": true_mg.T, "accel_misalignment": true_ma.T}


def _stage_result(ctx, errs, hand, x, record, hist_err, hist_att, hist_nees, hist_sig, true_mg, true_ma, src):
    """Result of runs whose alignment never left the heading-free stage."""
    stage = ctx.stage
    k_end = ctx.plan.bounds[-1]
    mat_hat = hand["mat_nb"]
    p = stage.covariances[-1]
    att = stage.attitude_covariance(p)
    phi = small_angle_from_mat(_true_attitude(ctx, k_end), mat_hat).T
    gm = src.markov_now
    # Errors of the stage's sensor states, true minus estimated, in the stage's state order.
    parts, groups, rows = [], {}, 3
    markov = "bg" in hand

    def add(group, err):
        nonlocal rows
        parts.append(err)
        groups.setdefault(group, []).extend(range(rows, rows + len(err)))
        rows += len(err)

    add("drift", errs.gyro_bias - hand["eps"] + (0.0 if markov else gm[:3]))
    add("bias", errs.accel_bias - hand["nab"] + (0.0 if markov else gm[3:]))
    if "ka" in hand:
        add("extras", errs.accel_scale - hand["ka"])
    if markov:
        add("markov", gm[:3] - hand["bg"])
        add("markov", gm[3:] - hand["ba"])
    e = np.concatenate([phi] + parts)
    t = np.zeros((rows, x.shape[0]))
    t[0:3, 0:6] = -stage.jacobian
    t[3:, 6:] = np.eye(rows - 3)
    pe = t @ p @ t.T
    runs = x.shape[1]
    groups = {"attitude": list(range(3)), **groups}
    nees_g = {}
    for g, idx in groups.items():
        idx = np.array(idx)
        if np.any(np.diag(pe)[idx] > 0):
            nees_g[g] = _nees(e[idx], pe[np.ix_(idx, idx)])
    zeros3 = np.zeros((runs, 3))
    out = {"errors": _euler_of(ctx, mat_hat, k_end), "nees": _nees(e, pe)[0], "nees_attitude": _nees(phi, att)[0],
           "nees_groups": {g: v[0] for g, v in nees_g.items()},
           "nees_group_dof": {g: v[1] for g, v in nees_g.items()},
           "truth": _truth_record(errs, true_mg, true_ma),
           "estimates": {"gyro_bias": hand["eps"].T, "accel_bias": hand["nab"].T,
                         "gyro_scale": zeros3, "accel_scale": hand["ka"].T if "ka" in hand else zeros3,
                         "gyro_misalignment": np.zeros((runs, 6)), "accel_misalignment": np.zeros((runs, 6))},
           "stage_covariance": pe}
    if record:
        out["hist_err"] = np.stack(hist_err, 1)
        out["hist_nees"] = np.stack(hist_nees, 1)
        out["hist_att"] = np.stack(hist_att, 1)
        out["hist_sigma"] = np.stack(hist_sig)
    return out


def _worker(args):
    ctx, first, last, record = args
    return _run_chunk(ctx, first, last, record)


def _worker_init():
    # Ctrl-C reaches the whole process group: the parent alone handles it and ends the
    # workers. A forked worker inherits the parent's SIGTERM handler, which would turn
    # the parent's terminate() into an exception the pool reports instead of an exit.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _pool_context():
    """Start method of the worker processes.

    ``fork`` where it is safe (no other thread in this process): the workers then start
    at once with the imports and the compiled kernels of this process. Otherwise the
    fork server (or spawn), which costs a fresh import per worker.
    """
    import multiprocessing
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def _abort(pool):
    """End the workers now: their chunks are lost anyway, and waiting would take as long
    as the chunks (:func:`schedopt._interrupt.stop_pool`)."""
    _interrupt.stop_pool(pool)


def _run_pool(ctx, chunks, record, workers, make_bar):
    mp_context = _pool_context()
    if ctx.opts["kernel"] == "compiled" and mp_context.get_start_method() == "fork":
        engine.compiled_module()                     # an ImportError that says what to do
        _jit.prepare("simulator")                    # forked workers inherit the compiled kernel
    pool = ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=mp_context,
                               initializer=_worker_init)
    parts = [None] * len(chunks)
    bar = None
    try:
        # The first submission forks the workers; the progress bar (which may start a
        # thread) comes after.
        futures = {pool.submit(_worker, (ctx, a, b, record)): i for i, (a, b) in enumerate(chunks)}
        bar = make_bar()
        for fut in as_completed(futures):
            parts[futures[fut]] = fut.result()
            bar.update(1)
            _interrupt.check()
    except BaseException:
        _abort(pool)
        raise
    finally:
        if bar is not None:
            bar.close()
    pool.shutdown(wait=True)
    return parts


# -- public entry -----------------------------------------------------------------------

def _check_int(key, value, minimum):
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
        raise SpecError(key, f"must be an integer >= {minimum}")
    return int(value)


def _options(options):
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise SpecError(f"simulate.{unknown[0]}", f"unknown option; allowed: {', '.join(OPTIONS)}")
    opts = dict(_DEFAULTS, **options)
    for k in ("initial", "filter_model", "kernel"):
        if opts[k] not in OPTIONS[k]:
            raise SpecError(f"simulate.{k}", f"must be one of {list(OPTIONS[k])}")
    for k in ("imu_errors", "measurement_noise", "fixed_errors"):
        if not isinstance(opts[k], bool):
            raise SpecError(f"simulate.{k}", "must be True or False")
    for k in ("chunk_size", "segment"):
        opts[k] = _check_int(f"simulate.{k}", opts[k], 1)
    return opts


def simulate(problem, schedule, runs=100, seed=0, record=False, progress=None, workers=1, **options):
    """Monte Carlo simulation of the alignment with a schedule.

    Parameters
    ----------
    problem : Problem
        Site, IMU error model (1-sigma values to draw from), attitude, alignment timing
        and filter settings.
    schedule : Schedule
        Fine-alignment schedule (its ``total`` is the fine-alignment time).
    runs : int
        Number of runs.
    seed : int
        Seed; run ``i`` uses ``SeedSequence(seed, spawn_key=(i, ...))``.
    record : bool
        Keep time histories (errors, predicted sigma, NEES at every measurement).
    progress : bool or None
        Progress on stderr through :class:`schedopt._progress.Progress`: None
        (automatic: a bar on a terminal, a plain line every few seconds otherwise, nothing
        for short work), True (always), False (never).
    workers : int
        Worker processes (chunks of runs); the numbers do not depend on it.
    **options : dict
        ``initial``: ``"coarse"`` (analytic coarse alignment, default) or ``"sampled"``
        (start of the fine alignment with errors drawn from the filter's ``P0``, which
        makes the filter and the truth statistically matched);
        ``filter_model``: ``"nominal"`` (default, one covariance and gain for all runs)
        or ``"per_run"``; ``imu_errors`` (default True; False gives error-free IMU
        data); ``measurement_noise`` (default True); ``chunk_size`` (runs per chunk,
        default 1000); ``segment`` (samples per mechanisation segment, default 100);
        ``kernel``: ``"compiled"`` (default, the numba kernels of
        :mod:`schedopt.sim._compiled`) or ``"numpy"`` (the NumPy reference; the same
        numbers to rounding, several times slower); ``fixed_errors`` (default False; True:
        one IMU, the constant errors of run 0 in every run and only the noise redrawn, as
        in a laboratory that repeats the alignment with one unit).

        The simulated world is ``problem.world`` (the ``[truth]`` section, or the filter's
        own model): its IMU errors, fixed biases and measurement disturbance. With
        ``initial="coarse"`` the fine alignment starts as ``filter.first_stage`` says
        (:func:`schedopt.validity.needs_heading_free`): analytic coarse alignment, or the
        heading-free stage of :mod:`schedopt.headingfree`.

    Returns
    -------
    SimulationResult
        Final errors, filter predictions and NEES of every run, with the truth, the
        estimates and (with ``record``) the time histories.

    Raises
    ------
    SpecError
        Unknown option or bad value.
    schedopt._interrupt.Interrupted
        On SIGINT/SIGTERM inside :func:`schedopt._interrupt.handling` (a plain
        KeyboardInterrupt otherwise); worker processes are ended at once.

    Notes
    -----
    The first simulation in a fresh environment compiles the kernels (see
    :data:`schedopt.sim._compiled.COMPILE_NOTE`); :func:`estimate` predicts the cost.
    """
    t_start = time.perf_counter()
    runs = _check_int("simulate.runs", runs, 1)
    seed = _check_int("simulate.seed", seed, 0)
    workers = _check_int("simulate.workers", workers, 1)
    opts = _options(options)
    ctx = _context(problem, schedule, seed, opts)
    size = min(opts["chunk_size"], max(1, math.ceil(runs / workers)))
    chunks = [(a, min(runs, a + size)) for a in range(0, runs, size)]

    if workers > 1 and len(chunks) > 1:
        parts = _run_pool(ctx, chunks, record, workers,
                          lambda: Progress(len(chunks), "simulate", enabled=progress, unit="chunk"))
    else:
        with Progress(len(chunks) * ctx.plan.n_intervals, "simulate", enabled=progress, unit="interval") as bar:
            parts = [_run_chunk(ctx, a, b, record, bar.update) for a, b in chunks]
    return _assemble(ctx, parts, runs, seed, record, time.perf_counter() - t_start)


#: Constants of the cost model of :func:`estimate`, measured with
#: ``benchmarks/bench_simulate.py --calibrate``: median CPU times of the pieces (kernel
#: calls of 500 runs, whole chunks of 1 and 401 runs) on the paper's 5-minute alignment,
#: on a 2-core Xeon VM (load average about 3: other jobs shared the cores), and
#: tracemalloc peaks of the same pieces.
_COST = {
    # Time [s].
    "call_s": 0.01,                      # options, result assembly and statistics of a call
    "setup_s_per_sample": 2.7e-6,        # ideal increments + shared filter, per IMU sample
    "coarse_s_per_sample_run": 6e-9,     # compiled IMU error model and sums, per sample and run
    "fine_s_per_sample_run": 3.4e-8,     # compiled IMU model, compensation and mechanisation
    "normal_s": 3.6e-9,                  # one standard normal drawn in the kernel
    "chunk_s_per_interval": 6e-5,        # Python work of a chunk per filter interval
    "run_s_per_interval": 5e-7,          # feedback arithmetic per run and interval
    "run_s": 9e-5,                       # streams, constants and measurement noise of a run
    "record_s_per_run_interval": 2.5e-6,
    "numpy_s_per_sample_run": 3.1e-7,    # the NumPy reference path instead of the kernel
    "per_run_s_per_piece": 5e-6,         # per-run filter: the shared sub-step tables of one piece ...
    "per_run_s_per_piece_run": 2e-6,     # ... and one run's coupling block and covariance over it
    "pool_s": 0.3,                       # starting the worker pool and shipping the common data
    # Memory [bytes].
    "context_bytes_per_piece": 1100.0,   # peak of the exact ideal increments, per quadrature piece
    "bytes_per_sample": 48.0,            # kept ideal increments
    "bytes_per_run": 8.2e3,              # streams, drawn constants, state and results of a run
    "bytes_per_run_interval": 48.0,      # measurement noise
    "record_bytes_per_run_interval": 62.0,
    "numpy_bytes_per_run": 2.06e5,       # noise blocks and segment temporaries of the NumPy path
}


def estimate(problem, schedule, runs, workers=1, record=False, **options):
    """Predicted wall time and peak memory of :func:`simulate` with the same arguments.

    A model of the measured costs (:data:`_COST`): the common data (ideal increments,
    shared filter) in proportion to the samples, the kernel per sample and run (plus
    each normal drawn: six per sample with white noise, six more with Gauss-Markov
    biases), the Python work per filter interval of each chunk and per run, and with
    workers the pool start-up and the chunks spread over ``min(workers, chunks,
    CPUs)`` processes. Compilation in a fresh environment (once, see
    :data:`schedopt.sim._compiled.COMPILE_NOTE`) is not included.

    Parameters
    ----------
    problem : Problem
        As for :func:`simulate`.
    schedule : Schedule
        As for :func:`simulate`.
    runs : int
        Number of runs [-].
    workers : int
        Worker processes [-].
    record : bool
        Time histories kept.
    **options : dict
        As for :func:`simulate`.

    Returns
    -------
    dict
        ``seconds`` (float) [s] and ``bytes`` (int) [B]: the memory allocated at the
        peak, over all processes (the parent's common data and results, and every
        busy worker's copy of the common data and its chunk).
    """
    import os

    c = _COST
    runs = _check_int("simulate.runs", runs, 1)
    workers = _check_int("simulate.workers", workers, 1)
    opts = _options(options)
    tl = truth.timeline(problem, schedule)
    plan = kalman.measurement_plan(tl.n_fine, tl.sample_rate, problem.alignment.measurement_rate)
    j = plan.n_intervals
    n_states = em.constants(problem).n_states
    g, a = problem.imu.gyro, problem.imu.accel
    on = opts["imu_errors"]
    normals = 6 * (on and (g.noise > 0 or a.noise > 0)) \
        + 6 * (on and bool(np.any(g.bias_instability > 0) or np.any(a.bias_instability > 0)))
    size = min(opts["chunk_size"], max(1, math.ceil(runs / workers)))
    chunks = math.ceil(runs / size)
    parallel = min(workers, chunks, os.cpu_count() or 1) if workers > 1 and chunks > 1 else 1
    scale = (n_states / 12.0) ** 3

    if opts["kernel"] == "compiled":
        per_run = tl.n_coarse * (c["coarse_s_per_sample_run"] + normals * c["normal_s"]) \
            + tl.n_fine * (c["fine_s_per_sample_run"] + normals * c["normal_s"])
    else:
        per_run = tl.n_total * c["numpy_s_per_sample_run"]
    per_run += c["run_s"] + j * (c["run_s_per_interval"] + record * c["record_s_per_run_interval"])
    rotation_samples = schedule.rotation_time * tl.sample_rate
    chunk_s = j * c["chunk_s_per_interval"]
    if opts["filter_model"] == "per_run":
        per_run += (j + rotation_samples) * c["per_run_s_per_piece_run"] * scale
        chunk_s += (j + rotation_samples) * c["per_run_s_per_piece"] * scale
    # Chunks go to the workers as they free up: the busiest one runs ceil(chunks / parallel).
    work = math.ceil(chunks / parallel) * (chunk_s + size * per_run) if parallel > 1 \
        else chunks * chunk_s + runs * per_run
    seconds = c["call_s"] + tl.n_total * c["setup_s_per_sample"] + work + (c["pool_s"] if parallel > 1 else 0.0)

    n_sub = max(1, math.ceil(problem.mechanism.max_rate / tl.sample_rate / truth._MAX_PIECE_ANGLE))
    context_peak = c["context_bytes_per_piece"] * (tl.n_fine + 4 * len(schedule.transitions)) * n_sub
    common = c["bytes_per_sample"] * tl.n_total + 3 * 8.0 * (j + 1) * n_states ** 2
    chunk_run = c["bytes_per_run"] + j * (c["bytes_per_run_interval"] + record * c["record_bytes_per_run_interval"])
    if opts["kernel"] == "numpy":
        chunk_run += c["numpy_bytes_per_run"]
    if opts["filter_model"] == "per_run":
        # Covariance history, plus the discretised pieces of the longest interval.
        longest = min(max(plan.bounds[1:] - plan.bounds[:-1]), rotation_samples + 1)
        chunk_run += 8.0 * n_states ** 2 * ((j + 1) * (1 + record) + 4 * longest)
    results = runs * (c["bytes_per_run"] / 4 + record * j * c["record_bytes_per_run_interval"])
    if parallel > 1:
        total = max(context_peak, common + results) + parallel * (common + size * chunk_run)
    else:
        total = max(context_peak, common + size * chunk_run + results)
    return {"seconds": float(seconds), "bytes": int(total)}


def _cat(parts, key):
    return np.concatenate([p[key] for p in parts])


def _nees_summary(values, dof, runs):
    lo, hi = kalman.nees_bounds(dof, runs)
    m = float(np.mean(values))
    return {"mean": m, "lower": lo, "upper": hi, "dof": int(dof), "consistent": bool(lo <= m <= hi),
            "per_run": values}


def _assemble(ctx, parts, runs, seed, record, wall):
    from .. import covariance
    errors = _cat(parts, "errors")
    j_last = ctx.plan.n_intervals - 1
    stage_only = ctx.stage is not None and ctx.handover is None
    if stage_only:
        p_end = parts[0]["stage_covariance"]
        att = p_end[0:3, 0:3]
        sigma = np.sqrt(np.maximum(np.diagonal(ctx.jac @ att @ ctx.jac.T), 0.0)) if ctx.stage.predictable \
            else np.full(3, np.nan)
        dof_all = kalman.nees(np.zeros((len(p_end), 1)), p_end)[1]
        dof_att = 3
    elif ctx.filt is not None:
        p_end = ctx.filt.covariance(j_last)
        sigma = _attitude_sigma(ctx, p_end)
        dof_all = kalman.nees(np.zeros((len(p_end), 1)), p_end)[1]
        dof_att = kalman.nees(np.zeros((3, 1)), p_end[3:6, 3:6])[1]
    else:
        sigma = np.sqrt(np.mean(_cat(parts, "sigma_sq"), axis=0))
        p_end = np.mean(_cat(parts, "p_end"), axis=0)
        p0 = em.initial_covariance(ctx.problem)
        dof_all = kalman.nees(np.zeros((len(p0), 1)), p0)[1]
        dof_att = 3
    nees = _nees_summary(_cat(parts, "nees"), dof_all, runs)
    nees["attitude"] = _nees_summary(_cat(parts, "nees_attitude"), dof_att, runs)
    nees["groups"] = {g: _nees_summary(np.concatenate([p["nees_groups"][g] for p in parts]),
                                       parts[0]["nees_group_dof"][g], runs)
                      for g in parts[0]["nees_groups"]}
    history = None
    if record:
        he = _cat(parts, "hist_err")
        if "hist_sigma" in parts[0]:
            hs = parts[0]["hist_sigma"]
        else:
            hs = np.sqrt(np.mean(_cat(parts, "hist_sigma_sq"), axis=0))
        times = ctx.plan.times.astype(float)
        history = {"times": times[len(times) - he.shape[1]:], "error_mean": he.mean(0),
                   "error_std": he.std(0, ddof=1) if runs > 1 else np.zeros(he.shape[1:]),
                   "predicted_sigma": hs, "errors": he}
        nees["per_time"] = _cat(parts, "hist_nees").reshape(runs, -1).mean(0)
        nees["attitude_per_time"] = _cat(parts, "hist_att").reshape(runs, -1).mean(0)
    opts = dict(ctx.opts)
    assumptions = list(ASSUMPTIONS)
    if opts["filter_model"] == "per_run":
        assumptions[3] = "filter model on each run's navigated C_s^n; one covariance and gain per run"
    w = ctx.world
    if w.measurement == "none":
        assumptions[2] = "zero-velocity measurement = computed velocity (a quiet base: no added disturbance)"
    elif w.measurement == "white":
        assumptions[2] = (f"zero-velocity measurement = computed velocity + white noise of "
                          f"{w.measurement_noise:g} m/s per update (the filter assumes "
                          f"{ctx.problem.alignment.velocity_noise:g} m/s)")
    if opts["fixed_errors"]:
        assumptions.append("one IMU: the constant errors of run 0 in every run, only the noise redrawn")
    first = {"mode": opts["initial"]}
    if ctx.stage is not None:
        first["mode"] = "heading_free"
        hand = ctx.handover
        first["handover_s"] = None if hand is None else float(ctx.plan.times[hand + 1])
        gj = len(ctx.stage.heading_sigma) - 1 if hand is None else hand + ctx.n_coarse_intervals + 1
        first["stage_heading_sigma_rad"] = float(ctx.stage.heading_sigma[gj])
        assumptions[3] = ("heading-free first stage (body-frame Earth rate and gravity, any heading) until its "
                          "heading 1-sigma is below the small-angle limit, then " + assumptions[3])
    linear = covariance.predict(ctx.problem, ctx.schedule, final_only=True).attitude_sigma[-1]
    from .. import validity
    checks = validity.check(ctx.problem)
    world = {"differs": bool(ctx.problem.world_differs),
             "differences": validity.world_differences(ctx.problem),
             "unmodelled": [x["message"] for x in checks if x["code"] == "unmodelled_truth"]}
    return SimulationResult(
        runs=runs, seed=seed, errors=errors, predicted_sigma=sigma, nees=nees, wall_s=wall,
        history=history,
        truth={k: np.concatenate([p["truth"][k] for p in parts]) for k in parts[0]["truth"]},
        estimates={k: np.concatenate([p["estimates"][k] for p in parts]) for k in parts[0]["estimates"]},
        covariance=p_end, states=ctx.c.states if not stage_only else (),
        problem=ctx.problem.name, schedule=ctx.schedule.to_dict(), options=opts,
        assumptions=tuple(assumptions), converged=not stage_only or ctx.stage.predictable, first_stage=first,
        linear_prediction=linear,
        world=world)
