"""Frozen, validated specifications of a schedule-design problem.

All quantities are SI and radians; problem files (see :mod:`schedopt.problem`)
convert from engineering units once, on reading. Per-axis quantities are arrays of
shape (3,) in the IMU frame ``s``.
"""

from dataclasses import dataclass, field, fields, replace

import numpy as np

from . import earth
from .rotation import mat_from_euler

#: Gimbal axes in order outer to inner (see the package docstring).
GIMBAL_AXES = ("z", "x", "y")
#: Objectives the designer knows (:mod:`schedopt.design`). ``robust_heading`` (the worst
#: case over the scenarios of the problem's ``[uncertainty]``) and ``expected_heading``
#: (their mean) are the predicted heading 1-sigma over a scenario set.
OBJECTIVES = ("drift", "observability", "heading", "drift_estimation", "weighted", "robust_heading",
              "expected_heading")
#: Objectives over the scenario set of an ``[uncertainty]`` section.
SCENARIO_OBJECTIVES = ("robust_heading", "expected_heading")
#: Objectives whose heading 1-sigma a minimum-time design holds to its target.
HEADING_OBJECTIVES = ("heading",) + SCENARIO_OBJECTIVES
#: Terms of the ``weighted`` objective.
OBJECTIVE_TERMS = ("drift", "observability", "heading", "drift_estimation")
#: Longest coarse or fine alignment accepted [s].
MAX_ALIGNMENT_TIME = 86400.0
#: Error-state models.
STATE_MODELS = ("basic", "scale_factor", "misalignment")
#: How the fine alignment starts (see :class:`Alignment`).
FIRST_STAGES = ("auto", "coarse", "heading_free")


class SpecError(ValueError):
    """A specification violates its constraints.

    The message reads ``"{key}: {message}"``; both arguments are kept as attributes.

    Parameters
    ----------
    key : str
        Dotted name of the offending field, e.g. ``"site.latitude_deg"``.
    message : str
        What is wrong.
    """

    def __init__(self, key, message):
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message

    def __reduce__(self):
        # Pickled with its two arguments (a forked designer returns its errors pickled).
        return type(self), (self.key, self.message)


def _vec3(key, value, nonnegative=True):
    v = np.array(value, dtype=float).reshape(-1)
    if v.size == 1:
        v = np.repeat(v, 3)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SpecError(key, "expected a finite number or a list of 3 finite numbers")
    if nonnegative and np.any(v < 0):
        raise SpecError(key, "must be >= 0")
    v.setflags(write=False)
    return v


def _positive(key, value, allow_zero=False):
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise SpecError(key, "must be " + (">= 0" if allow_zero else "> 0"))


class _Frozen:
    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name))
                   if isinstance(getattr(self, f.name), np.ndarray)
                   else getattr(self, f.name) == getattr(other, f.name)
                   for f in fields(self))

    __hash__ = None

    def replace(self, **changes):
        """Copy with some fields changed (validated again)."""
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class Site(_Frozen):
    """Static base location.

    Parameters
    ----------
    latitude : float
        Geodetic latitude [rad], ``|latitude| < pi/2``.
    height : float
        Height above the WGS-84 ellipsoid [m].
    """

    latitude: float
    height: float = 0.0

    def __post_init__(self):
        if not np.isfinite(self.latitude) or abs(self.latitude) >= np.pi / 2:
            raise SpecError("latitude", "must satisfy |latitude| < 90 deg")
        if not np.isfinite(self.height) or not -1e4 < self.height < 1e5:
            raise SpecError("height", "must be between -10 km and 100 km")

    @property
    def gravity(self):
        """Normal gravity magnitude [m/s^2]."""
        return float(earth.gravity(self.latitude, self.height))

    @property
    def rate_n(self):
        """Earth rate in n [rad/s], shape (3,)."""
        return earth.rate_n(self.latitude)

    @property
    def gravity_n(self):
        """Gravity in n [m/s^2], shape (3,)."""
        return earth.gravity_n(self.latitude, self.height)


@dataclass(frozen=True, eq=False)
class SensorErrors(_Frozen):
    """Error model of a sensor triad (gyroscopes or accelerometers).

    Parameters
    ----------
    bias : array_like, shape (3,)
        1-sigma of the constant bias drawn per run [rad/s] or [m/s^2].
    noise : float
        White-noise root PSD: ARW [rad/sqrt(s)] or VRW [m/s/sqrt(s)].
    bias_instability : array_like, shape (3,)
        1-sigma of the first-order Gauss-Markov bias [rad/s] or [m/s^2].
    bias_instability_tau : float
        Correlation time of the Gauss-Markov bias [s].
    scale_factor : array_like, shape (3,)
        1-sigma scale-factor error [-].
    misalignment : array_like, shape (6,)
        1-sigma of the off-diagonal misalignment elements in the order
        xy, xz, yx, yz, zx, zy (element (i, j) couples axis j into axis i) [rad].
    quantization : float
        Output quantum (angle or velocity increment), 0 for none [rad] or [m/s].
    """

    bias: np.ndarray
    noise: float = 0.0
    bias_instability: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias_instability_tau: float = 100.0
    scale_factor: np.ndarray = field(default_factory=lambda: np.zeros(3))
    misalignment: np.ndarray = field(default_factory=lambda: np.zeros(6))
    quantization: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "bias", _vec3("bias", self.bias))
        object.__setattr__(self, "bias_instability", _vec3("bias_instability", self.bias_instability))
        object.__setattr__(self, "scale_factor", _vec3("scale_factor", self.scale_factor))
        m = np.array(self.misalignment, dtype=float).reshape(-1)
        if m.size == 1:
            m = np.repeat(m, 6)
        if m.shape != (6,) or not np.all(np.isfinite(m)) or np.any(m < 0):
            raise SpecError("misalignment", "expected a number >= 0 or a list of 6 numbers >= 0")
        m.setflags(write=False)
        object.__setattr__(self, "misalignment", m)
        _positive("noise", self.noise, allow_zero=True)
        _positive("bias_instability_tau", self.bias_instability_tau)
        _positive("quantization", self.quantization, allow_zero=True)

    @property
    def misalignment_matrix(self):
        """1-sigma misalignment as a (3, 3) matrix with zero diagonal [rad]."""
        out = np.zeros((3, 3))
        out[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = self.misalignment
        return out


@dataclass(frozen=True, eq=False)
class Imu(_Frozen):
    """IMU error model and output rate.

    Parameters
    ----------
    gyro, accel : SensorErrors
        Gyroscope triad [rad/s ...] and accelerometer triad [m/s^2 ...].
    sample_rate : float
        Output rate of angle and velocity increments [Hz].
    """

    gyro: SensorErrors
    accel: SensorErrors
    sample_rate: float = 100.0

    def __post_init__(self):
        _positive("sample_rate", self.sample_rate)
        if self.sample_rate > 10000.0:
            raise SpecError("sample_rate", "must be <= 10000 Hz")


@dataclass(frozen=True, eq=False)
class Attitude(_Frozen):
    """Initial body attitude on the static base.

    Parameters
    ----------
    pitch, roll, heading : float
        Euler angles [rad]; heading clockwise from north.
    """

    pitch: float = 0.0
    roll: float = 0.0
    heading: float = 0.0

    def __post_init__(self):
        for n in ("pitch", "roll", "heading"):
            if not np.isfinite(getattr(self, n)):
                raise SpecError(n, "must be finite")
        if abs(self.pitch) >= np.pi / 2:
            raise SpecError("pitch", "must satisfy |pitch| < 90 deg")

    @property
    def mat_nb(self):
        """Attitude matrix ``C_b^n``, shape (3, 3)."""
        return mat_from_euler(self.pitch, self.roll, self.heading)


@dataclass(frozen=True, eq=False)
class Alignment(_Frozen):
    """Alignment timing and the fine-alignment Kalman filter settings.

    Parameters
    ----------
    coarse_time : float
        Coarse (analytic) alignment duration at position 1 [s].
    fine_time : float
        Fine (Kalman) alignment duration, rotations included [s].
    measurement_rate : float
        Zero-velocity measurement rate of the filter [Hz].
    velocity_noise : float
        1-sigma of each zero-velocity measurement [m/s].
    initial_velocity_sigma : float
        Initial velocity-error 1-sigma of the filter [m/s].
    initial_level_sigma : float
        Initial east/north misalignment 1-sigma after coarse alignment [rad].
    initial_heading_sigma : float
        Initial up misalignment 1-sigma after coarse alignment [rad].
    states : str
        Error-state model, one of :data:`STATE_MODELS`.
    markov_states : bool
        Append first-order Gauss-Markov bias states for the bias instability.
    first_stage : str
        One of :data:`FIRST_STAGES`: how the fine alignment starts. ``"coarse"``: analytic
        coarse alignment, then the linear filter throughout; ``"heading_free"``: the
        heading-free stage of :mod:`schedopt.headingfree` until its heading 1-sigma is
        small, then the linear filter; ``"auto"``: the heading-free stage where coarse
        alignment would leave the linear filter's small-angle domain
        (:func:`schedopt.validity.needs_heading_free`).
    """

    coarse_time: float = 60.0
    fine_time: float = 240.0
    measurement_rate: float = 1.0
    velocity_noise: float = 1e-3
    initial_velocity_sigma: float = 0.01
    initial_level_sigma: float = 1e-3
    initial_heading_sigma: float = 0.02
    states: str = "basic"
    markov_states: bool = False
    first_stage: str = "auto"

    def __post_init__(self):
        _positive("coarse_time", self.coarse_time)
        _positive("fine_time", self.fine_time)
        _positive("measurement_rate", self.measurement_rate)
        # An alignment is minutes to hours; a day bounds the memory of every time history.
        for n in ("coarse_time", "fine_time"):
            if getattr(self, n) > MAX_ALIGNMENT_TIME:
                raise SpecError(n, f"must be <= {MAX_ALIGNMENT_TIME:g} s (one day)")
        if self.measurement_rate > 1000.0:
            raise SpecError("measurement_rate", "must be <= 1000 Hz")
        _positive("velocity_noise", self.velocity_noise)
        _positive("initial_velocity_sigma", self.initial_velocity_sigma)
        _positive("initial_level_sigma", self.initial_level_sigma)
        _positive("initial_heading_sigma", self.initial_heading_sigma)
        if self.states not in STATE_MODELS:
            raise SpecError("states", f"must be one of {list(STATE_MODELS)}")
        if not isinstance(self.markov_states, bool):
            raise SpecError("markov_states", "must be true or false")
        if self.first_stage not in FIRST_STAGES:
            raise SpecError("first_stage", f"must be one of {list(FIRST_STAGES)}")


@dataclass(frozen=True, eq=False)
class Mechanism(_Frozen):
    """Rotation mechanism (indexing turntable or gimbals).

    Parameters
    ----------
    axes : tuple of str
        Gimbal axes available, a subset of :data:`GIMBAL_AXES`.
    max_rate : float
        Rate limit of every gimbal [rad/s].
    max_accel : float
        Acceleration limit of every gimbal [rad/s^2].
    ideal : bool
        Rotations are instantaneous (the limits are ignored), as the paper assumes.
    """

    axes: tuple = ("z",)
    max_rate: float = 0.17453292519943295
    max_accel: float = 0.17453292519943295
    ideal: bool = False

    def __post_init__(self):
        axes = tuple(self.axes)
        if not axes or any(a not in GIMBAL_AXES for a in axes) or len(set(axes)) != len(axes):
            raise SpecError("axes", f"must be distinct values from {list(GIMBAL_AXES)}")
        object.__setattr__(self, "axes", axes)
        _positive("max_rate", self.max_rate)
        _positive("max_accel", self.max_accel)
        if not isinstance(self.ideal, bool):
            raise SpecError("ideal", "must be true or false")

    def rotation_time(self, angle_change):
        """Duration of a rest-to-rest trapezoidal rotation [s].

        Parameters
        ----------
        angle_change : float
            Absolute angle change [rad].

        Returns
        -------
        float
            0 for an ideal mechanism or no change; else the time at ``max_accel`` up to
            ``max_rate`` and down again (a triangle when the rate limit is not reached) [s].
        """
        d = abs(float(angle_change))
        if self.ideal or d == 0.0:
            return 0.0
        w, a = self.max_rate, self.max_accel
        if d >= w * w / a:
            return d / w + w / a
        return 2.0 * np.sqrt(d / a)


@dataclass(frozen=True, eq=False)
class Family(_Frozen):
    """The family of schedules to design.

    Parameters
    ----------
    positions : int
        Number of positions N >= 1.
    min_dwell : float
        Minimum dwell at every position [s].
    angle_min, angle_max : float
        Bounds of every index angle [rad].
    first_angle : float or None
        Fixed angle of position 1 [rad] (None: free).
    axes : tuple of str
        Axes the designer may use for the rotations (subset of the mechanism's).
    """

    positions: int = 2
    min_dwell: float = 10.0
    angle_min: float = -2.0 * np.pi
    angle_max: float = 2.0 * np.pi
    first_angle: float | None = 0.0
    axes: tuple = ("z",)

    def __post_init__(self):
        if not isinstance(self.positions, (int, np.integer)) or isinstance(self.positions, bool) \
                or not 1 <= self.positions <= 32:
            raise SpecError("positions", "must be an integer from 1 to 32")
        _positive("min_dwell", self.min_dwell)
        if not (np.isfinite(self.angle_min) and np.isfinite(self.angle_max)) or self.angle_min >= self.angle_max:
            raise SpecError("angle_max", "angle bounds must be finite with angle_min < angle_max")
        if self.first_angle is not None and not self.angle_min <= self.first_angle <= self.angle_max:
            raise SpecError("first_angle", "must lie within [angle_min, angle_max]")
        axes = tuple(self.axes)
        if not axes or any(a not in GIMBAL_AXES for a in axes):
            raise SpecError("axes", f"must be values from {list(GIMBAL_AXES)}")
        object.__setattr__(self, "axes", axes)


@dataclass(frozen=True, eq=False)
class Objective(_Frozen):
    """What the designer optimises.

    Parameters
    ----------
    kind : str
        One of :data:`OBJECTIVES`.
    weights : tuple of (str, float)
        Weights of the terms of the ``weighted`` objective: keys of
        :data:`OBJECTIVE_TERMS` (``drift``, ``observability``, ``heading``,
        ``drift_estimation``) [-].
    heading_sigma_max : float or None
        Epsilon constraint on the predicted heading 1-sigma [rad].
    drift_residual_max : float or None
        Epsilon constraint on the horizontal drift residual [-].
    min_time : bool
        Design the shortest fine alignment (at most ``alignment.fine_time``) whose
        predicted heading 1-sigma meets ``heading_target``: the nominal one for
        ``heading`` (and for every kind that is not a heading kind), in every scenario
        for ``robust_heading``, on the mean over the scenarios for ``expected_heading``.
    heading_target : float or None
        Heading 1-sigma a minimum-time design must meet, and the target of the
        minimum time per plan in comparisons [rad].
    """

    kind: str = "drift"
    weights: tuple = (("drift", 1.0), ("heading", 1.0))
    heading_sigma_max: float | None = None
    drift_residual_max: float | None = None
    min_time: bool = False
    heading_target: float | None = None

    def __post_init__(self):
        if self.kind not in OBJECTIVES:
            raise SpecError("kind", f"must be one of {list(OBJECTIVES)}")
        w = tuple(sorted(dict(self.weights).items()))
        for k, v in w:
            if k not in OBJECTIVE_TERMS:
                raise SpecError("weights", f"keys must be among {', '.join(OBJECTIVE_TERMS)}")
            if not np.isfinite(v) or v < 0:
                raise SpecError("weights", "weights must be >= 0")
        object.__setattr__(self, "weights", w)
        if self.heading_sigma_max is not None:
            _positive("heading_sigma_max", self.heading_sigma_max)
        if self.drift_residual_max is not None:
            _positive("drift_residual_max", self.drift_residual_max, allow_zero=True)
        if not isinstance(self.min_time, (bool, np.bool_)):
            raise SpecError("min_time", "must be true or false")
        if self.heading_target is not None:
            _positive("heading_target", self.heading_target)
        if self.min_time and self.heading_target is None:
            raise SpecError("heading_target", "a minimum-time design needs a heading target")

    @property
    def heading_kind(self):
        """The heading objective a minimum-time design meets: ``kind`` when it is one of
        :data:`HEADING_OBJECTIVES`, else ``"heading"``."""
        return self.kind if self.kind in HEADING_OBJECTIVES else "heading"


@dataclass(frozen=True, eq=False)
class Solver(_Frozen):
    """Solver options.

    Parameters
    ----------
    starts : int
        Number of IPOPT starts (seeded) [-].
    seed : int
        Seed of the start generator [-].
    max_iter : int
        IPOPT iteration limit [-].
    tol : float
        IPOPT tolerance [-].
    grid_step : float
        Angle step of the convex allocation grid [rad].
    """

    starts: int = 8
    seed: int = 0
    max_iter: int = 500
    tol: float = 1e-10
    grid_step: float = 0.2617993877991494

    def __post_init__(self):
        for n, top in (("starts", 10_000), ("max_iter", 1_000_000)):
            v = getattr(self, n)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 1 <= v <= top:
                raise SpecError(n, f"must be an integer from 1 to {top}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**63:
            raise SpecError("seed", "must be an integer from 0 to 2**63 - 1")
        _positive("tol", self.tol)
        _positive("grid_step", self.grid_step)


@dataclass(frozen=True, eq=False)
class ReferencePlan(_Frozen):
    """A fixed schedule given in the problem file.

    Parameters
    ----------
    angles : tuple of float
        Index angle of every position [rad].
    dwells : tuple of float
        Dwell at every position [s].
    axes : tuple of str
        Gimbal axis set by every position.
    name : str
        Label of the plan (``"reference"`` when the file gives none).
    """

    angles: tuple
    dwells: tuple
    axes: tuple
    name: str = "reference"

    def __post_init__(self):
        n = len(self.angles)
        if n < 1:
            raise SpecError("angles_deg", "needs at least one position")
        if len(self.dwells) != n:
            raise SpecError("dwells_s", f"needs {n} values, one per angle")
        if len(self.axes) != n:
            raise SpecError("axes", f"needs {n} values, one per angle")
        for d in self.dwells:
            _positive("dwells_s", d)
        for a in self.axes:
            if a not in GIMBAL_AXES:
                raise SpecError("axes", f"values must be from {list(GIMBAL_AXES)}")
        object.__setattr__(self, "angles", tuple(float(a) for a in self.angles))
        object.__setattr__(self, "dwells", tuple(float(d) for d in self.dwells))
        object.__setattr__(self, "axes", tuple(self.axes))
        if not isinstance(self.name, str) or not self.name:
            raise SpecError("name", "must be a non-empty string")


#: What disturbs the simulated zero-velocity measurement: the filter's own assumption
#: (white noise of ``filter.velocity_noise``), nothing (a quiet base), or white noise of a
#: stated level.
MEASUREMENT_MODES = ("filter", "none", "white")


def _vec3_any(key, value):
    v = np.array(value, dtype=float).reshape(-1)
    if v.size == 1:
        v = np.repeat(v, 3)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SpecError(key, "expected a finite number or a list of 3 finite numbers")
    v.setflags(write=False)
    return v


@dataclass(frozen=True, eq=False)
class Oscillation(_Frozen):
    """Sinusoidal motion per axis: ``a_i sin(2 pi t / T_i + p_i)``.

    Parameters
    ----------
    amplitude : array_like, shape (3,)
        Amplitude per axis [rad] (angular sway about body x, y, z) or [m] (linear
        displacement along E, N, U).
    period : array_like, shape (3,)
        Period per axis [s].
    phase : array_like, shape (3,)
        Phase at the start of the coarse alignment [rad].
    """

    amplitude: np.ndarray
    period: np.ndarray = field(default_factory=lambda: np.full(3, 10.0))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "amplitude", _vec3("amplitude", self.amplitude))
        object.__setattr__(self, "period", _vec3("period", self.period))
        object.__setattr__(self, "phase", _vec3_any("phase", self.phase))
        if np.any(self.period <= 0):
            raise SpecError("period", "must be > 0")

    @property
    def active(self):
        """True if any axis moves."""
        return bool(np.any(self.amplitude > 0))


@dataclass(frozen=True, eq=False)
class Truth(_Frozen):
    """The simulated world where it differs from what the filter assumes.

    Parameters
    ----------
    gyro, accel : SensorErrors
        The IMU's true error model (1-sigma values the simulator draws from).
    gyro_bias_value, accel_bias_value : array_like (3,) or None
        Fixed constant bias of every run (signed) [rad/s], [m/s^2]; None: drawn per run
        from the 1-sigma of ``gyro.bias`` / ``accel.bias``.
    measurement : str
        One of :data:`MEASUREMENT_MODES`.
    measurement_noise : float
        1-sigma of the white disturbance of each zero-velocity measurement with
        ``measurement = "white"`` [m/s].
    sway : Oscillation or None
        Angular sway of the base about the body axes [rad].
    vibration : Oscillation or None
        Linear vibration of the base along E, N, U [m].
    """

    gyro: SensorErrors
    accel: SensorErrors
    gyro_bias_value: np.ndarray | None = None
    accel_bias_value: np.ndarray | None = None
    measurement: str = "filter"
    measurement_noise: float = 0.0
    sway: Oscillation | None = None
    vibration: Oscillation | None = None

    def __post_init__(self):
        for n in ("gyro_bias_value", "accel_bias_value"):
            v = getattr(self, n)
            if v is not None:
                object.__setattr__(self, n, _vec3_any(n, v))
        if self.measurement not in MEASUREMENT_MODES:
            raise SpecError("measurement", f"must be one of {list(MEASUREMENT_MODES)}")
        _positive("measurement_noise", self.measurement_noise, allow_zero=True)
        if self.measurement == "white" and self.measurement_noise <= 0:
            raise SpecError("measurement_noise", "measurement = \"white\" needs a level > 0")

    @property
    def base_motion(self):
        """True if the base sways or vibrates."""
        return bool((self.sway is not None and self.sway.active)
                    or (self.vibration is not None and self.vibration.active))


#: Sampling rules of an uncertainty set: every corner of the box, a seeded Latin
#: hypercube, or the scenarios given.
SAMPLING_RULES = ("vertices", "latin_hypercube", "scenarios")


@dataclass(frozen=True, eq=False)
class Uncertainty(_Frozen):
    """Parameters the user does not know, as ranges or lists, and how to sample them.

    Parameters
    ----------
    ranges : tuple of (str, float, float)
        ``(problem key, low, high)`` [engineering unit of the key, its name's suffix].
    lists : tuple of (str, tuple of float)
        ``(problem key, values)`` [engineering unit of the key, its name's suffix].
    scenarios : tuple of (str, tuple of (str, float))
        Named scenarios ``(name, ((key, value), ...))`` for ``sampling = "scenarios"``, values
        [engineering unit of each key].
    sampling : str
        One of :data:`SAMPLING_RULES`.
    samples : int
        Number of Latin-hypercube samples.
    seed : int
        Seed of the Latin hypercube.
    """

    ranges: tuple = ()
    lists: tuple = ()
    scenarios: tuple = ()
    sampling: str = "vertices"
    samples: int = 16
    seed: int = 0

    def __post_init__(self):
        if self.sampling not in SAMPLING_RULES:
            raise SpecError("sampling", f"must be one of {list(SAMPLING_RULES)}")
        if self.sampling == "scenarios" and not self.scenarios:
            raise SpecError("scenarios", "sampling = \"scenarios\" needs at least one [[uncertainty.scenarios]]")
        if self.sampling != "scenarios" and not (self.ranges or self.lists):
            raise SpecError("ranges", "give at least one range or list to sample")
        for key, lo, hi in self.ranges:
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
                raise SpecError("ranges", f"{key}: needs min <= max")
        if not isinstance(self.samples, (int, np.integer)) or isinstance(self.samples, bool) \
                or not 1 <= self.samples <= 4096:
            raise SpecError("samples", "must be an integer from 1 to 4096")

    @property
    def keys(self):
        """Problem keys that vary, in file order."""
        return tuple(k for k, *_ in self.ranges) + tuple(k for k, _ in self.lists)


@dataclass(frozen=True, eq=False)
class Problem(_Frozen):
    """A complete schedule-design problem.

    Parameters
    ----------
    name : str
        Short name.
    site, imu, attitude, alignment, mechanism, family, objective, solver
        The sub-specifications.
    reference : ReferencePlan or None
        Plan evaluated by commands when no schedule is given.
    description : str
        Free text.
    source : str
        File the problem was read from ('' when built in code).
    truth : Truth or None
        The simulated world where it differs from the filter's model (None: the world is
        the filter's model, see :attr:`world`).
    uncertainty : Uncertainty or None
        Parameters the user does not know (robust designs, regret, sensitivities).
    data : schedopt.recording.Description or None
        Layout of recorded IMU files aligned with this problem (the ``[data]`` table,
        ``schedopt align``).
    assumed : tuple of str
        Problem keys whose values the problem's source does not give (``[problem]
        assumed``); outputs built on the problem name them.
    """

    name: str
    site: Site
    imu: Imu
    attitude: Attitude = field(default_factory=Attitude)
    alignment: Alignment = field(default_factory=Alignment)
    mechanism: Mechanism = field(default_factory=Mechanism)
    family: Family = field(default_factory=Family)
    objective: Objective = field(default_factory=Objective)
    solver: Solver = field(default_factory=Solver)
    reference: ReferencePlan | None = None
    description: str = ""
    source: str = ""
    truth: Truth | None = None
    uncertainty: Uncertainty | None = None
    data: object = None
    assumed: tuple = ()

    @property
    def world(self):
        """The simulated world: :attr:`truth`, or the filter's own model when none is given
        (the IMU of ``imu``, drawn per run, and white measurement noise of
        ``filter.velocity_noise``)."""
        if self.truth is not None:
            return self.truth
        return Truth(gyro=self.imu.gyro, accel=self.imu.accel)

    @property
    def world_differs(self):
        """True when the simulated world is not the filter's model (predictions and Monte Carlo
        results then answer different questions)."""
        t = self.truth
        if t is None:
            return False
        return bool(t.gyro != self.imu.gyro or t.accel != self.imu.accel or t.gyro_bias_value is not None
                    or t.accel_bias_value is not None or t.measurement != "filter" or t.base_motion)

    def __post_init__(self):
        if self.alignment.measurement_rate > self.imu.sample_rate:
            raise SpecError("filter.measurement_rate_hz",
                            f"the filter cannot update faster than the IMU samples "
                            f"(imu.sample_rate_hz = {self.imu.sample_rate:g})")
        for a in self.family.axes:
            if a not in self.mechanism.axes:
                raise SpecError("family.axes", f"axis {a!r} is not on the mechanism (mechanism.axes = {list(self.mechanism.axes)})")
        if self.reference is not None:
            for a in self.reference.axes:
                if a not in self.mechanism.axes:
                    raise SpecError("reference.axes", f"axis {a!r} is not on the mechanism (mechanism.axes = {list(self.mechanism.axes)})")
