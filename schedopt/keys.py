"""The table of problem-file keys: one row per key, the one place a key is defined.

Every key of a problem file is a :class:`Key`: its table and name, the kind of value,
its engineering unit and the factor to SI, a label for figures, the physical range it
must lie in, and the specification field it fills. The parser
(:mod:`schedopt.problem`), ``schedopt check`` and reports (:func:`schedopt.problem.describe`),
study files (unit and label of a swept key) and the README's problem-file reference are
all driven by :data:`KEYS`, so that a new parameter is one edit here.

Ranges are physical, not numerical: values outside them describe no instrument, site or
alignment this model can speak for (a gyro bias of 1e20 deg/h, a zero-velocity noise of
1e-300 m/s), and are refused with the file, the key and the range. Values inside a range
can still leave the linearised model's domain (a 30 deg heading prior, a latitude of
89.9 deg); :mod:`schedopt.validity` warns about those.
"""

from dataclasses import dataclass

from . import units
from .spec import FIRST_STAGES, GIMBAL_AXES, OBJECTIVE_TERMS, OBJECTIVES, STATE_MODELS

#: Kinds of value: a number, a number or 3 / 6 numbers (per axis), an integer, a boolean,
#: a string, a list of distinct gimbal axes, a list of gimbal axes (one per position), a
#: list of numbers, a table of weights, a table of uncertain problem keys, an array of
#: scenario tables, a list of problem keys.
KINDS = ("num", "vec3", "vec6", "int", "bool", "str", "axes", "axes_seq", "numlist", "weights", "ranges",
         "scenarios", "keylist")

_BASE_TEXT = {"num": "a number", "vec3": "a number or a list of 3 numbers",
              "vec6": "a number or a list of 6 numbers", "int": "an integer", "bool": "true or false",
              "str": "a string", "axes": "a list of distinct gimbal axes", "axes_seq": "a list of gimbal axes",
              "numlist": "a list of numbers", "weights": "a table of weights", "ranges": "a table",
              "scenarios": "an array of tables", "keylist": "a list of problem keys"}


def _g(x):
    return f"{x:g}"


@dataclass(frozen=True)
class Key:
    """One key of a problem file.

    Parameters
    ----------
    table : str
        Table of the file, e.g. ``"imu.gyro"``.
    name : str
        Key name, its engineering unit in the suffix, e.g. ``"bias_dph"``.
    kind : str
        One of :data:`KINDS`.
    field : str or None
        Dotted specification field the key fills, e.g. ``"imu.gyro.bias"``
        (:class:`schedopt.spec.Problem` attributes); None for keys the parser handles
        itself (``family.first_angle_free``).
    unit : str
        Engineering unit shown to people, e.g. ``"deg/h"`` (``""``: dimensionless).
    factor : float
        SI value of one engineering unit [SI unit per engineering unit]: ``si = value * factor``.
    label : str
        Short description with unit, for figures and tables.
    lo, hi : float or None
        Physical range [engineering unit of the key, ``unit``] (None: unbounded on that side).
    lo_open, hi_open : bool
        The bound itself is excluded.
    choices : tuple of str
        Allowed values of a string key.
    required : bool
        The file must give it.
    note : str
        Extra words on what is allowed (appended to the range).
    nonzero_lo : float or None
        Smallest value other than 0 [engineering unit of the key, ``unit``] (a key where 0
        switches the effect off, and values far below any instrument's would overflow the
        arithmetic).
    """

    table: str
    name: str
    kind: str
    field: str | None = None
    unit: str = ""
    factor: float = 1.0
    label: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    required: bool = False
    note: str = ""
    nonzero_lo: float | None = None

    @property
    def path(self):
        """``table.name``, the key as error messages and study files name it."""
        return f"{self.table}.{self.name}"

    def range_text(self):
        """The range in words, e.g. ``"from 0 to 3600"`` or ``"> 0 and <= 86400"`` (``""`` if none).

        Returns
        -------
        str
            The bounds ``lo``, ``hi`` in engineering units, open or closed; ``""`` when both
            are None.
        """
        lo, hi = self.lo, self.hi
        if lo is None and hi is None:
            return ""
        if lo is not None and hi is not None:
            if not self.lo_open and not self.hi_open:
                return f"from {_g(lo)} to {_g(hi)}"
            if self.lo_open and self.hi_open:
                return f"with {_g(lo)} < value < {_g(hi)}"
        parts = []
        if lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {_g(lo)}")
        if hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {_g(hi)}")
        return " and ".join(parts)

    @property
    def allowed(self):
        """What the key accepts, in words (used in error messages and the README)."""
        if self.choices:
            text = "one of " + ", ".join(repr(c) if self.kind == "str" else str(c) for c in self.choices)
        else:
            text = _BASE_TEXT[self.kind]
            rng = self.range_text()
            if rng:
                each = " each" if self.kind in ("vec3", "vec6", "numlist", "weights") else ""
                text += f"{each} {rng}"
            if self.unit:
                text += f" [{self.unit}]"
        if self.nonzero_lo is not None:
            text += f", 0 or >= {_g(self.nonzero_lo)}"
        if self.note:
            text += f" ({self.note})"
        return text

    def out_of_range(self, value):
        """Why a number (engineering units) is outside the range, or None if inside.

        Parameters
        ----------
        value : float
            Value [engineering unit of the key, :attr:`unit`].

        Returns
        -------
        str or None
            A phrase such as ``"5 is above the physical range"``, or None if ``value`` is
            within ``lo``, ``hi`` and not below ``nonzero_lo`` unless 0.
        """
        v = float(value)
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            return f"{_g(v)} is below the physical range"
        if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
            return f"{_g(v)} is above the physical range"
        if self.nonzero_lo is not None and 0.0 < abs(v) < self.nonzero_lo:
            return f"{_g(v)} is neither 0 nor >= {_g(self.nonzero_lo)}"
        return None


def _sensor(table, prefix, bias, noise, instability, quantum, unit_bias, unit_noise, quantum_unit,
            bias_hi, noise_hi, quantum_hi, field_root="imu", required=True, quantum_lo=None):
    """Keys of a sensor triad (gyroscopes or accelerometers)."""
    f = f"{field_root}.{prefix}"
    who = "gyro" if prefix == "gyro" else "accelerometer"
    if field_root == "truth":
        who = "true " + who
    return [
        Key(table, bias[0], "vec3", f"{f}.bias", unit_bias, bias[1], f"{who} bias [{unit_bias}]", 0, bias_hi,
            required=required, note="1-sigma per axis, drawn per run" + (
                "" if field_root == "truth" else "; 0: known to be absent, not estimated")),
        Key(table, noise[0], "num", f"{f}.noise", unit_noise, noise[1], f"{who} white noise [{unit_noise}]",
            0, noise_hi, note="root PSD"),
        Key(table, instability[0], "vec3", f"{f}.bias_instability", unit_bias, instability[1],
            f"{who} bias instability [{unit_bias}]", 0, bias_hi, note="1-sigma of a first-order Gauss-Markov bias"),
        Key(table, "bias_instability_tau_s", "num", f"{f}.bias_instability_tau", "s", 1.0,
            f"{who} bias instability correlation time [s]", 0.01, 1e6),
        Key(table, "scale_factor_ppm", "vec3", f"{f}.scale_factor", "ppm", units.PPM,
            f"{who} scale-factor error [ppm]", 0, 1e4, note="1-sigma per axis"),
        Key(table, "misalignment_arcsec", "vec6", f"{f}.misalignment", "arcsec", units.ARCSEC,
            f"{who} misalignment [arcsec]", 0, 3600, note="1-sigma, order xy xz yx yz zx zy"),
        Key(table, quantum[0], "num", f"{f}.quantization", quantum_unit, quantum[1],
            f"{who} output quantum [{quantum_unit}]", 0, quantum_hi, note="0: none",
            nonzero_lo=quantum_lo),
    ]


#: Tables of a problem file, in file order, with what they hold.
TABLES = {
    "problem": "name and description",
    "site": "static base location",
    "imu": "IMU output rate",
    "imu.gyro": "gyroscope triad errors",
    "imu.accel": "accelerometer triad errors",
    "attitude": "body attitude on the static base",
    "alignment": "coarse and fine alignment times",
    "filter": "fine-alignment Kalman filter settings",
    "mechanism": "rotation mechanism (turntable or gimbals)",
    "family": "the family of schedules to design",
    "reference": "a fixed plan evaluated when no schedule is given",
    "objective": "what the designer optimises",
    "solver": "designer options",
    "truth": "the simulated world where it differs from the filter's model (absent: the same)",
    "truth.imu.gyro": "the true gyros (keys not given: as [imu.gyro])",
    "truth.imu.accel": "the true accelerometers (keys not given: as [imu.accel])",
    "truth.sway": "angular sway of the base about the body axes x, y, z",
    "truth.vibration": "linear vibration of the base along E, N, U",
    "uncertainty": "parameters not known: ranges, lists or scenarios, and how to sample them",
}

#: Problem keys an ``[uncertainty]`` section may vary.
UNCERTAIN_KEYS = ("imu.gyro.bias_dph", "imu.gyro.arw_dpsh", "imu.gyro.bias_instability_dph",
                  "imu.gyro.scale_factor_ppm", "imu.accel.bias_ug", "imu.accel.vrw_ugpshz",
                  "imu.accel.bias_instability_ug", "imu.accel.scale_factor_ppm", "filter.velocity_noise_mps",
                  "site.latitude_deg", "attitude.pitch_deg", "attitude.roll_deg", "attitude.heading_deg")


def _oscillation(table, what, unit, factor, hi, axes):
    return [
        Key(table, f"amplitude_{'deg' if unit == 'deg' else 'mm'}", "vec3", f"truth.{what}.amplitude", unit, factor,
            f"{what} amplitude [{unit}]", 0, hi, note=f"per axis {axes}", required=True),
        Key(table, "period_s", "vec3", f"truth.{what}.period", "s", 1.0, f"{what} period [s]", 0.02, 3600,
            note=f"per axis {axes}"),
        Key(table, "phase_deg", "vec3", f"truth.{what}.phase", "deg", units.DEG, f"{what} phase [deg]", -360, 360,
            note="at the start of the coarse alignment"),
    ]

#: Every key of a problem file.
KEYS = tuple([
    Key("problem", "name", "str", "name", label="problem name"),
    Key("problem", "description", "str", "description", label="description"),
    Key("problem", "assumed", "keylist", "assumed", label="values assumed, not given by the source",
        note="keys whose values the problem's source does not give (e.g. \"imu.gyro.arw_dpsh\"); every "
             "prediction shown with this problem names them"),
    Key("site", "latitude_deg", "num", "site.latitude", "deg", units.DEG, "latitude [deg]", -90, 90, True, True,
        required=True),
    Key("site", "height_m", "num", "site.height", "m", 1.0, "height [m]", -10000, 100000, True, True),
    Key("imu", "sample_rate_hz", "num", "imu.sample_rate", "Hz", 1.0, "IMU sample rate [Hz]", 1, 10000),
    *_sensor("imu.gyro", "gyro", ("bias_dph", units.DPH), ("arw_dpsh", units.DPSH),
             ("bias_instability_dph", units.DPH), ("quantization_arcsec", units.ARCSEC),
             "deg/h", "deg/sqrt(h)", "arcsec", bias_hi=3600, noise_hi=10, quantum_hi=100, quantum_lo=1e-6),
    *_sensor("imu.accel", "accel", ("bias_ug", units.UG), ("vrw_ugpshz", units.UGPSHZ),
             ("bias_instability_ug", units.UG), ("quantization_mps", 1.0),
             "ug", "ug/sqrt(Hz)", "m/s", bias_hi=1e5, noise_hi=1e4, quantum_hi=0.1, quantum_lo=1e-9),
    Key("attitude", "pitch_deg", "num", "attitude.pitch", "deg", units.DEG, "pitch [deg]", -90, 90, True, True),
    Key("attitude", "roll_deg", "num", "attitude.roll", "deg", units.DEG, "roll [deg]", -180, 180),
    Key("attitude", "heading_deg", "num", "attitude.heading", "deg", units.DEG, "heading [deg]", -360, 360,
        note="clockwise from north"),
    Key("alignment", "coarse_s", "num", "alignment.coarse_time", "s", 1.0, "coarse alignment time [s]", 1, 86400),
    Key("alignment", "fine_s", "num", "alignment.fine_time", "s", 1.0, "fine alignment time [s]", 1, 86400),
    Key("filter", "measurement_rate_hz", "num", "alignment.measurement_rate", "Hz", 1.0,
        "measurement rate [Hz]", 0.001, 1000, note="and <= imu.sample_rate_hz"),
    Key("filter", "velocity_noise_mps", "num", "alignment.velocity_noise", "m/s", 1.0,
        "zero-velocity measurement noise [m/s]", 1e-6, 10, note="1-sigma per update"),
    Key("filter", "initial_velocity_sigma_mps", "num", "alignment.initial_velocity_sigma", "m/s", 1.0,
        "initial velocity 1-sigma [m/s]", 1e-6, 100),
    Key("filter", "initial_level_sigma_arcsec", "num", "alignment.initial_level_sigma", "arcsec", units.ARCSEC,
        "initial level 1-sigma [arcsec]", 0.01, 36000),
    Key("filter", "initial_heading_sigma_deg", "num", "alignment.initial_heading_sigma", "deg", units.DEG,
        "initial heading 1-sigma [deg]", 1e-4, 180),
    Key("filter", "states", "str", "alignment.states", label="error-state model", choices=STATE_MODELS),
    Key("filter", "markov_states", "bool", "alignment.markov_states", label="Gauss-Markov bias states",
        note="append first-order Gauss-Markov bias states for the bias instability"),
    Key("filter", "first_stage", "str", "alignment.first_stage", label="first stage of the fine alignment",
        choices=FIRST_STAGES, note="coarse: analytic coarse alignment; heading_free: a stage that converges from "
                                    "any heading; auto: heading_free where coarse alignment leaves the small-angle "
                                    "domain"),
    Key("mechanism", "axes", "axes", "mechanism.axes", label="gimbal axes", note=f"from {list(GIMBAL_AXES)}"),
    Key("mechanism", "max_rate_dps", "num", "mechanism.max_rate", "deg/s", units.DPS, "rotation rate limit [deg/s]",
        0.01, 3600),
    Key("mechanism", "max_accel_dps2", "num", "mechanism.max_accel", "deg/s^2", units.DPS2,
        "rotation acceleration limit [deg/s^2]", 0.01, 36000),
    Key("mechanism", "ideal", "bool", "mechanism.ideal", label="instantaneous rotations"),
    Key("family", "positions", "int", "family.positions", label="positions N", lo=1, hi=32),
    Key("family", "min_dwell_s", "num", "family.min_dwell", "s", 1.0, "minimum dwell [s]", 0.1, 86400),
    Key("family", "angle_min_deg", "num", "family.angle_min", "deg", units.DEG, "lowest index angle [deg]",
        -3600, 3600),
    Key("family", "angle_max_deg", "num", "family.angle_max", "deg", units.DEG, "highest index angle [deg]",
        -3600, 3600),
    Key("family", "first_angle_deg", "num", "family.first_angle", "deg", units.DEG, "first index angle [deg]",
        -3600, 3600, note="within the angle bounds"),
    Key("family", "first_angle_free", "bool", None, label="first angle free"),
    Key("family", "axes", "axes", "family.axes", label="design axes", note="on the mechanism; default its axes"),
    Key("reference", "angles_deg", "numlist", "reference.angles", "deg", units.DEG, "reference index angles [deg]",
        -3600, 3600, required=True),
    Key("reference", "dwells_s", "numlist", "reference.dwells", "s", 1.0, "reference dwells [s]", 0, 86400,
        lo_open=True, required=True),
    Key("reference", "axes", "axes_seq", "reference.axes", label="reference axes", note="one per angle"),
    Key("reference", "name", "str", "reference.name", label="reference plan name"),
    Key("objective", "kind", "str", "objective.kind", label="objective", choices=OBJECTIVES),
    Key("objective", "weights", "weights", "objective.weights", label="objective weights", lo=0, hi=1e6,
        note="keys: the objective terms " + ", ".join(OBJECTIVE_TERMS)),
    Key("objective", "heading_sigma_max_arcsec", "num", "objective.heading_sigma_max", "arcsec", units.ARCSEC,
        "heading 1-sigma limit [arcsec]", 0, 1e7, lo_open=True),
    Key("objective", "drift_residual_max", "num", "objective.drift_residual_max", "", 1.0,
        "drift residual limit [-]", 0, 10),
    Key("objective", "min_time", "bool", "objective.min_time", label="minimum-time design",
        note="the shortest fine alignment, at most alignment.fine_s, whose heading 1-sigma meets "
             "heading_target_arcsec: nominal, in every scenario (robust_heading) or on their mean "
             "(expected_heading)"),
    Key("objective", "heading_target_arcsec", "num", "objective.heading_target", "arcsec", units.ARCSEC,
        "heading 1-sigma target [arcsec]", 0, 1e7, lo_open=True,
        note="of a minimum-time design, and of the minimum time per plan in comparisons"),
    Key("solver", "starts", "int", "solver.starts", label="seeded IPOPT starts", lo=1, hi=10000),
    Key("solver", "seed", "int", "solver.seed", label="seed", lo=0, hi=2**63 - 1),
    Key("solver", "max_iter", "int", "solver.max_iter", label="IPOPT iteration limit", lo=1, hi=1000000),
    Key("solver", "tol", "num", "solver.tol", label="IPOPT tolerance", lo=1e-14, hi=1e-2),
    Key("solver", "grid_step_deg", "num", "solver.grid_step", "deg", units.DEG, "convex grid step [deg]", 0.5, 120),
    Key("truth", "measurement", "str", "truth.measurement", label="zero-velocity measurement disturbance",
        choices=("filter", "none", "white"),
        note="filter: white noise of filter.velocity_noise_mps; none: a quiet base; white: of measurement_noise_mps"),
    Key("truth", "measurement_noise_mps", "num", "truth.measurement_noise", "m/s", 1.0,
        "true measurement noise [m/s]", 0, 10, note="1-sigma per update, with measurement = \"white\""),
    *_sensor("truth.imu.gyro", "gyro", ("bias_dph", units.DPH), ("arw_dpsh", units.DPSH),
             ("bias_instability_dph", units.DPH), ("quantization_arcsec", units.ARCSEC),
             "deg/h", "deg/sqrt(h)", "arcsec", bias_hi=3600, noise_hi=10, quantum_hi=100, quantum_lo=1e-6,
             field_root="truth",
             required=False),
    Key("truth.imu.gyro", "bias_value_dph", "vec3", "truth.gyro_bias_value", "deg/h", units.DPH,
        "fixed true gyro bias [deg/h]", -3600, 3600, note="signed, the same every run instead of drawn"),
    *_sensor("truth.imu.accel", "accel", ("bias_ug", units.UG), ("vrw_ugpshz", units.UGPSHZ),
             ("bias_instability_ug", units.UG), ("quantization_mps", 1.0),
             "ug", "ug/sqrt(Hz)", "m/s", bias_hi=1e5, noise_hi=1e4, quantum_hi=0.1, quantum_lo=1e-9,
             field_root="truth",
             required=False),
    Key("truth.imu.accel", "bias_value_ug", "vec3", "truth.accel_bias_value", "ug", units.UG,
        "fixed true accelerometer bias [ug]", -1e5, 1e5, note="signed, the same every run instead of drawn"),
    *_oscillation("truth.sway", "sway", "deg", units.DEG, 10, "x, y, z (body)"),
    *_oscillation("truth.vibration", "vibration", "mm", 1e-3, 1000, "E, N, U"),
    Key("uncertainty", "sampling", "str", "uncertainty.sampling", label="sampling rule",
        choices=("vertices", "latin_hypercube", "scenarios")),
    Key("uncertainty", "samples", "int", "uncertainty.samples", label="Latin-hypercube samples", lo=1, hi=4096),
    Key("uncertainty", "seed", "int", "uncertainty.seed", label="Latin-hypercube seed", lo=0, hi=2**63 - 1),
    Key("uncertainty", "ranges", "ranges", None, label="uncertain parameters",
        note="a table of problem keys, each {min, max} or a list of values; keys: " + ", ".join(UNCERTAIN_KEYS)),
    Key("uncertainty", "scenarios", "scenarios", None, label="scenarios",
        note="[[uncertainty.scenarios]] tables of those keys, with an optional name"),
])

#: ``{"table.name": Key}``.
BY_PATH = {k.path: k for k in KEYS}
#: Tables a file may leave out even when they hold required keys (those keys are then
#: required only when the table is there).
OPTIONAL_TABLES = ("reference", "truth.sway", "truth.vibration")


def table_keys(table):
    """The keys of one table, in table order.

    Parameters
    ----------
    table : str
        Table name, e.g. ``"imu.gyro"``.

    Returns
    -------
    list of Key
        Empty for an unknown table.
    """
    return [k for k in KEYS if k.table == table]


def key(path):
    """The :class:`Key` of a dotted path, e.g. ``"site.latitude_deg"`` (KeyError if unknown).

    Parameters
    ----------
    path : str

    Returns
    -------
    Key

    Raises
    ------
    KeyError
        If no key has that path.
    """
    return BY_PATH[path]


def by_field(field):
    """The :class:`Key` that fills a specification field (None if no key does).

    Parameters
    ----------
    field : str
        Dotted field, e.g. ``"site.latitude"``.

    Returns
    -------
    Key or None
    """
    for k in KEYS:
        if k.field == field:
            return k
    return None


def write_readme_reference(path):
    """Replace the generated key reference of a README (between ``<!-- keys -->`` markers).

    Parameters
    ----------
    path : str or Path
        README file, rewritten in place (UTF-8) with :func:`reference_markdown` between
        the ``<!-- keys -->`` and ``<!-- /keys -->`` lines.
    """
    import re
    from pathlib import Path
    text = Path(path).read_text(encoding="utf-8")
    new = re.sub(r"<!-- keys -->\n.*?\n<!-- /keys -->",
                 lambda m: "<!-- keys -->\n" + reference_markdown() + "\n<!-- /keys -->", text, flags=re.S)
    Path(path).write_text(new, encoding="utf-8")


def reference_markdown():
    """The problem-file reference as a Markdown table (the README's copy is checked against it).

    Returns
    -------
    str
        One row per key of :data:`KEYS`: path, what is allowed, meaning.
    """
    lines = ["| key | allowed | meaning |", "|---|---|---|"]
    for k in KEYS:
        label = k.label.split(" [")[0] if k.label else ""
        req = " (required)" if k.required else ""
        lines.append(f"| `{k.path}` | {k.allowed} | {label}{req} |")
    return "\n".join(lines)
