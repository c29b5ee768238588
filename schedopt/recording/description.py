"""Data description: what a recorded IMU file holds and how to read it.

A :class:`Description` is a frozen, validated record of a file's layout: its format,
whether it holds increments or rates, their units, the columns, the time column, the
axis frame of the file and the Euler convention of any attitude in it. Readers use it
to convert the file to schedopt's terms (SI, IMU frame x right, y forward, z up,
increments over each sample interval, time at the end of the interval); writers use
the same description to write a file in that layout.

Keys of a ``[data]`` table (or of CLI flags that build one)
-----------------------------------------------------------
Values are engineering units, as in the problem files. :func:`description_from_dict`
validates a mapping of these keys; unknown keys and bad values raise
:class:`schedopt.problem.ProblemError` naming the source, the key (``data.<key>``) and
what is allowed.

``preset``
    ``"psins"`` (a PSINS MAT file: ``imu = [dtheta_xyz dv_xyz t]``, rad and m/s,
    right-forward-up axes, time at the end of each interval, attitude ``[pitch roll
    yaw]`` with yaw counter-clockwise from north) or ``"schedopt"`` (the layout the
    writers use by default for ``format``). Keys given beside ``preset`` override it.
``format``
    ``"psins-mat"``, ``"csv"``, ``"npz"`` or ``"hdf5"``. Required unless ``preset`` implies it.
``kind``
    ``"increments"`` (angle and velocity increments over each sample interval) or
    ``"rates"`` (angular rate and specific force).
``gyro_unit``
    Increments: ``rad``, ``mrad``, ``urad``, ``deg``, ``arcsec``.
    Rates: ``rad/s``, ``mrad/s``, ``deg/s``, ``deg/h``.
``accel_unit``
    Increments: ``m/s``, ``mm/s``. Specific force: ``m/s^2``, ``mm/s^2``, ``g``, ``mg``,
    ``ug`` (``g`` is standard gravity 9.80665 m/s^2, as IMU data sheets use it).
``gyro_columns``, ``accel_columns``
    Three column names (CSV header names, or names of 1-D arrays in NPZ/HDF5) or three
    0-based column indices into ``dataset`` (a CSV's fields, or the 2-D table of an
    NPZ/HDF5/MAT file); for NPZ/HDF5 also one name of an ``(N, 3)`` array. Order x, y, z
    of the file's axes.
``time_column``
    Name or index of the time column, or ``"none"`` (then ``sample_interval_s`` is
    required and sample ``k`` ends at ``start_time_s + (k + 1) * sample_interval_s``).
``time_unit``
    ``s``, ``ms``, ``us``, ``ns``.
``time_stamp``
    Where in its interval a sample's time stamp lies: ``"end"`` (PSINS, schedopt),
    ``"start"`` or ``"mid"``. Start and mid stamps are moved to the end by the nominal
    interval (or half of it).
``sample_interval_s``
    Sample interval [s]. Optional with a time column (then the median step of the time
    column is used, and a given value must agree with it within ``time_tolerance``).
``start_time_s``
    Start of the first interval when there is no time column [s] (default 0).
``axes``
    Where the file's x, y and z axes point in schedopt's IMU frame, one letter each:
    ``r``/``l`` right/left, ``f``/``b`` forward/back, ``u``/``d`` up/down. ``"rfu"`` is
    schedopt's own frame (and PSINS's); ``"frd"`` a forward-right-down IMU, ``"flu"``
    forward-left-up. Only right-handed frames are accepted.
``euler``
    Convention of attitude angles stored in the file: ``"psins"`` (``[pitch roll yaw]``,
    rotation order yaw-pitch-roll, yaw counter-clockwise from north: heading = 360 deg -
    yaw) or ``"schedopt"`` (``[pitch roll heading]``, heading clockwise from north).
``integration``
    How rates become increments: ``"rectangle"`` (default: a rate sample is the mean
    over its interval, ``increment_k = rate_k * (t_k - t_{k-1})``, the first interval
    being the nominal one) or ``"trapezoid"`` (rate samples are instantaneous values at
    their time stamps, ``increment_k = (rate_{k-1} + rate_k) / 2 * (t_k - t_{k-1})``; the
    first sample then starts the record and yields no increment). Writers write rates
    as interval means only.
``dataset``
    Name of the 2-D table that column indices address (NPZ, HDF5, MAT; PSINS: ``imu``).
``gimbal_column``, ``gimbal_unit``, ``gimbal_axis``
    Optional turntable log: the column of the gimbal angle at each time stamp, its unit
    (``deg``, ``rad``) and the gimbal that turns (``z``, ``x``, ``y``).
``delimiter``, ``header``, ``comment``
    CSV only: field separator (one character, default ``,``; a space means any run of
    spaces and tabs, as in whitespace-separated text files), whether the first
    non-comment line holds column names (default true), comment prefix (default ``#``).
``time_tolerance``
    Largest accepted deviation of a time step from the sample interval, as a fraction of
    it (default 0.1). Larger steps are gaps, smaller or negative ones jumps.
"""

from dataclasses import dataclass, fields, replace

import numpy as np

from .. import units
from ..problem import ProblemError
from ..spec import GIMBAL_AXES

#: File formats known to the readers and writers.
FORMATS = ("psins-mat", "csv", "npz", "hdf5")
#: What the sensor columns hold.
KINDS = ("increments", "rates")
#: Gyro units (factor to SI) by kind.
GYRO_UNITS = {
    "increments": {"rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "deg": units.DEG, "arcsec": units.ARCSEC},
    "rates": {"rad/s": 1.0, "mrad/s": 1e-3, "deg/s": units.DPS, "deg/h": units.DPH},
}
#: Accelerometer units (factor to SI) by kind.
ACCEL_UNITS = {
    "increments": {"m/s": 1.0, "mm/s": 1e-3},
    "rates": {"m/s^2": 1.0, "mm/s^2": 1e-3, "g": units.G0, "mg": units.MG, "ug": units.UG},
}
#: Time units (factor to seconds).
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: Gimbal angle units (factor to radians).
GIMBAL_UNITS = {"rad": 1.0, "deg": units.DEG}
TIME_STAMPS = ("end", "start", "mid")
EULER_CONVENTIONS = ("psins", "schedopt")
INTEGRATION_RULES = ("rectangle", "trapezoid")
#: Direction in schedopt's IMU frame (x right, y forward, z up) of each axis letter.
AXIS_LETTERS = {"r": (1, 0, 0), "l": (-1, 0, 0), "f": (0, 1, 0), "b": (0, -1, 0),
                "u": (0, 0, 1), "d": (0, 0, -1)}
PRESETS = ("psins", "schedopt")

_ORIGIN = "data description"


def axes_matrix(axes):
    """Matrix mapping file-axis vectors into schedopt's IMU frame, ``v_s = A @ v_file``.

    Parameters
    ----------
    axes : str
        Three letters from :data:`AXIS_LETTERS`, e.g. ``"frd"``.

    Returns
    -------
    ndarray, shape (3, 3)
        Rotation matrix [-]; column ``i`` is the direction of file axis ``i``.
    """
    a = np.array([AXIS_LETTERS[c] for c in axes], dtype=float).T
    return a


def _bad(key, message, allowed=""):
    raise ProblemError(_ORIGIN, f"data.{key}", message, allowed)


def _column_ok(c):
    return (isinstance(c, str) and c != "") or (isinstance(c, (int, np.integer)) and not isinstance(c, bool)
                                                 and c >= 0)


@dataclass(frozen=True, eq=True)
class Description:
    """Layout of a recorded IMU file (see the module docstring for each field's meaning).

    Parameters
    ----------
    format : str
        One of :data:`FORMATS`.
    kind : str
        ``"increments"`` or ``"rates"``.
    gyro_unit, accel_unit : str
        Units of the sensor columns (see :data:`GYRO_UNITS`, :data:`ACCEL_UNITS`).
    gyro_columns, accel_columns : tuple or str
        Three names or 0-based indices, or one name of an (N, 3) array (NPZ, HDF5).
    time_column : str, int or None
        Time column; None: regular samples of ``sample_interval``.
    time_unit : str
        Unit of the time column (:data:`TIME_UNITS`).
    time_stamp : str
        ``"end"``, ``"start"`` or ``"mid"`` of the sample interval.
    sample_interval : float or None
        Sample interval [s]; None: from the time column.
    start_time : float
        Start of the first interval without a time column [s].
    axes : str
        File axes in schedopt's IMU frame, e.g. ``"rfu"``, ``"frd"``.
    euler : str
        ``"psins"`` or ``"schedopt"``: convention of attitudes stored in the file.
    integration : str
        ``"rectangle"`` or ``"trapezoid"`` (rates only).
    dataset : str or None
        2-D table addressed by column indices (NPZ, HDF5, MAT).
    gimbal_column : str, int or None
        Turntable angle column, if any.
    gimbal_unit : str
        ``"deg"`` or ``"rad"``.
    gimbal_axis : str
        Gimbal of the turntable log (``"z"``, ``"x"``, ``"y"``).
    delimiter : str
        CSV field separator.
    header : bool
        CSV: the first non-comment line holds column names.
    comment : str
        CSV comment prefix.
    time_tolerance : float
        Accepted relative deviation of a time step from the sample interval [-].
    """

    format: str
    kind: str = "increments"
    gyro_unit: str = "rad"
    accel_unit: str = "m/s"
    gyro_columns: object = (0, 1, 2)
    accel_columns: object = (3, 4, 5)
    time_column: object = None
    time_unit: str = "s"
    time_stamp: str = "end"
    sample_interval: float = None
    start_time: float = 0.0
    axes: str = "rfu"
    euler: str = "schedopt"
    integration: str = "rectangle"
    dataset: str = None
    gimbal_column: object = None
    gimbal_unit: str = "deg"
    gimbal_axis: str = "z"
    delimiter: str = ","
    header: bool = True
    comment: str = "#"
    time_tolerance: float = 0.1

    def __post_init__(self):
        # Lists from TOML become tuples so the description stays hashable and frozen.
        for name in ("gyro_columns", "accel_columns"):
            v = getattr(self, name)
            if isinstance(v, list):
                object.__setattr__(self, name, tuple(v))
        if self.format not in FORMATS:
            _bad("format", f"unknown format {self.format!r}", ", ".join(FORMATS))
        if self.kind not in KINDS:
            _bad("kind", f"unknown kind {self.kind!r}", ", ".join(KINDS))
        for key, table in (("gyro_unit", GYRO_UNITS), ("accel_unit", ACCEL_UNITS)):
            u = getattr(self, key)
            if u not in table[self.kind]:
                other = [k for k in KINDS if u in table[k]]
                hint = f"; {u!r} is a unit of {other[0]}" if other else ""
                _bad(key, f"unknown unit {u!r} for kind {self.kind!r}{hint}", ", ".join(table[self.kind]))
        named_arrays = self.format in ("npz", "hdf5")
        used = []
        for key in ("gyro_columns", "accel_columns"):
            v = getattr(self, key)
            if isinstance(v, str):
                if not named_arrays or self.dataset is not None:
                    _bad(key, "one name of an (N, 3) array is accepted only for npz and hdf5 files "
                              "without a dataset", "a list of 3 column names or indices")
                used.append(v)
                continue
            if not isinstance(v, tuple) or len(v) != 3 or not all(_column_ok(c) for c in v):
                _bad(key, f"expected 3 columns, got {v!r}", "a list of 3 names or 0-based indices")
            used.extend(v)
        for key in ("time_column", "gimbal_column"):
            v = getattr(self, key)
            if v is not None and not _column_ok(v):
                _bad(key, f"bad column {v!r}", "a name, a 0-based index or none")
            if v is not None:
                used.append(v)
        if len(set(map(repr, used))) != len(used):
            _bad("gyro_columns", f"columns repeat: {used}", "distinct columns")
        ints = [c for c in used if not isinstance(c, str)]
        if self.format == "csv":
            if self.dataset is not None:
                _bad("dataset", "a CSV file has no datasets", "omit it")
            if not self.header and len(ints) != len(used):
                _bad("header", "column names need a header line", "header = true, or column indices")
        elif self.format == "psins-mat" and self.dataset is None:
            _bad("dataset", "a MAT file's data are columns of one matrix", "the matrix's name, e.g. imu")
        elif ints and self.dataset is None:
            _bad("dataset", f"column indices {ints} need the 2-D table they index", "the table's name")
        if self.dataset is not None and (not isinstance(self.dataset, str) or not self.dataset):
            _bad("dataset", f"bad dataset name {self.dataset!r}", "a non-empty string")
        if self.dataset is not None and len(ints) != len(used):
            _bad("dataset", "columns of a 2-D table are addressed by index", "0-based integers")
        if self.time_unit not in TIME_UNITS:
            _bad("time_unit", f"unknown unit {self.time_unit!r}", ", ".join(TIME_UNITS))
        if self.time_stamp not in TIME_STAMPS:
            _bad("time_stamp", f"unknown value {self.time_stamp!r}", ", ".join(TIME_STAMPS))
        dt = self.sample_interval
        if dt is not None:
            if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not np.isfinite(dt) or not 0 < dt <= 10:
                _bad("sample_interval_s", f"bad value {dt!r}", "a number > 0 and <= 10")
            object.__setattr__(self, "sample_interval", float(dt))
        elif self.time_column is None:
            _bad("sample_interval_s", "required when there is no time column", "a number > 0 and <= 10")
        if isinstance(self.start_time, bool) or not isinstance(self.start_time, (int, float)) \
                or not np.isfinite(self.start_time):
            _bad("start_time_s", f"bad value {self.start_time!r}", "a finite number")
        if not isinstance(self.axes, str) or len(self.axes) != 3 or any(c not in AXIS_LETTERS for c in self.axes):
            _bad("axes", f"bad axes {self.axes!r}", "three letters from r l f b u d, e.g. rfu, frd, flu")
        det = np.linalg.det(axes_matrix(self.axes))
        if abs(det - 1.0) > 1e-9:
            why = "two letters name one axis" if abs(det) < 0.5 else "a left-handed (mirrored) frame"
            _bad("axes", f"{self.axes!r} is {why}", "a right-handed frame such as rfu, frd, flu")
        if self.euler not in EULER_CONVENTIONS:
            _bad("euler", f"unknown convention {self.euler!r}", ", ".join(EULER_CONVENTIONS))
        if self.integration not in INTEGRATION_RULES:
            _bad("integration", f"unknown rule {self.integration!r}", ", ".join(INTEGRATION_RULES))
        if self.integration == "trapezoid" and self.kind != "rates":
            _bad("integration", "the trapezoid rule integrates rates; increments need none", "rectangle")
        if self.integration == "trapezoid" and self.time_stamp != "end":
            _bad("time_stamp", "trapezoid samples are instants at their time stamps", "end")
        if self.gimbal_unit not in GIMBAL_UNITS:
            _bad("gimbal_unit", f"unknown unit {self.gimbal_unit!r}", ", ".join(GIMBAL_UNITS))
        if self.gimbal_axis not in GIMBAL_AXES:
            _bad("gimbal_axis", f"unknown axis {self.gimbal_axis!r}", ", ".join(GIMBAL_AXES))
        if not isinstance(self.delimiter, str) or len(self.delimiter) != 1 or self.delimiter in "\r\n\"":
            _bad("delimiter", f"bad delimiter {self.delimiter!r}", "one character such as , ; or a tab")
        if not isinstance(self.header, bool):
            _bad("header", f"bad value {self.header!r}", "true or false")
        if not isinstance(self.comment, str) or len(self.comment) != 1 or self.comment == self.delimiter:
            _bad("comment", f"bad comment prefix {self.comment!r}", "one character other than the delimiter")
        tol = self.time_tolerance
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0 < tol <= 0.5:
            _bad("time_tolerance", f"bad value {tol!r}", "a number > 0 and <= 0.5")

    # -- derived ----------------------------------------------------------------
    @property
    def gyro_factor(self):
        """Gyro unit [rad or rad/s per file unit]."""
        return GYRO_UNITS[self.kind][self.gyro_unit]

    @property
    def accel_factor(self):
        """Accelerometer unit [m/s or m/s^2 per file unit]."""
        return ACCEL_UNITS[self.kind][self.accel_unit]

    @property
    def time_factor(self):
        """Time unit [s per file unit]."""
        return TIME_UNITS[self.time_unit]

    @property
    def gimbal_factor(self):
        """Gimbal angle unit [rad per file unit]."""
        return GIMBAL_UNITS[self.gimbal_unit]

    @property
    def axes_matrix(self):
        """``A`` with ``v_s = A @ v_file``, shape (3, 3)."""
        return axes_matrix(self.axes)

    def replace(self, **changes):
        """Copy with some fields changed (validated again).

        Parameters
        ----------
        **changes : dict
            New values of fields by field name (``sample_interval``, not the
            ``sample_interval_s`` key), in the fields' own form and units.

        Returns
        -------
        Description
            The new description.

        Raises
        ------
        schedopt.problem.ProblemError
            A changed value is invalid or inconsistent with the others.
        """
        return replace(self, **changes)

    def to_dict(self):
        """The description as ``[data]`` keys (engineering units), accepted by
        :func:`description_from_dict`.

        Returns
        -------
        dict
            One key per field (``sample_interval_s``, ``start_time_s`` [s]); tuples as
            lists; a missing time column as ``"none"``; the other None fields left out.
        """
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            key = _FIELD_KEYS.get(f.name, f.name)
            if isinstance(v, tuple):
                v = list(v)
            if v is None:
                if f.name in ("time_column", "gimbal_column", "dataset", "sample_interval"):
                    if f.name == "time_column":
                        out[key] = "none"
                    continue
            out[key] = v
        return out


#: Mapping key of each field whose name differs (engineering-unit suffix).
_FIELD_KEYS = {"sample_interval": "sample_interval_s", "start_time": "start_time_s"}
_KEY_FIELDS = {v: k for k, v in _FIELD_KEYS.items()}
#: Keys accepted by :func:`description_from_dict`.
KEYS = ("preset",) + tuple(_FIELD_KEYS.get(f.name, f.name) for f in fields(Description))

_SCHEDOPT_TABLE = {"time_column": "time", "gyro_columns": "dtheta", "accel_columns": "dvel"}


def schedopt_layout(format, kind="increments"):
    """Description of the layout schedopt's writers use by default for ``format``.

    Parameters
    ----------
    format : str
        One of :data:`FORMATS`.
    kind : str
        ``"increments"`` (rad, m/s) or ``"rates"`` (rad/s, m/s^2).

    Returns
    -------
    Description
        CSV: named columns ``time_s``, ``dtheta_x_rad``, ... (``rate_x_radps``,
        ``force_x_mps2`` for rates); NPZ/HDF5: arrays ``time``, ``dtheta`` (N, 3),
        ``dvel`` (N, 3); MAT: the PSINS preset.

    Raises
    ------
    schedopt.problem.ProblemError
        Unknown ``format`` or ``kind``.
    """
    layouts = {"increments": ("rad", "m/s"), "rates": ("rad/s", "m/s^2")}
    if kind not in layouts:
        _bad("kind", f"unknown kind {kind!r}", ", ".join(layouts))
    units_ = layouts[kind]
    base = dict(format=format, kind=kind, gyro_unit=units_[0], accel_unit=units_[1])
    if format == "csv":
        g = "dtheta" if kind == "increments" else "rate"
        a = "dvel" if kind == "increments" else "force"
        gu = "rad" if kind == "increments" else "radps"
        au = "mps" if kind == "increments" else "mps2"
        return Description(**base, time_column="time_s",
                           gyro_columns=tuple(f"{g}_{c}_{gu}" for c in "xyz"),
                           accel_columns=tuple(f"{a}_{c}_{au}" for c in "xyz"))
    if format in ("npz", "hdf5"):
        return Description(**base, **_SCHEDOPT_TABLE)
    if format == "psins-mat":
        return psins_preset().replace(kind=kind, gyro_unit=units_[0], accel_unit=units_[1])
    _bad("format", f"unknown format {format!r}", ", ".join(FORMATS))


def psins_preset():
    """The PSINS convention: ``imu = [dtheta_xyz dv_xyz t]`` in a MAT file.

    Angle increments [rad], velocity increments [m/s], right-forward-up axes, time [s]
    at the end of each interval, attitude ``[pitch roll yaw]`` with yaw counter-clockwise
    from north.

    Returns
    -------
    Description
        Format ``psins-mat``, dataset ``imu``, columns 0-2 gyro, 3-5 accelerometer, 6 time.
    """
    return Description(format="psins-mat", kind="increments", gyro_unit="rad", accel_unit="m/s",
                       gyro_columns=(0, 1, 2), accel_columns=(3, 4, 5), time_column=6, time_unit="s",
                       time_stamp="end", axes="rfu", euler="psins", dataset="imu")


def default_description(path):
    """The description implied by a file name's extension.

    ``.mat`` is read with the PSINS preset; ``.csv``, ``.npz``, ``.h5``/``.hdf5``/``.hdf``
    with schedopt's own layouts.

    Parameters
    ----------
    path : str or os.PathLike
        File name.

    Returns
    -------
    Description
        :func:`psins_preset` for ``.mat``, else :func:`schedopt_layout` of the format
        (``.txt`` is read as CSV).

    Raises
    ------
    schedopt.problem.ProblemError
        The extension names no known format.
    """
    name = str(path).lower()
    for ext, fmt in ((".mat", "psins-mat"), (".csv", "csv"), (".txt", "csv"), (".npz", "npz"),
                     (".h5", "hdf5"), (".hdf5", "hdf5"), (".hdf", "hdf5")):
        if name.endswith(ext):
            return psins_preset() if fmt == "psins-mat" else schedopt_layout(fmt)
    raise ProblemError(str(path), "data.format", "cannot tell the format from the file name",
                       ", ".join(FORMATS))


def _typed(key, value):
    """Type-check one mapping value and convert it to the field's form."""
    def bad(msg, allowed):
        raise ProblemError(_ORIGIN, f"data.{key}", msg, allowed)

    if key in ("gyro_columns", "accel_columns"):
        if isinstance(value, str):
            return value
        if not isinstance(value, (list, tuple)):
            bad(f"expected a list, got {value!r}", "a list of 3 names or 0-based indices")
        return tuple(value)
    if key in ("time_column", "gimbal_column"):
        if isinstance(value, str) and value.lower() == "none":
            return None
        return value
    if key in ("sample_interval_s", "start_time_s", "time_tolerance"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            bad(f"expected a number, got {value!r}", "a number")
        return float(value)
    if key == "header":
        if not isinstance(value, bool):
            bad(f"expected true or false, got {value!r}", "true or false")
        return value
    if key == "dataset" and isinstance(value, str) and value.lower() == "none":
        return None
    if not isinstance(value, str):
        bad(f"expected a string, got {value!r}", "a string")
    return value


def description_from_dict(mapping, source="data"):
    """Validate a ``[data]`` mapping (engineering units) and build its :class:`Description`.

    Parameters
    ----------
    mapping : Mapping
        Keys from :data:`KEYS` (see the module docstring). ``preset`` starts from a
        named layout; otherwise ``format`` is required and schedopt's layout for that
        format gives the defaults.
    source : str
        Origin named in errors (the problem file, ``"command line"``).

    Returns
    -------
    Description
        The validated layout (``sample_interval``, ``start_time`` [s]).

    Raises
    ------
    schedopt.problem.ProblemError
        Unknown key, bad type or value, inconsistent keys; the message names ``source``,
        ``data.<key>`` and what is allowed.
    """
    try:
        if not isinstance(mapping, dict):
            raise ProblemError(_ORIGIN, "data", "must be a table", "a table of data keys")
        for k in mapping:
            if k not in KEYS:
                raise ProblemError(_ORIGIN, f"data.{k}", "unknown key", ", ".join(KEYS))
        preset = mapping.get("preset")
        fmt = mapping.get("format")
        if preset is not None and preset not in PRESETS:
            raise ProblemError(_ORIGIN, "data.preset", f"unknown preset {preset!r}", ", ".join(PRESETS))
        if fmt is not None and fmt not in FORMATS:
            raise ProblemError(_ORIGIN, "data.format", f"unknown format {fmt!r}", ", ".join(FORMATS))
        if preset == "psins":
            if fmt is not None and fmt != "psins-mat":
                raise ProblemError(_ORIGIN, "data.format", f"the psins preset is a MAT file, not {fmt!r}",
                                   "psins-mat or omit format")
            base = psins_preset()
        else:
            if fmt is None:
                raise ProblemError(_ORIGIN, "data.format", "required key is missing (or give preset)",
                                   ", ".join(FORMATS))
            kind = mapping.get("kind", "increments")
            if kind not in KINDS:
                raise ProblemError(_ORIGIN, "data.kind", f"unknown kind {kind!r}", ", ".join(KINDS))
            base = schedopt_layout(fmt, kind)
        changes = {}
        for k, v in mapping.items():
            if k == "preset":
                continue
            changes[_KEY_FIELDS.get(k, k)] = _typed(k, v)
        if "kind" in changes and changes["kind"] != base.kind:
            # A kind change without units must not inherit the other kind's units.
            units_ = {"increments": ("rad", "m/s"), "rates": ("rad/s", "m/s^2")}[changes["kind"]]
            changes.setdefault("gyro_unit", units_[0])
            changes.setdefault("accel_unit", units_[1])
        if "dataset" in changes and changes["dataset"] is None and base.dataset is not None:
            for k in ("gyro_columns", "accel_columns", "time_column"):
                if k not in changes and not isinstance(getattr(base, k), (str, type(None))):
                    raise ProblemError(_ORIGIN, f"data.{k}", "give the columns' array names when dataset "
                                       "is none", "names of arrays in the file")
        return base.replace(**changes)
    except ProblemError as e:
        raise ProblemError(source, e.key, e.message, e.allowed) from None
