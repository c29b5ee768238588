"""The alignment filter loop: one code for simulated and for recorded IMU data.

An alignment consumes a stream of IMU increments (a *feed*) in three steps:

1. the coarse period at position 1: the analytic coarse alignment from the summed
   increments (:func:`schedopt.sim.coarse.align`), or the heading-free first stage of
   :mod:`schedopt.headingfree` on interval means, up to its handover;
2. the fine alignment: between two filter updates the increments are compensated with
   the filter's sensor estimates and navigated (:mod:`schedopt.sim.strapdown`); at an
   update the zero-velocity measurement ``z = v (+ disturbance)`` is applied with the
   gain of the nominal (or per-run) filter of :mod:`schedopt.sim.kalman`, and the
   correction is fed back to the attitude, the velocity and the sensor estimates;
3. the end state: ``q_ns``, velocity, sensor estimates, the filter.

:class:`ModelFeed` draws the increments from the simulator's IMU model
(:mod:`schedopt.sim.truth`, compiled or NumPy), :class:`GivenFeed` reads them from
arrays (a recording). Both run through the same arithmetic, so aligning a recorded
simulation reproduces the simulator's estimate to rounding. What the caller observes
(errors against a truth, time histories) it does in the hooks of :func:`run`.

Sample indices ``k`` of the fine alignment count from its start; ``mat_bs_fine[k]`` is
the IMU orientation ``C_s^b`` at fine sample ``k`` (the turntable's readout or plan).
"""

from dataclasses import dataclass

import numpy as np

from .. import _interrupt
from .. import errormodel as em
from ..rotation import quat_from_mat
from . import coarse, kalman, strapdown, truth


def compiled_module():
    """:mod:`schedopt.sim._compiled`, or an ImportError that says what to do.

    Returns
    -------
    module
        The compiled (numba) kernel module.

    Raises
    ------
    ImportError
        numba is missing or does not work with the installed NumPy.
    """
    try:
        from . import _compiled
    except ImportError as e:                 # numba missing or built for another NumPy
        raise ImportError(f"kernel='compiled' needs numba ({e}); install it (pip install numba) "
                          "or pass kernel='numpy' for the slower NumPy reference") from e
    return _compiled


OFF_ROW, OFF_COL = (list(v) for v in zip(*em.MISALIGNMENT_PAIRS))


def sensor_inverse(scale, mis):
    """``(I + dK + dM)^-1`` (R, 3, 3) from scale factors (3, R) and misalignments (6, R).

    Parameters
    ----------
    scale : ndarray (3, R)
        Scale-factor errors [-], the diagonal of ``dK``.
    mis : ndarray (6, R)
        Misalignments [rad], the off-diagonal elements of ``dM`` in the order of
        :data:`schedopt.errormodel.MISALIGNMENT_PAIRS`.

    Returns
    -------
    ndarray (R, 3, 3)
        Inverse sensor matrix of every run [-].
    """
    m = np.zeros((scale.shape[1], 3, 3))
    m[:, [0, 1, 2], [0, 1, 2]] = 1.0 + scale.T
    m[:, OFF_ROW, OFF_COL] = mis.T
    return np.linalg.inv(m)


@dataclass
class Setup:
    """What the loop needs to know of an alignment (see :func:`setup`).

    Parameters
    ----------
    problem : Problem
        Site, IMU model and filter settings; ``problem.attitude`` is the filter's nominal
        attitude.
    schedule : Schedule
        The fine-alignment schedule.
    opts : dict
        ``initial`` (``"coarse"`` or ``"sampled"``), ``filter_model``, ``segment``, ``kernel``.
    timeline : schedopt.sim.truth.Timeline
        Sample rate and the samples of the coarse period and of the fine alignment.
    plan : schedopt.sim.kalman.MeasurementPlan
        Filter intervals on the fine-alignment samples.
    c : ModelConstants
        The filter's model.
    slices : dict
        State groups of the filter (:func:`schedopt.errormodel.state_slices`).
    mat_bs_fine : indexable
        ``C_s^b`` (3, 3) at fine sample ``k``.
    filt : NominalFilter or None
        The linear filter (from the handover on); None: built by ``filter_for`` or, for
        ``filter_model="per_run"``, per run.
    filter_for : callable or None
        ``filter_for(mat_nb_hat (R, 3, 3), start)`` builds the nominal filter about an
        estimated attitude when the filter starts (recorded data: the nominal attitude is
        the coarse or heading-free estimate).
    stage : schedopt.headingfree.Stage or None
        The heading-free first stage (:func:`schedopt.headingfree.build`); None: the
        analytic coarse alignment (or a given start) instead.
    stage_bounds : ndarray (G + 1,) of int or None
        Sample bounds of the stage's intervals from the coarse start [samples].
    n_coarse_intervals : int
        Number of the stage's intervals in the coarse period.
    handover : int or None
        The fine interval after which the linear filter runs (None: never; -1: from the
        start of the fine alignment, always so without a stage).
    """

    problem: object
    schedule: object
    opts: dict
    timeline: object
    plan: object
    c: object
    slices: dict
    mat_bs_fine: object
    filt: object = None
    filter_for: object = None
    stage: object = None
    stage_bounds: np.ndarray = None
    n_coarse_intervals: int = 0
    handover: int | None = -1


def setup(problem, schedule, timeline, opts, mat_bs_fine, nominal=True):
    """The filter side of an alignment: measurement plan, first stage and nominal filter.

    Parameters
    ----------
    problem : Problem
        Site, IMU model, alignment timing and filter settings; ``problem.attitude`` is the
        filter's nominal attitude.
    schedule : Schedule
        The fine-alignment schedule.
    timeline : schedopt.sim.truth.Timeline
        Sample rate and the samples of the coarse period and of the fine alignment.
    opts : dict
        As in :class:`Setup`.
    mat_bs_fine : indexable
        ``C_s^b`` at fine sample ``k``.
    nominal : bool
        Build the nominal filter about ``problem.attitude`` now (the simulator, where it
        is the truth); False leaves it to :attr:`Setup.filter_for`.

    Returns
    -------
    Setup
        ``filt`` is set when ``nominal`` is True and the nominal filter runs
        (``filter_model="nominal"``; with a heading-free stage, only if it hands over);
        ``filter_for`` is left None for the caller to set.

    Raises
    ------
    SpecError
        The heading-free stage is needed and ``filter_model`` is not ``"nominal"``.
    """
    from .. import headingfree, validity
    from ..spec import SpecError
    tl = timeline
    plan = kalman.measurement_plan(tl.n_fine, tl.sample_rate, problem.alignment.measurement_rate)
    c = em.constants(problem)
    st = Setup(problem, schedule, opts, tl, plan, c, em.state_slices(c), mat_bs_fine)
    heading_free = opts["initial"] == "coarse" and validity.needs_heading_free(problem)
    if heading_free:
        if opts["filter_model"] != "nominal":
            raise SpecError("simulate.filter_model", "the heading-free first stage runs with the nominal filter only")
        coarse_plan = kalman.measurement_plan(tl.n_coarse, tl.sample_rate, problem.alignment.measurement_rate)
        bounds = np.concatenate([coarse_plan.bounds, tl.n_coarse + plan.bounds[1:]])
        st.stage = headingfree.build(problem, schedule, bounds, tl.sample_rate, tl.n_coarse)
        st.stage_bounds = bounds
        st.n_coarse_intervals = coarse_plan.n_intervals
        st.handover = None if st.stage.handover is None else st.stage.handover - st.n_coarse_intervals
        if st.handover is not None and nominal:
            st.filt = kalman.NominalFilter(problem, schedule, plan, p0=st.stage.linear_prior(problem, c),
                                           start=st.handover)
    elif opts["filter_model"] == "nominal" and nominal:
        st.filt = kalman.NominalFilter(problem, schedule, plan)
    return st


# -- feeds --------------------------------------------------------------------------------

class Correction:
    """The filter's sensor estimates that compensate the raw increments of one interval.

    The output model is ``(I + dK + dM) x + b dt``: the bias is removed, then the
    estimated sensor matrix undone (exactly with misalignments, by division with scale
    factors only).

    Parameters
    ----------
    est : Estimates
        The filter's accumulated sensor estimates at the interval start.
    ext : bool
        The model has scale-factor states.
    mis : bool
        The model has misalignment states.
    """

    def __init__(self, est, ext, mis):
        self.eps, self.nab = est.gyro_bias(), est.accel_bias()
        self.kg = est.kg if ext else None
        self.ka = est.ka if ext else None
        self.gyro_inv = sensor_inverse(est.kg, est.mg) if mis else None
        self.accel_inv = sensor_inverse(est.ka, est.ma) if mis else None

    def compiled(self):
        """The :class:`schedopt.sim._compiled.Compensation` of the estimates.

        Returns
        -------
        schedopt.sim._compiled.Compensation
            The same compensation for the compiled kernels.
        """
        _compiled = compiled_module()
        if self.gyro_inv is not None:
            return _compiled.Compensation(self.eps, self.nab, gyro_inverse=self.gyro_inv, accel_inverse=self.accel_inv)
        if self.kg is not None:
            return _compiled.Compensation(self.eps, self.nab, self.kg, self.ka)
        return _compiled.Compensation(self.eps, self.nab)

    def apply(self, th, dv, dt):
        """Compensated increments (3, n, R) of raw ones (NumPy reference).

        Parameters
        ----------
        th, dv : ndarray (3, n, R)
            Raw angle [rad] and velocity [m/s] increments.
        dt : float
            Sample interval [s].

        Returns
        -------
        thc, dvc : ndarray (3, n, R)
            Compensated angle [rad] and velocity [m/s] increments.
        """
        thc = th - self.eps[:, None, :] * dt
        dvc = dv - self.nab[:, None, :] * dt
        if self.gyro_inv is not None:
            thc = np.einsum("rij,jnr->inr", self.gyro_inv, thc)
            dvc = np.einsum("rij,jnr->inr", self.accel_inv, dvc)
        elif self.kg is not None:
            thc = thc / (1.0 + self.kg[:, None, :])
            dvc = dvc / (1.0 + self.ka[:, None, :])
        return thc, dvc


def _navigate_numpy(take, n, corr, nav, st):
    """NumPy reference of one interval: raw increments from ``take(m)`` (3, m, R)."""
    dt = st.timeline.dt
    rate_n, grav_n = st.problem.site.rate_n, st.problem.site.gravity_n
    seg = st.opts["segment"]
    done = 0
    while done < n:
        m = min(seg, n - done)
        th, dv = take(m)
        thc, dvc = corr.apply(th, dv, dt)
        frame = strapdown.segment_frame(m, dt, rate_n, grav_n)
        nav.q, nav.v = strapdown.navigate(nav.q, nav.v, thc, dvc, nav.prev_th, nav.prev_dv, frame)
        nav.prev_th, nav.prev_dv = thc[:, -1].copy(), dvc[:, -1].copy()
        done += m


def _frames(n, st):
    return strapdown.interval_frames(n, st.opts["segment"], st.timeline.dt, st.problem.site.rate_n,
                                     st.problem.site.gravity_n)


class ModelFeed:
    """The simulator's IMU output of a chunk of runs.

    Parameters
    ----------
    src : schedopt.sim.truth.ImuSource
        The IMU model of the chunk of ``R`` runs, at the start of the coarse period.
    arrays : schedopt.sim._compiled.ImuArrays or None
        Compiled kernels over ``src`` (None: the NumPy reference, ``src.next``).
    """

    def __init__(self, src, arrays=None):
        self.src, self.arrays = src, arrays
        self.runs = src.runs

    def sums(self, n):
        """Sums (3, R) of the next ``n`` samples, and the last sample (3, R) [rad], [m/s].

        Parameters
        ----------
        n : int
            Samples [-], at least one.

        Returns
        -------
        sum_dtheta, sum_dvel, last_dtheta, last_dvel : ndarray (3, R)
            Summed and last angle [rad] and velocity [m/s] increments, raw (uncompensated).
        """
        if self.arrays is not None:
            return compiled_module().imu_sums(self.arrays, n, _interrupt.check)
        s_th, s_dv = np.zeros((3, self.runs)), np.zeros((3, self.runs))
        done = 0
        while done < n:
            m = min(truth.NOISE_BLOCK, n - done)
            th, dv = self.src.next(m)
            s_th = s_th + np.cumsum(th, axis=1)[:, -1]
            s_dv = s_dv + np.cumsum(dv, axis=1)[:, -1]
            done += m
            _interrupt.check()
        return s_th, s_dv, th[:, -1].copy(), dv[:, -1].copy()

    def navigate(self, n, corr, nav, st):
        """Compensate and navigate the next ``n`` samples; ``nav`` is advanced.

        Parameters
        ----------
        n : int
            Samples [-].
        corr : Correction
            Sensor estimates that compensate the raw increments.
        nav : Nav
            Alignment state; ``q``, ``v``, ``prev_th`` and ``prev_dv`` are advanced.
        st : Setup
            Sample interval, site and ``opts["segment"]``.
        """
        if self.arrays is not None:
            # q, v and the last increments are advanced in place.
            compiled_module().navigate_imu(self.arrays, _frames(n, st), corr.compiled(), nav.q, nav.v,
                                           nav.prev_th, nav.prev_dv, _interrupt.check)
        else:
            _navigate_numpy(self.src.next, n, corr, nav, st)


class GivenFeed:
    """Recorded increments of one run.

    Parameters
    ----------
    dtheta, dvel : ndarray, shape (N, 3)
        Angle [rad] and velocity [m/s] increments of consecutive samples (a recording's
        arrays; read, never changed).
    dt : float
        Sample interval [s] (the compensation removes ``bias * dt``).
    kernel : str
        ``"compiled"`` or ``"numpy"``.
    """

    runs = 1

    def __init__(self, dtheta, dvel, dt, kernel="compiled"):
        self.dtheta, self.dvel = dtheta, dvel
        self.dt = float(dt)
        self.kernel = kernel
        self.pos = 0

    def _take(self, n):
        a, b = self.pos, self.pos + n
        if b > self.dtheta.shape[0]:
            raise ValueError("the alignment ran past the end of the recorded samples")
        self.pos = b
        return (np.ascontiguousarray(self.dtheta[a:b].T)[:, :, None],
                np.ascontiguousarray(self.dvel[a:b].T)[:, :, None])

    def sums(self, n):
        """Sums (3, 1) of the next ``n`` samples in sample order, and the last sample (3, 1).

        Parameters
        ----------
        n : int
            Samples [-], at least one; the recording must hold that many more.

        Returns
        -------
        sum_dtheta, sum_dvel, last_dtheta, last_dvel : ndarray (3, 1)
            Summed and last angle [rad] and velocity [m/s] increments, raw (uncompensated).
        """
        s_th, s_dv = np.zeros((3, 1)), np.zeros((3, 1))
        last = np.zeros((3, 1)), np.zeros((3, 1))
        done = 0
        while done < n:
            m = min(truth.NOISE_BLOCK * 64, n - done)
            th, dv = self._take(m)
            if self.kernel == "compiled":
                compiled_module().given_sums(th, dv, s_th, s_dv, *last)
            else:
                s_th = s_th + np.cumsum(th, axis=1)[:, -1]
                s_dv = s_dv + np.cumsum(dv, axis=1)[:, -1]
                last = th[:, -1].copy(), dv[:, -1].copy()
            done += m
            _interrupt.check()
        return s_th, s_dv, last[0], last[1]

    def navigate(self, n, corr, nav, st):
        """Compensate and navigate the next ``n`` samples; ``nav`` is advanced.

        Parameters
        ----------
        n : int
            Samples [-].
        corr : Correction
            Sensor estimates that compensate the raw increments.
        nav : Nav
            Alignment state; ``q``, ``v``, ``prev_th`` and ``prev_dv`` are advanced.
        st : Setup
            Sample interval, site and ``opts["segment"]``.
        """
        if self.kernel == "compiled":
            th, dv = self._take(n)
            compiled_module().navigate_given(th, dv, self.dt, _frames(n, st), corr.compiled(), nav.q, nav.v,
                                             nav.prev_th, nav.prev_dv)
        else:
            _navigate_numpy(self._take, n, corr, nav, st)


# -- the loop -----------------------------------------------------------------------------

class Estimates:
    """The filter's accumulated sensor estimates of ``R`` runs (closed loop).

    Parameters
    ----------
    c : ModelConstants
        The filter's model (whether it has Gauss-Markov states, their time constants).
    slices : dict
        State groups of the filter (:func:`schedopt.errormodel.state_slices`).
    runs : int
        Number of runs ``R``.

    Attributes
    ----------
    eps, nab : ndarray (3, R)
        Constant drift [rad/s] and bias [m/s^2] in ``s``.
    kg, ka : ndarray (3, R)
        Gyro and accelerometer scale factors [-] (zero without those states).
    mg, ma : ndarray (6, R)
        Gyro and accelerometer misalignments [rad] (zero without those states).
    bg, ba : ndarray (3, R)
        Gauss-Markov drift [rad/s] and bias [m/s^2] (zero without those states).
    """

    def __init__(self, c, slices, runs):
        self.s = slices
        self.eps = np.zeros((3, runs))
        self.nab = np.zeros((3, runs))
        self.kg = np.zeros((3, runs))
        self.ka = np.zeros((3, runs))
        self.mg = np.zeros((6, runs))
        self.ma = np.zeros((6, runs))
        self.bg = np.zeros((3, runs))
        self.ba = np.zeros((3, runs))
        self.markov = c.markov
        if c.markov:
            self.tau = c.markov_tau

    def gyro_bias(self):
        """Drift estimate that compensates the gyros [rad/s] (constant plus Gauss-Markov).

        Returns
        -------
        ndarray (3, R)
            ``eps + bg`` (``eps`` without Gauss-Markov states) [rad/s].
        """
        return self.eps + self.bg if self.markov else self.eps

    def accel_bias(self):
        """Bias estimate that compensates the accelerometers [m/s^2].

        Returns
        -------
        ndarray (3, R)
            ``nab + ba`` (``nab`` without Gauss-Markov states) [m/s^2].
        """
        return self.nab + self.ba if self.markov else self.nab

    def propagate(self, h):
        """The Gauss-Markov estimates decay over ``h`` seconds (the state prediction of the filter).

        Parameters
        ----------
        h : float
            Time step [s].
        """
        if self.markov:
            f = np.exp(-h / self.tau)
            self.bg = self.bg * f[:3, None]
            self.ba = self.ba * f[3:, None]

    def correct(self, dx):
        """Add a correction ``dx`` (n, R) of the filter's states.

        Parameters
        ----------
        dx : ndarray (n, R)
            Filter correction in the state order of the model [SI: state units, see
            :data:`schedopt.errormodel.BASIC_STATES`]; only the sensor states are taken.
        """
        s = self.s
        self.eps = self.eps + dx[s["drift"]]
        self.nab = self.nab + dx[s["bias"]]
        if "gyro_scale" in s:
            self.kg = self.kg + dx[s["gyro_scale"]]
            self.ka = self.ka + dx[s["accel_scale"]]
        if "gyro_misalignment" in s:
            self.mg = self.mg + dx[s["gyro_misalignment"]]
            self.ma = self.ma + dx[s["accel_misalignment"]]
        if self.markov:
            self.bg = self.bg + dx[s["gyro_markov"]]
            self.ba = self.ba + dx[s["accel_markov"]]

    def to_dict(self):
        """Final estimates (R, 3) / (R, 6), SI, keys as the simulator's ``truth``.

        Returns
        -------
        dict
            ``gyro_bias`` [rad/s], ``accel_bias`` [m/s^2], ``gyro_scale``,
            ``accel_scale`` [-] (R, 3); ``gyro_misalignment``, ``accel_misalignment``
            (R, 6) [rad]. The Gauss-Markov estimates are not included.
        """
        return {"gyro_bias": self.eps.T, "accel_bias": self.nab.T, "gyro_scale": self.kg.T,
                "accel_scale": self.ka.T, "gyro_misalignment": self.mg.T, "accel_misalignment": self.ma.T}


@dataclass
class Nav:
    """The state of an alignment in the loop.

    Parameters
    ----------
    est : Estimates
        The filter's accumulated sensor estimates.
    q : ndarray (4, R) or None
        Navigated ``q_ns`` [-] (None until the fine alignment starts).
    v : ndarray (3, R) or None
        Navigated velocity in n [m/s].
    prev_th, prev_dv : ndarray (3, R)
        Compensated increments [rad], [m/s] of the last sample.
    filt : NominalFilter or PerRunFilter or None
        The filter from its start on.
    x : ndarray (m, R) or None
        Estimates of the heading-free stage [SI: stage state units, see
        :func:`schedopt.headingfree.state_names`].
    handover : dict or None
        :func:`schedopt.headingfree.handover_state` where the stage ran.
    stage_only : bool
        The alignment ended in the heading-free stage (no linear filter ran).
    k : int
        Fine sample reached.
    """

    est: Estimates
    q: np.ndarray = None
    v: np.ndarray = None
    prev_th: np.ndarray = None
    prev_dv: np.ndarray = None
    filt: object = None
    x: np.ndarray = None
    handover: dict = None
    stage_only: bool = False
    k: int = 0

    def mat_ns(self):
        """Navigated ``C_s^n`` (R, 3, 3).

        Returns
        -------
        ndarray (R, 3, 3)
            ``C_s^n`` of ``q`` for every run [-].
        """
        return np.moveaxis(strapdown.mat_from_quat_c(self.q), -1, 0)


def run(st, feed, meas=None, start=None, on_stage=None, on_interval=None, tick=None):
    """Run an alignment over a feed.

    Parameters
    ----------
    st : Setup
        The alignment (see :func:`setup`).
    feed : ModelFeed or GivenFeed
        At the start of the coarse period.
    meas : ndarray (3, J, R), optional
        Disturbance added to the zero-velocity measurement of each interval [m/s].
    start : callable, optional
        ``start(sum_dtheta, sum_dvel) -> (C_s^n (R, 3, 3), v (3, R))`` at the end of the
        coarse period from its summed increments (3, R) (default: analytic coarse
        alignment, velocity zero).
    on_stage : callable, optional
        ``on_stage(nav, gj, j)`` after interval ``gj`` of the heading-free stage (``j``
        the fine interval, negative in the coarse period); ``nav.x`` holds its estimates.
    on_interval : callable, optional
        ``on_interval(nav, j, k)`` after fine interval ``j`` ending at fine sample ``k``,
        and once with ``(-1, 0)`` before the first when the filter starts there.
    tick : callable, optional
        ``tick(1)`` after each fine interval (progress).

    Returns
    -------
    Nav
        The end state: ``q`` and ``v`` at the last fine sample ``k``, the estimates and
        the filter; with ``stage_only`` (the heading-free stage never handed over) ``q``
        and ``v`` stay None and ``x`` and ``handover`` hold the stage's result.
    """
    from .. import headingfree
    problem, opts = st.problem, st.opts
    tl = st.timeline
    dt = tl.dt
    plan = st.plan
    runs = feed.runs
    sl = st.slices
    ext = "gyro_scale" in sl
    mis = "gyro_misalignment" in sl
    est = Estimates(st.c, sl, runs)
    nav = Nav(est)
    stage = st.stage
    if stage is None:
        s_th, s_dv, last_th, last_dv = feed.sums(tl.n_coarse)
        if start is None:
            c_ns, v = coarse.align(problem, s_th.T, s_dv.T, tl.coarse_time), np.zeros((3, runs))
        else:
            c_ns, v = start(s_th, s_dv)
        nav.q = np.ascontiguousarray(quat_from_mat(c_ns).T)
        nav.v = np.ascontiguousarray(v, dtype=float)
        nav.prev_th, nav.prev_dv = np.ascontiguousarray(last_th), np.ascontiguousarray(last_dv)
        j_begin = 0
        filt = st.filt
        if filt is None:
            if opts["filter_model"] == "per_run":
                filt = kalman.PerRunFilter(problem, st.schedule, plan, runs)
            else:
                filt = st.filter_for(c_ns @ st.mat_bs_fine[0].T, -1)
    else:
        x = np.repeat(headingfree.initial_estimate(problem), runs, axis=1)
        n_stage = len(st.stage_bounds) - 1 if st.handover is None else st.handover + 1 + st.n_coarse_intervals
        for gj in range(n_stage):
            n = int(st.stage_bounds[gj + 1] - st.stage_bounds[gj])
            s_th, s_dv, last_th, last_dv = feed.sums(n)
            x = headingfree.estimate(stage, x, gj, np.concatenate([s_th, s_dv]) / (n * dt))
            j = gj - st.n_coarse_intervals
            if j >= 0:
                nav.x = x
                if on_stage is not None:
                    on_stage(nav, gj, j)
                if tick is not None:
                    tick(1)
            _interrupt.check()
        nav.x = x
        hand = nav.handover = headingfree.handover_state(problem, x)
        if st.handover is None:
            nav.stage_only = True
            nav.k = int(plan.bounds[-1])
            return nav
        k0 = plan.bounds[st.handover + 1]
        c_ns = hand["mat_nb"] @ st.mat_bs_fine[k0]
        nav.q = np.ascontiguousarray(quat_from_mat(c_ns).T)
        nav.v = np.zeros((3, runs))
        est.eps, est.nab = np.array(hand["eps"]), np.array(hand["nab"])
        if "ka" in hand and ext:
            est.ka = np.array(hand["ka"])
        if est.markov:
            est.bg, est.ba = np.array(hand["bg"]), np.array(hand["ba"])
        nav.prev_th = np.ascontiguousarray(last_th - est.gyro_bias() * dt)
        nav.prev_dv = np.ascontiguousarray(last_dv - est.accel_bias() * dt)
        j_begin = st.handover + 1
        filt = st.filt if st.filt is not None else st.filter_for(hand["mat_nb"], st.handover)
    nav.filt = filt

    if on_interval is not None and j_begin == 0:
        on_interval(nav, -1, 0)
    for j in range(j_begin, plan.n_intervals):
        k0, k1 = plan.bounds[j], plan.bounds[j + 1]
        if filt.per_run:
            gain = filt.gain(j, nav.mat_ns() @ st.mat_bs_fine[k0].T)
        else:
            gain = filt.gain(j)
        feed.navigate(k1 - k0, Correction(est, ext, mis), nav, st)
        est.propagate((k1 - k0) * dt)
        if plan.update[j]:
            z = nav.v if meas is None else nav.v + meas[:, j]
            if filt.per_run:
                dx = gain[:, 0] * z[0] + gain[:, 1] * z[1] + gain[:, 2] * z[2]
            else:
                dx = gain[:, 0, None] * z[0] + gain[:, 1, None] * z[1] + gain[:, 2, None] * z[2]
            nav.v = nav.v - dx[0:3]
            nav.q = strapdown.quat_normalise_c(strapdown.quat_multiply_c(strapdown.quat_from_rotvec_c(dx[3:6]),
                                                                         nav.q))
            est.correct(dx)
        nav.k = int(k1)
        if on_interval is not None:
            on_interval(nav, j, k1)
        if tick is not None:
            tick(1)
        _interrupt.check()
    return nav
