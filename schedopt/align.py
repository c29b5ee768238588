"""Alignment of recorded IMU data: the attitude from a turntable recording, with its sigma.

Data flow
    file --(:func:`schedopt.recording.read`, a :class:`~schedopt.recording.Description`)-->
    :class:`~schedopt.recording.Recording` (SI, IMU frame x right, y forward, z up)
    --(:func:`schedopt.recording.check_recording`: gravity, Earth rate, static base,
    lead-in; :func:`~schedopt.recording.detect_schedule`)--> the schedule the turntable
    ran --(:func:`schedopt.sim.engine.run` over a :class:`~schedopt.sim.engine.GivenFeed`:
    the simulator's own coarse alignment, heading-free stage and Kalman filter)-->
    :class:`AlignResult`.

Time line
    The first ``alignment.coarse_s`` of the recording (static at position 1) are the
    lead-in of the coarse alignment; the fine alignment runs over every sample after it.
    The schedule of the fine alignment is the detected one (dwells, turn durations and
    peak rates as the gyros saw them), or the turntable's own log when the file carries
    one (a recorded simulation stores its plan); the log is checked against the
    detection.
Filter
    The filter of the designer and the simulator (:class:`schedopt.sim.kalman.NominalFilter`)
    on the problem's IMU model, linearised about a nominal attitude: by default the
    coarse alignment's (or the heading-free stage's) estimate, since the true attitude
    of a recording is unknown (``nominal="estimate"``); ``nominal="problem"`` takes the
    problem's ``[attitude]`` (what the simulator does, which makes a recorded simulation
    align to the simulator's very numbers).
Attitudes reported
    ``attitude``: the IMU at the end of the recording (the filter's state, the start of
    navigation; what PSINS's ``alignvn`` reports). ``body_attitude``: the base, i.e. the
    IMU at gimbal angles zero, ``C_b^n = C_s^n (C_s^b)^T`` with the last position's
    index angle from the log or the detection (an error of that angle goes straight
    into the base heading).
"""

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _interrupt, units
from . import errormodel as em
from . import kalman as kalman_core
from ._progress import Progress
from .problem import ProblemError
from .rotation import euler_from_mat, small_angle_from_mat
from .schedule import Schedule
from .spec import GIMBAL_AXES, Alignment, Attitude, Imu, Mechanism, Problem, SensorErrors, SpecError

_ANGLES = ("pitch", "roll", "heading")
_PHI = ("east", "north", "up")
#: How the nominal attitude of the filter is chosen.
NOMINALS = ("estimate", "problem")
#: Where the fine alignment's schedule comes from.
SCHEDULE_SOURCES = ("auto", "detected", "log")
#: Largest disagreement between a turntable log and the detected schedule.
LOG_TOLERANCE = {"angle": 0.5 * units.DEG, "time": 0.5}
#: Drift and bias 1-sigma assumed when no problem gives the IMU's (navigation grade).
DEFAULT_GYRO_BIAS = 0.01 * units.DPH
DEFAULT_ACCEL_BIAS = 100.0 * units.UG

ASSUMPTIONS = (
    "static base, no lever arm, position known (transport rate zero)",
    "zero-velocity measurement = computed velocity (the base's own disturbance is in the recorded data)",
    "closed-loop feedback of attitude, velocity and sensor errors after every update",
)


def _wrap(a):
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def _angles(e):
    return {a: float(v) for a, v in zip(_ANGLES, e)}


@dataclass
class AlignResult:
    """Outcome of :func:`align` (SI; angles [rad]).

    Parameters
    ----------
    attitude, sigma : ndarray (3,)
        Pitch, roll, heading of the IMU at the end of the recording and their filter
        1-sigma [rad] (NaN where no linear model predicts them, see ``converged``).
    body_attitude, body_sigma : ndarray (3,)
        The same for the base (the IMU at gimbal angles zero) [rad].
    body_source : str
        Where the gimbal angle at the end comes from (``"turntable log"``,
        ``"detected index angles"``).
    phi_sigma : ndarray (3,)
        1-sigma of the misalignment ``phi`` (east, north, up) at the end [rad], the
        attitude-error states themselves.
    coarse_attitude : ndarray (3,)
        The coarse alignment's attitude of the base at the end of the lead-in (pitch, roll,
        heading) [rad].
    estimates, estimate_sigma : dict
        ``gyro_bias`` [rad/s] and ``accel_bias`` [m/s^2] estimates, ndarray (3,) each in
        the IMU frame s, and their 1-sigma.
    linear_prediction : ndarray (3,) or None
        The analysis core's (the designer's) prediction of the base attitude 1-sigma for
        the schedule that ran, beside the filter's own [rad]; None where the core cannot
        evaluate the schedule.
    detected : DetectedSchedule
        The schedule detected from the gyros (:func:`schedopt.recording.detect_schedule`).
    schedule : Schedule
        The fine-alignment schedule the filter used.
    schedule_source : str
        ``"detected"`` or ``"log"``.
    checks : CheckReport
        Physical checks of the recording (:func:`schedopt.recording.check_recording`; no
        checks with ``checks=False``).
    samples : int
        Samples in the recording [-].
    sample_rate : float
        IMU sample rate the alignment used (the recording's) [Hz].
    lead_in, fine_time : float
        Durations of the coarse-alignment lead-in and of the fine alignment [s].
    fine_start : float
        Start of the fine alignment in the recording's time [s].
    converged : bool
        False when the alignment ended in the heading-free stage with a heading 1-sigma
        beyond :data:`schedopt.headingfree.PREDICTION_LIMIT`.
    first_stage : dict
        ``mode`` and, for the heading-free stage, ``handover_s`` and ``stage_heading_sigma_rad``.
    history : dict
        ``times`` (K,) [s] from the start of the fine alignment, ``body_attitude``
        (K, 3) and ``sigma`` (K, 3) of the base [rad].
    truth, reference : dict or None
        Comparison with the file's truth and with another tool's result on the same data
        (``attitude``, ``error`` or ``difference`` (3,) [rad], in sigmas).
    problem, source, format : str
        Name of the problem, the recording's source (file) and its format.
    description : dict
        The data description the file was read with (``Description.to_dict``); empty
        for a :class:`~schedopt.recording.Recording` given directly.
    assumptions : list of str
        What the alignment takes for granted, in words.
    warnings : list of dict
        ``{"code", "message"}`` of :func:`schedopt.validity.check` and of a site that
        differs from the file's.
    wall_s : float
        Wall time of :func:`align` [s].
    """

    attitude: np.ndarray
    sigma: np.ndarray
    body_attitude: np.ndarray
    body_sigma: np.ndarray
    body_source: str
    phi_sigma: np.ndarray
    coarse_attitude: np.ndarray
    estimates: dict
    estimate_sigma: dict
    linear_prediction: np.ndarray
    detected: object
    schedule: Schedule
    schedule_source: str
    checks: object
    samples: int
    sample_rate: float
    lead_in: float
    fine_time: float
    fine_start: float
    converged: bool
    first_stage: dict
    history: dict
    truth: dict | None = None
    reference: dict | None = None
    problem: str = ""
    source: str = ""
    format: str = ""
    description: dict = field(default_factory=dict)
    assumptions: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self, history=True):
        """JSON-ready result in engineering units (degrees, arcsec, deg/h, ug).

        Keys: ``attitude_deg`` and ``sigma_arcsec`` (``{pitch, roll, heading}`` of the IMU
        at the end), ``body_attitude_deg``, ``body_sigma_arcsec``, ``detected_schedule``
        (``{positions: [{axis, angle_deg, dwell_s}], transitions, ...}``), ``samples``,
        ``sample_rate_hz``, ``wall_s``, and the rest of the attributes.

        Parameters
        ----------
        history : bool
            Include ``history`` (``times_s``, ``body_attitude_deg``, ``sigma_arcsec`` over
            the fine alignment).

        Returns
        -------
        dict
            Plain Python values (``None`` for a sigma that cannot be given).
        """
        def arcsec(v):
            return {a: (None if not np.isfinite(x) else float(x / units.ARCSEC)) for a, x in zip(_ANGLES, v)}

        def deg(v):
            return {a: float(x / units.DEG) for a, x in zip(_ANGLES, v)}

        out = {
            "data": {"file": self.source, "format": self.format, "description": self.description},
            "problem": self.problem,
            "samples": int(self.samples),
            "sample_rate_hz": float(self.sample_rate),
            "duration_s": self.samples / self.sample_rate,
            "lead_in_s": self.lead_in,
            "fine_s": self.fine_time,
            "attitude_deg": deg(self.attitude),
            "sigma_arcsec": arcsec(self.sigma),
            "body_attitude_deg": deg(self.body_attitude),
            "body_sigma_arcsec": arcsec(self.body_sigma),
            "body_attitude_source": self.body_source,
            "phi_sigma_arcsec": {a: (None if not np.isfinite(x) else float(x / units.ARCSEC))
                                 for a, x in zip(_PHI, self.phi_sigma)},
            "coarse_attitude_deg": deg(self.coarse_attitude),
            "converged": bool(self.converged),
            "first_stage": {k.replace("_rad", "_deg"): (v / units.DEG if k.endswith("_rad") else v)
                            for k, v in self.first_stage.items()},
            "sensor_estimates": {
                "gyro_bias_dph": (self.estimates["gyro_bias"] / units.DPH).tolist(),
                "gyro_bias_sigma_dph": (self.estimate_sigma["gyro_bias"] / units.DPH).tolist(),
                "accel_bias_ug": (self.estimates["accel_bias"] / units.UG).tolist(),
                "accel_bias_sigma_ug": (self.estimate_sigma["accel_bias"] / units.UG).tolist()},
            "linear_prediction_arcsec": None if self.linear_prediction is None else arcsec(self.linear_prediction),
            "detected_schedule": self.detected.to_dict(),
            "schedule_source": self.schedule_source,
            "schedule": self.schedule.to_dict(),
            "checks": self.checks.to_dict(),
        }
        if not self.converged:
            out["sigma_note"] = ("the heading-free first stage ended with a heading 1-sigma beyond what a linear model "
                                 "describes: no sigma can be given")
        for name, val in (("truth", self.truth), ("reference", self.reference)):
            if val is not None:
                d = {"attitude_deg": deg(val["attitude"])}
                key = "error" if name == "truth" else "difference"
                d[f"{key}_arcsec"] = arcsec(val[key])
                d["in_sigmas"] = {a: (None if v is None else float(v)) for a, v in zip(_ANGLES, val["in_sigmas"])}
                if "sigma" in val:
                    d["phi_sigma_arcsec"] = {a: float(x / units.ARCSEC) for a, x in zip(_PHI, val["sigma"])}
                    d["phi_sigma_ratio"] = {a: v for a, v in zip(_PHI, val["ratio"])}
                if "name" in val:
                    d["name"] = val["name"]
                out[name] = d
        out["assumptions"] = list(self.assumptions)
        out["warnings"] = list(self.warnings)
        out["wall_s"] = self.wall_s
        if history:
            h = self.history
            out["history"] = {"times_s": h["times"].tolist(),
                              "body_attitude_deg": {a: (h["body_attitude"][:, i] / units.DEG).tolist()
                                                    for i, a in enumerate(_ANGLES)},
                              "sigma_arcsec": {a: [None if not np.isfinite(x) else float(x)
                                                   for x in h["sigma"][:, i] / units.ARCSEC]
                                               for i, a in enumerate(_ANGLES)}}
        return out


# -- inputs -------------------------------------------------------------------------------

def _description(path, description, problem, fmt):
    from .recording import default_description, description_from_dict, schedopt_layout
    from .recording.description import Description
    if isinstance(description, Description):
        d = description
    elif isinstance(description, dict):
        d = description_from_dict(description, "data description")
    elif description is not None:
        raise TypeError("description must be a Description or a [data] mapping")
    elif problem is not None and problem.data is not None:
        d = problem.data
    elif fmt is not None:
        d = default_description(path) if fmt == "psins-mat" else schedopt_layout(fmt)
    else:
        d = default_description(path)
    if fmt is not None and d.format != fmt:
        if fmt == "psins-mat":
            from .recording import psins_preset
            d = psins_preset()
        else:
            d = d.replace(format=fmt)
    return d


def _noise_from_data(rec, det):
    """White-noise densities of the gyros [rad/sqrt(s)] and accelerometers [m/s/sqrt(s)]
    from the first differences of the samples (robust: median absolute deviation)."""
    dt = rec.sample_interval
    step = rec.intervals()[:, None]
    f = rec.dvel / step
    sd_f = 1.4826 * np.median(np.abs(np.diff(f, axis=0)), axis=0) / np.sqrt(2.0)
    arw = float(np.sqrt(np.mean(det.gyro_noise ** 2)) * np.sqrt(dt))
    vrw = float(np.sqrt(np.mean(sd_f ** 2)) * np.sqrt(dt))
    return arw, vrw


def default_problem(recording, detected=None, lead_in=60.0):
    """A problem for a recording aligned without one: what the file tells, and assumptions.

    The site comes from the file (required); the white-noise densities are estimated
    from the data; the drift and bias 1-sigma are assumed (:data:`DEFAULT_GYRO_BIAS`,
    :data:`DEFAULT_ACCEL_BIAS`, navigation grade); the lead-in is ``lead_in`` or the
    static time before the first turn, whichever is shorter.

    Parameters
    ----------
    recording : Recording
        The data; it must name its site.
    detected : DetectedSchedule, optional
        Schedule detected in the data; None detects it
        (:func:`schedopt.recording.detect_schedule`).
    lead_in : float
        Longest coarse-alignment lead-in [s].

    Returns
    -------
    problem : Problem
    assumptions : list of str
        What the problem takes for granted, in words.

    Raises
    ------
    ProblemError
        If the recording names no site.
    """
    from .recording import detect_schedule
    rec = recording
    site = rec.site
    if site is None:
        raise ProblemError(rec.source, "site", "the recording names no site, and no problem was given",
                           "a problem file with [site] latitude_deg (--problem), or a file with site metadata")
    det = detect_schedule(rec) if detected is None else detected
    arw, vrw = _noise_from_data(rec, det)
    fs = 1.0 / rec.sample_interval
    coarse = float(min(lead_in, det.first_static))
    fine = rec.duration - coarse
    mech = det.mechanism()
    problem = Problem(
        name=Path(rec.source).stem or "recording", site=site,
        imu=Imu(gyro=SensorErrors(bias=np.full(3, DEFAULT_GYRO_BIAS), noise=arw),
                accel=SensorErrors(bias=np.full(3, DEFAULT_ACCEL_BIAS), noise=vrw), sample_rate=fs),
        alignment=Alignment(coarse_time=coarse, fine_time=max(fine, 1.0 / fs),
                            measurement_rate=min(1.0, fs)),
        mechanism=Mechanism(axes=mech.axes, max_rate=mech.max_rate, max_accel=mech.max_accel),
        source=rec.source)
    notes = [f"no problem given: site from the file, lead-in {coarse:g} s, white noise estimated from the data "
             f"(ARW {arw / units.DPSH:.3g} deg/sqrt(h), VRW {vrw / units.UGPSHZ:.3g} ug/sqrt(Hz)), drift and bias "
             f"1-sigma assumed ({DEFAULT_GYRO_BIAS / units.DPH:g} deg/h, {DEFAULT_ACCEL_BIAS / units.UG:g} ug); "
             "give --problem with the IMU's own values"]
    return problem, notes


def _fit_problem(problem, rec, notes):
    """The problem on the recording's sample rate and length."""
    fs_rec = 1.0 / rec.sample_interval
    imu = problem.imu
    fs = imu.sample_rate
    if abs(fs_rec - fs) > 1e-9 * fs:
        if abs(fs_rec - fs) > 1e-3 * fs:
            notes.append(f"the recording's sample rate {fs_rec:.6g} Hz is used, not the problem's {fs:g} Hz")
        fs = fs_rec
    if problem.alignment.measurement_rate > fs * (1 + 1e-12):
        raise ProblemError(problem.source or "problem", "filter.measurement_rate_hz",
                           f"{problem.alignment.measurement_rate:g} Hz is faster than the recording's "
                           f"{fs_rec:.6g} Hz samples", f"<= {fs_rec:.6g} Hz")
    n = len(rec)
    n_coarse = max(1, int(round(problem.alignment.coarse_time * fs)))
    if n_coarse >= n:
        raise ProblemError(rec.source, "lead-in", f"the recording holds {rec.duration:.6g} s, no more than the "
                           f"{problem.alignment.coarse_time:g} s lead-in of the coarse alignment",
                           "a recording longer than alignment.coarse_s")
    fine = (n - n_coarse) / fs
    try:
        return problem.replace(imu=imu.replace(sample_rate=fs),
                               alignment=problem.alignment.replace(fine_time=fine), truth=None), n_coarse
    except SpecError as e:
        raise ProblemError(problem.source or "problem", e.key, e.message) from None


def _log_schedule(rec, mechanism):
    """The turntable's plan stored in the file (``metadata["schedule"]``), or None."""
    data = rec.metadata.get("schedule")
    if not data:
        return None
    try:
        return Schedule.from_dict(data, source=f"{rec.source}: schedule", default_mechanism=mechanism)
    except SpecError as e:
        raise ProblemError(rec.source, "schedule", e.message) from None


def _check_log(rec, log, det, lead_in):
    """The log and the detection must tell the same schedule."""
    tol = LOG_TOLERANCE
    if log.n_positions != len(det.positions):
        raise ProblemError(rec.source, "schedule", f"the turntable log holds {log.n_positions} positions, the gyros "
                           f"show {len(det.positions)}", "a log of the schedule the recording ran")
    # The gyros see turns, not index angles: the detection counts each gimbal's angle from
    # where it stood during the lead-in, so the log is compared turn for turn from there.
    start = log.gimbal_angles[0]
    for k, (p, d) in enumerate(zip(log.positions, det.positions)):
        i = GIMBAL_AXES.index(p.axis)
        turned = log.gimbal_angles[k][i] - start[i]
        if abs(turned - d.angle) > tol["angle"]:
            raise ProblemError(rec.source, f"schedule.positions[{k}]", f"logged angle {p.angle / units.DEG:.6g} deg "
                               f"({turned / units.DEG:.6g} deg from the start), the gyros show "
                               f"{d.angle / units.DEG:.6g} deg from the start",
                               f"within {tol['angle'] / units.DEG:g} deg")
    for k, (t0, d) in enumerate(zip(log.dwell_starts[1:] - np.array([tr.duration for tr in log.transitions]),
                                    det.transitions)):
        start = rec.start_time + lead_in + t0
        if abs(start - d.start) > tol["time"]:
            raise ProblemError(rec.source, f"schedule.transitions[{k}]", f"logged turn start at {start:.6g} s, the "
                               f"gyros show {d.start:.6g} s", f"within {tol['time']:g} s (the plan starts after the "
                               f"lead-in of {lead_in:g} s, alignment.coarse_s)")


def _fill(schedule, fine):
    """The schedule with its last dwell stretched to the fine alignment's end (the IMU
    stays at the last position); a schedule longer than the recording is an error."""
    extra = fine - schedule.total
    if abs(extra) <= 1e-9 * max(1.0, fine):
        return schedule
    pos = list(schedule.positions)
    last = pos[-1]
    if last.dwell + extra < -1e-9:
        raise ProblemError("schedule", "dwells", f"the schedule lasts {schedule.total:.6g} s, longer than the "
                           f"{fine:.6g} s of the recording after the lead-in", "a schedule the recording holds")
    pos[-1] = type(last)(last.axis, last.angle, max(0.0, last.dwell + extra))
    return Schedule(pos, schedule.mechanism, timing=schedule.timing)


# -- alignment ----------------------------------------------------------------------------

def align(data, problem=None, description=None, format=None, schedule_source="auto", nominal="estimate",
          kernel="compiled", progress=None, checks=True):
    """Align a recorded IMU file: coarse alignment on the lead-in, Kalman fine alignment on the rest.

    Parameters
    ----------
    data : str, os.PathLike or Recording
        The recording (a file is read with :func:`schedopt.recording.read`).
    problem : Problem, optional
        Site, IMU error model and filter settings (its ``alignment.coarse_s`` is the
        lead-in). Default: :func:`default_problem` (site from the file, assumptions).
    description : Description or dict, optional
        Layout of the file (a ``[data]`` mapping is validated); default the problem's
        ``[data]``, else from ``format`` or the file name.
    format : str, optional
        ``psins-mat``, ``csv``, ``npz``, ``hdf5``.
    schedule_source : str
        ``"auto"`` (the file's turntable log if it has one, else the detected schedule),
        ``"detected"`` or ``"log"``.
    nominal : str
        ``"estimate"`` (default: the filter linearised about the coarse or heading-free
        estimate) or ``"problem"`` (about the problem's ``[attitude]``).
    kernel : str
        ``"compiled"`` (default) or ``"numpy"``.
    progress : bool or None
        Progress on stderr (:class:`schedopt._progress.Progress`).
    checks : bool
        Run the physical checks of :func:`schedopt.recording.check_recording` (units,
        static base, lead-in); False only detects the schedule.

    Returns
    -------
    AlignResult

    Raises
    ------
    schedopt.recording.RecordingError
        Unreadable, truncated or inconsistent data, or data that fails a check; the
        message names the file, the sample or column and what was expected.
    schedopt.problem.ProblemError
        Inputs that do not fit together (a lead-in longer than the recording, a log that
        contradicts the gyros, ...).
    """
    from . import covariance, headingfree, validity
    from .recording import Recording, check_recording, detect_schedule, read
    from .sim import engine, kalman
    from .sim.truth import Timeline

    t_start = time.perf_counter()
    if nominal not in NOMINALS:
        raise SpecError("align.nominal", f"unknown value {nominal!r}; allowed: {', '.join(NOMINALS)}")
    if schedule_source not in SCHEDULE_SOURCES:
        raise SpecError("align.schedule_source", f"unknown value {schedule_source!r}; allowed: "
                        f"{', '.join(SCHEDULE_SOURCES)}")
    if isinstance(data, Recording):
        rec, desc = data, None
    else:
        desc = _description(data, description, problem, format)
        rec = read(data, desc, progress=progress)
    notes = list(ASSUMPTIONS)
    if problem is None:
        problem, extra = default_problem(rec)
        notes += extra
    problem, n_coarse = _fit_problem(problem, rec, notes)
    lead_in = n_coarse / problem.imu.sample_rate
    warnings = []
    file_site = rec.site
    if file_site is not None and abs(file_site.latitude - problem.site.latitude) > 0.01 * units.DEG:
        warnings.append({"code": "site", "message": f"the file's latitude {file_site.latitude / units.DEG:.6g} deg "
                         f"differs from the problem's {problem.site.latitude / units.DEG:.6g} deg (the problem's is "
                         "used)"})

    g = problem.imu.gyro
    det_opts = {"lead_in_s": lead_in, "gimbals": tuple(problem.mechanism.axes)}
    if checks:
        # The Earth-rate checks hold where the drift is well below the Earth rate.
        bias_tol = max(5.0 * units.DPH, 5.0 * float(np.max(g.bias)))
        report = check_recording(rec, problem.site, lead_in_s=lead_in, gyro_noise=g.noise or None,
                                 accel_noise=problem.imu.accel.noise or None,
                                 gyro_bias_tolerance=bias_tol if bias_tol < 0.5 * 15.04 * units.DPH else None,
                                 detect_options=det_opts)
        det = report.detected
    else:
        det = detect_schedule(rec, **det_opts)
        from .recording.checks import CheckReport
        report = CheckReport((), det, rec.source)
    _interrupt.check()

    fs = problem.imu.sample_rate
    fine = problem.alignment.fine_time
    log = _log_schedule(rec, problem.mechanism) if schedule_source in ("auto", "log") else None
    if schedule_source == "log" and log is None:
        raise ProblemError(rec.source, "schedule", "the file holds no turntable log",
                           "schedule_source auto or detected, or a file with a schedule log")
    if log is not None:
        _check_log(rec, log, det, lead_in)
        schedule, source_name = _fill(log, fine), "log"
        notes.append("schedule from the file's turntable log (checked against the gyros)")
    else:
        mech = problem.mechanism
        schedule, source_name = _fill(det.to_schedule(mech, timed=True), fine), "detected"
        notes.append("schedule detected from the gyros; turns modelled as trapezoids of the detected duration and "
                     "peak rate")
    tl = Timeline(fs, n_coarse, len(rec) - n_coarse)

    class _MatBs:
        """``C_s^b`` at fine sample k (the schedule's gimbal angles)."""

        def __getitem__(self, k):
            return schedule.mat_bs(float(k) / fs)

    mat_bs = _MatBs()
    opts = {"initial": "coarse", "filter_model": "nominal", "segment": 100, "kernel": kernel}
    feed = engine.GivenFeed(rec.dtheta, rec.dvel, 1.0 / fs, kernel)
    # The coarse attitude (the sums the loop forms again, in the same order).
    s_th, s_dv, _, _ = engine.GivenFeed(rec.dtheta, rec.dvel, 1.0 / fs, kernel).sums(n_coarse)
    from .sim import coarse
    # Coarse alignment finds the IMU's attitude C_s^n; the body's is C_s^n (C_s^b)^T.
    c_coarse = coarse.align(problem, s_th.T, s_dv.T, tl.coarse_time)[0] @ mat_bs[0].T
    coarse_att = np.array(euler_from_mat(c_coarse))
    if nominal == "estimate":
        nominal_problem = problem.replace(attitude=Attitude(*coarse_att))
        notes.append("filter linearised about the coarse alignment's attitude (heading-free stage: about its "
                     "estimate at the handover)")
    else:
        nominal_problem = problem
        notes.append("filter linearised about the problem's [attitude]")
    heading_free = validity.needs_heading_free(nominal_problem)
    st = engine.setup(nominal_problem, schedule, tl, opts, mat_bs, nominal=not heading_free or nominal == "problem")
    c = st.c

    def filter_for(mat_nb_hat, start):
        att = Attitude(*np.array(euler_from_mat(mat_nb_hat[0])))
        prob = problem.replace(attitude=att)
        p0 = st.stage.linear_prior(nominal_problem, c) if st.stage is not None else None
        return kalman.NominalFilter(prob, schedule, st.plan, p0=p0, start=start)

    st.filter_for = filter_for
    plan = st.plan
    n_int = plan.n_intervals
    quats = np.full((n_int + 1, 4), np.nan)
    stage_rows = {}

    def on_interval(nav, j, k):
        quats[j + 1] = nav.q[:, 0]

    def on_stage(nav, gj, j):
        x = nav.x
        mat_hat = headingfree.attitude(nominal_problem, x[0:3].T, x[3:6].T)[0]
        att = st.stage.attitude_covariance(st.stage.covariances[gj + 1])
        stage_rows[j + 1] = (mat_hat, att)

    with Progress(n_int, "align", enabled=progress, unit="interval") as bar:
        nav = engine.run(st, feed, on_stage=on_stage, on_interval=on_interval, tick=bar.update)

    # -- end state ----------------------------------------------------------------------
    t_end = tl.n_fine / fs
    mat_bs_end = schedule.mat_bs(t_end)
    first = {"mode": "coarse"}
    if st.stage is not None:
        first = {"mode": "heading_free",
                 "handover_s": None if st.handover is None else float(plan.times[st.handover + 1])}
        gj = len(st.stage.heading_sigma) - 1 if st.handover is None else st.handover + st.n_coarse_intervals + 1
        first["stage_heading_sigma_rad"] = float(st.stage.heading_sigma[gj])
    converged = True
    if nav.stage_only:
        body = nav.handover["mat_nb"][0]
        att_cov = st.stage.attitude_covariance(st.stage.covariances[-1])
        converged = bool(st.stage.predictable)
        p_end = None
        sensor = {k: np.asarray(nav.handover[k])[:, 0] for k in ("eps", "nab")}
        x_cov = st.stage.covariances[-1]
        sl = headingfree._layout(nominal_problem)[2]
        sensor_sigma = {k: np.sqrt(np.maximum(np.diag(x_cov)[sl[k]], 0.0)) for k in ("eps", "nab")}
    else:
        mat_ns = nav.mat_ns()[0]
        body = mat_ns @ mat_bs_end.T
        p_end = nav.filt.covariance(n_int - 1)
        att_cov = p_end[3:6, 3:6]
        sl = st.slices
        sensor = {"eps": nav.est.eps[:, 0], "nab": nav.est.nab[:, 0]}
        d = np.sqrt(np.maximum(np.diag(p_end), 0.0))
        sensor_sigma = {"eps": d[sl["drift"]], "nab": d[sl["bias"]]}
    imu_mat = body @ mat_bs_end

    def sigma_at(mat, cov):
        if not converged:
            return np.full(3, np.nan)
        jac = em.euler_error_jacobian(mat)
        return np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0))

    attitude = np.array(euler_from_mat(imu_mat))
    body_att = np.array(euler_from_mat(body))
    sigma = sigma_at(imu_mat, att_cov)
    body_sigma = sigma_at(body, att_cov)
    phi_sigma = np.sqrt(np.maximum(np.diag(att_cov), 0.0)) if converged else np.full(3, np.nan)

    # -- history of the base attitude ----------------------------------------------------
    from .sim import strapdown
    jac_body = em.euler_error_jacobian(body)
    times = plan.times.astype(float)
    rows = np.flatnonzero(np.isfinite(quats[:, 0]))
    hist_mats = np.empty((n_int + 1, 3, 3))
    hist_sig = np.full((n_int + 1, 3), np.nan)
    have = np.zeros(n_int + 1, dtype=bool)
    if rows.size:
        m = np.moveaxis(strapdown.mat_from_quat_c(np.ascontiguousarray(quats[rows].T)), -1, 0)
        hist_mats[rows] = m @ np.swapaxes(schedule.mat_bs(plan.bounds[rows] / fs), -1, -2)
        covs = nav.filt.covariances[rows]
        hist_sig[rows] = kalman_core.attitude_sigma(covs, jac_body)
        have[rows] = True
    for i, (mat_hat, att) in stage_rows.items():
        hist_mats[i] = mat_hat
        hist_sig[i] = np.sqrt(np.maximum(np.diag(jac_body @ att @ jac_body.T), 0.0))
        have[i] = True
    keep = np.flatnonzero(have)
    hist_att = np.stack(euler_from_mat(hist_mats[keep]), -1) if keep.size else np.zeros((0, 3))
    if keep.size:
        hist_att[:, 2] = body_att[2] + _wrap(hist_att[:, 2] - body_att[2])
    history = {"times": times[keep], "body_attitude": hist_att, "sigma": hist_sig[keep]}

    linear = None
    try:
        pr = nominal_problem.replace(attitude=Attitude(*body_att))
        linear = covariance.predict(pr, schedule, final_only=True).attitude_sigma[-1]
    except (SpecError, ValueError):
        linear = None
    truth_cmp = _compare_truth(rec, imu_mat, sigma, att_cov if converged else None)
    ref_cmp = _compare_reference(rec, attitude, sigma, phi_sigma)
    body_source = "turntable log" if source_name == "log" else "detected index angles"
    warnings = validity.check(problem, schedule) + warnings
    warnings = [w for w in warnings if w["code"] not in ("schedule_shorter",)]
    return AlignResult(
        attitude=attitude, sigma=sigma, body_attitude=body_att, body_sigma=body_sigma, body_source=body_source,
        phi_sigma=phi_sigma, coarse_attitude=coarse_att,
        estimates={"gyro_bias": np.asarray(sensor["eps"], dtype=float),
                   "accel_bias": np.asarray(sensor["nab"], dtype=float)},
        estimate_sigma={"gyro_bias": np.asarray(sensor_sigma["eps"]), "accel_bias": np.asarray(sensor_sigma["nab"])},
        linear_prediction=linear, detected=det, schedule=schedule, schedule_source=source_name, checks=report,
        samples=len(rec), sample_rate=fs, lead_in=lead_in, fine_time=tl.n_fine / fs,
        fine_start=float(rec.times[n_coarse - 1]), converged=converged,
        first_stage=first, history=history, truth=truth_cmp, reference=ref_cmp, problem=problem.name,
        source=rec.source, format=rec.format, description=desc.to_dict() if desc is not None else {},
        assumptions=notes, warnings=warnings, wall_s=time.perf_counter() - t_start)


def _in_sigmas(err, sigma):
    return [None if not (np.isfinite(s) and s > 0) else float(e / s) for e, s in zip(err, sigma)]


def _compare_truth(rec, imu_mat, sigma, att_cov):
    """Error against the file's true final IMU attitude, when it has one."""
    t = rec.metadata.get("truth") or {}
    fa = t.get("final_attitude")
    if not fa:
        return None
    true = np.array([float(fa["pitch"]), float(fa["roll"]), float(fa["heading"])])
    est = np.array(euler_from_mat(imu_mat))
    err = est - true
    err[1:] = _wrap(err[1:])
    from .rotation import mat_from_euler
    phi = small_angle_from_mat(mat_from_euler(*true), imu_mat)
    return {"attitude": true, "error": err, "in_sigmas": _in_sigmas(err, sigma), "phi": phi}


def _compare_reference(rec, attitude, sigma, phi_sigma):
    """Difference from another tool's alignment of the same data, when the file holds one."""
    r = rec.metadata.get("reference_result") or {}
    fa = r.get("final_attitude")
    if not fa:
        return None
    ref = np.array([float(fa["pitch"]), float(fa["roll"]), float(fa["heading"])])
    diff = attitude - ref
    diff[1:] = _wrap(diff[1:])
    out = {"attitude": ref, "difference": diff, "in_sigmas": _in_sigmas(diff, sigma),
           "name": str(r.get("name", "reference"))}
    if r.get("sigma") is not None:
        # The other tool's 1-sigma of phi (east, north, up), beside this filter's.
        rs = np.abs(np.asarray(r["sigma"], dtype=float))
        out["sigma"] = rs
        out["ratio"] = [None if not (np.isfinite(a) and b > 0) else float(a / b) for a, b in zip(phi_sigma, rs)]
    return out
