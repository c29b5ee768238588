"""Problem files: TOML, parsed and validated in one place.

Every key is listed in :data:`SCHEMA` with its engineering unit; the unit is
converted to SI once, here. Unknown tables or keys, wrong types and values out
of range raise :class:`ProblemError` naming the file, the key and what is allowed.
"""

import math
import tomllib
from pathlib import Path

import numpy as np

from . import units
from .schedule import Schedule
from .spec import (GIMBAL_AXES, OBJECTIVES, STATE_MODELS, Alignment, Attitude, Family, Imu,
                   Mechanism, Objective, Problem, ReferencePlan, Site, SensorErrors, Solver, SpecError)


class ProblemError(ValueError):
    """Invalid problem file or schedule input.

    Attributes
    ----------
    source : str
        File (or other origin) of the bad input.
    key : str
        Dotted key, e.g. ``site.latitude_deg``.
    allowed : str
        What the key accepts.
    """

    def __init__(self, source, key, message, allowed=""):
        text = f"{source}: {key}: {message}"
        if allowed:
            text += f" (allowed: {allowed})"
        super().__init__(text)
        self.source, self.key, self.message, self.allowed = source, key, message, allowed


# kind: "num", "vec3", "vec6", "int", "bool", "str", "axes", "numlist", "table"
# (kind, unit factor to SI, allowed text)
_NUM = "a number"
_V3 = "a number or a list of 3 numbers"


def _sensor_schema(bias, noise, instability, quantum):
    """Keys of a sensor triad; each argument is (key, unit factor)."""
    return {bias[0]: ("vec3", bias[1], _V3 + " >= 0"),
            noise[0]: ("num", noise[1], "a number >= 0"),
            instability[0]: ("vec3", instability[1], _V3 + " >= 0"),
            "bias_instability_tau_s": ("num", 1.0, "a number > 0"),
            "scale_factor_ppm": ("vec3", units.PPM, _V3 + " >= 0"),
            "misalignment_arcsec": ("vec6", units.ARCSEC, "a number or a list of 6 numbers >= 0"),
            quantum[0]: ("num", quantum[1], "a number >= 0")}


SCHEMA = {
    "problem": {"name": ("str", None, "a string"), "description": ("str", None, "a string")},
    "site": {"latitude_deg": ("num", units.DEG, "a number with |value| < 90"),
             "height_m": ("num", 1.0, _NUM)},
    "imu": {"sample_rate_hz": ("num", 1.0, "a number > 0 and <= 10000")},
    "imu.gyro": _sensor_schema(("bias_dph", units.DPH), ("arw_dpsh", units.DPSH),
                               ("bias_instability_dph", units.DPH), ("quantization_arcsec", units.ARCSEC)),
    "imu.accel": _sensor_schema(("bias_ug", units.UG), ("vrw_ugpshz", units.UGPSHZ),
                                ("bias_instability_ug", units.UG), ("quantization_mps", 1.0)),
    "attitude": {"pitch_deg": ("num", units.DEG, "a number with |value| < 90"),
                 "roll_deg": ("num", units.DEG, _NUM), "heading_deg": ("num", units.DEG, _NUM)},
    "alignment": {"coarse_s": ("num", 1.0, "a number > 0 and <= 86400"),
                  "fine_s": ("num", 1.0, "a number > 0 and <= 86400")},
    "filter": {"measurement_rate_hz": ("num", 1.0, "a number > 0 and <= 1000"),
               "velocity_noise_mps": ("num", 1.0, "a number > 0"),
               "initial_velocity_sigma_mps": ("num", 1.0, "a number > 0"),
               "initial_level_sigma_arcsec": ("num", units.ARCSEC, "a number > 0"),
               "initial_heading_sigma_deg": ("num", units.DEG, "a number > 0"),
               "states": ("str", None, " or ".join(STATE_MODELS))},
    "mechanism": {"axes": ("axes", None, f"a list of distinct values from {list(GIMBAL_AXES)}"),
                  "max_rate_dps": ("num", units.DPS, "a number > 0"),
                  "max_accel_dps2": ("num", units.DPS2, "a number > 0"),
                  "ideal": ("bool", None, "true or false")},
    "family": {"positions": ("int", None, "an integer from 1 to 32"),
               "min_dwell_s": ("num", 1.0, "a number > 0"),
               "angle_min_deg": ("num", units.DEG, _NUM), "angle_max_deg": ("num", units.DEG, _NUM),
               "first_angle_deg": ("num", units.DEG, "a number within the angle bounds"),
               "first_angle_free": ("bool", None, "true or false"),
               "axes": ("axes", None, f"a list of values from {list(GIMBAL_AXES)}")},
    "reference": {"angles_deg": ("numlist", units.DEG, "a list of numbers"),
                  "dwells_s": ("numlist", 1.0, "a list of numbers > 0"),
                  "axes": ("axes_seq", None, f"a list of values from {list(GIMBAL_AXES)}"),
                  "name": ("str", None, "a string")},
    "objective": {"kind": ("str", None, " or ".join(OBJECTIVES)),
                  "weights": ("weights", None, "a table with keys drift, observability, heading"),
                  "heading_sigma_max_arcsec": ("num", units.ARCSEC, "a number > 0"),
                  "drift_residual_max": ("num", 1.0, "a number >= 0")},
    "solver": {"starts": ("int", None, "an integer from 1 to 10000"),
               "seed": ("int", None, "an integer from 0 to 2**63 - 1"),
               "max_iter": ("int", None, "an integer from 1 to 1000000"), "tol": ("num", 1.0, "a number > 0"),
               "grid_step_deg": ("num", units.DEG, "a number > 0")},
}
_REQUIRED = {"site": ["latitude_deg"], "imu.gyro": ["bias_dph"], "imu.accel": ["bias_ug"]}
_SUBTABLES = {"imu": ("gyro", "accel")}


def _num(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _finite(x):
    # TOML integers are unbounded: 10**400 overflows a float rather than being inf.
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _convert(src, key, kind, factor, allowed, value):
    def bad(msg="wrong type"):
        raise ProblemError(src, key, msg, allowed)

    if kind == "str":
        if not isinstance(value, str):
            bad()
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            bad()
        return value
    if kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            bad()
        return value
    if kind == "num":
        if not _num(value):
            bad()
        if not _finite(value):
            bad("must be finite")
        return float(value) * factor
    if kind in ("vec3", "vec6"):
        n = 3 if kind == "vec3" else 6
        if _num(value):
            value = [value] * n
        if not isinstance(value, list) or len(value) != n or not all(_num(v) for v in value):
            bad()
        if not all(_finite(v) for v in value):
            bad("must be finite")
        return np.array(value, dtype=float) * factor
    if kind == "numlist":
        if not isinstance(value, list) or not value or not all(_num(v) for v in value):
            bad()
        if not all(_finite(v) for v in value):
            bad("must be finite")
        return [float(v) * factor for v in value]
    if kind in ("axes", "axes_seq"):
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            bad()
        for v in value:
            if v not in GIMBAL_AXES:
                bad(f"unknown axis {v!r}")
        if kind == "axes" and len(set(value)) != len(value):
            bad("axes repeat")
        return tuple(value)
    if kind == "weights":
        if not isinstance(value, dict):
            bad()
        out = {}
        for k, v in value.items():
            if k not in ("drift", "observability", "heading"):
                raise ProblemError(src, f"{key}.{k}", "unknown key", "drift, observability, heading")
            if not _num(v) or not _finite(v) or v < 0:
                raise ProblemError(src, f"{key}.{k}", "must be a number >= 0")
            out[k] = float(v)
        return tuple(out.items())
    raise AssertionError(kind)


def _read_tables(data, src):
    if not isinstance(data, dict):
        raise ProblemError(src, "(top level)", "must be a table")
    tables = {}
    for top, body in data.items():
        if top not in SCHEMA:
            raise ProblemError(src, top, "unknown table", ", ".join(k for k in SCHEMA if "." not in k))
        if not isinstance(body, dict):
            raise ProblemError(src, top, "must be a table ([" + top + "])")
        items = dict(body)
        for sub in _SUBTABLES.get(top, ()):
            if sub in items:
                sb = items.pop(sub)
                if not isinstance(sb, dict):
                    raise ProblemError(src, f"{top}.{sub}", f"must be a table ([{top}.{sub}])")
                tables[f"{top}.{sub}"] = sb
        tables[top] = items
    out = {}
    for name, items in tables.items():
        schema = SCHEMA[name]
        conv = {}
        for k, v in items.items():
            if k not in schema:
                allowed = ", ".join(list(schema) + [f"[{name}.{s}]" for s in _SUBTABLES.get(name, ())])
                raise ProblemError(src, f"{name}.{k}", "unknown key", allowed)
            kind, factor, allowed = schema[k]
            conv[k] = _convert(src, f"{name}.{k}", kind, factor, allowed, v)
        out[name] = conv
    for name, keys in _REQUIRED.items():
        for k in keys:
            if k not in out.get(name, {}):
                raise ProblemError(src, f"{name}.{k}", "required key is missing", SCHEMA[name][k][2])
    return out


def _build(t, src):
    def get(table, key, default=None):
        return t.get(table, {}).get(key, default)

    def spec(table, ctor, mapping, **extra):
        kwargs = dict(extra)
        for fkey, (skey, default) in mapping.items():
            v = get(table, skey, default)
            if v is not None:
                kwargs[fkey] = v
        try:
            return ctor(**kwargs)
        except SpecError as e:
            skey = next((s for f, (s, _) in mapping.items() if f == e.key), e.key)
            allowed = SCHEMA.get(table, {}).get(skey, (None, None, ""))[2]
            raise ProblemError(src, f"{table}.{skey}", e.message, allowed) from None

    site = spec("site", Site, {"latitude": ("latitude_deg", None), "height": ("height_m", 0.0)})
    sensors = {}
    for name in ("gyro", "accel"):
        keys = list(SCHEMA[f"imu.{name}"])
        fields_ = ("bias", "noise", "bias_instability", "bias_instability_tau", "scale_factor",
                   "misalignment", "quantization")
        sensors[name] = spec(f"imu.{name}", SensorErrors, {f: (k, None) for f, k in zip(fields_, keys)})
    gyro, accel = sensors["gyro"], sensors["accel"]
    imu = spec("imu", Imu, {"sample_rate": ("sample_rate_hz", None)}, gyro=gyro, accel=accel)
    attitude = spec("attitude", Attitude, {"pitch": ("pitch_deg", None), "roll": ("roll_deg", None),
                                           "heading": ("heading_deg", None)})
    alignment = spec("alignment", Alignment, {"coarse_time": ("coarse_s", None), "fine_time": ("fine_s", None)})
    alignment = spec("filter", Alignment.replace, {
        "measurement_rate": ("measurement_rate_hz", None), "velocity_noise": ("velocity_noise_mps", None),
        "initial_velocity_sigma": ("initial_velocity_sigma_mps", None),
        "initial_level_sigma": ("initial_level_sigma_arcsec", None),
        "initial_heading_sigma": ("initial_heading_sigma_deg", None), "states": ("states", None)},
        self=alignment)
    mechanism = spec("mechanism", Mechanism, {"axes": ("axes", None), "max_rate": ("max_rate_dps", None),
                                              "max_accel": ("max_accel_dps2", None), "ideal": ("ideal", None)})
    fam_axes = get("family", "axes", None)
    extra = {}
    if fam_axes is None:
        extra["axes"] = mechanism.axes
    if get("family", "first_angle_free", False):
        if "first_angle_deg" in t.get("family", {}):
            raise ProblemError(src, "family.first_angle_free", "conflicts with family.first_angle_deg",
                               "give one of the two")
        extra["first_angle"] = None
    family = spec("family", Family, {
        "positions": ("positions", None), "min_dwell": ("min_dwell_s", None),
        "angle_min": ("angle_min_deg", None), "angle_max": ("angle_max_deg", None),
        "first_angle": ("first_angle_deg", None), "axes": ("axes", None)}, **extra)
    objective = spec("objective", Objective, {
        "kind": ("kind", None), "weights": ("weights", None),
        "heading_sigma_max": ("heading_sigma_max_arcsec", None),
        "drift_residual_max": ("drift_residual_max", None)})
    solver = spec("solver", Solver, {"starts": ("starts", None), "seed": ("seed", None),
                                     "max_iter": ("max_iter", None), "tol": ("tol", None),
                                     "grid_step": ("grid_step_deg", None)})
    reference = None
    if "reference" in t:
        r = t["reference"]
        for k in ("angles_deg", "dwells_s"):
            if k not in r:
                raise ProblemError(src, f"reference.{k}", "required key is missing", SCHEMA["reference"][k][2])
        axes = r.get("axes", (mechanism.axes[0],) * len(r["angles_deg"]))
        reference = spec("reference", ReferencePlan, {"name": ("name", None)}, angles=r["angles_deg"],
                         dwells=r["dwells_s"], axes=axes)
    meta = t.get("problem", {})
    name = meta.get("name", Path(src).stem if src else "problem")
    try:
        problem = Problem(name=name, site=site, imu=imu, attitude=attitude, alignment=alignment,
                          mechanism=mechanism, family=family, objective=objective, solver=solver,
                          reference=reference, description=meta.get("description", ""), source=str(src))
    except SpecError as e:
        allowed = "<= imu.sample_rate_hz" if e.key.startswith("filter.") else f"{list(mechanism.axes)}"
        raise ProblemError(src, e.key, e.message, allowed) from None
    if reference is not None:
        sched = reference_schedule(problem)
        _check_fits(src, "reference.dwells_s", sched, problem)
    return problem


def _check_fits(src, key, schedule, problem, check_angles=True):
    """The schedule is the fine alignment: it must fit in it (and, for the problem's own
    reference plan, keep the family's angle bounds)."""
    fine = problem.alignment.fine_time
    if schedule.total > fine * (1 + 1e-9) + 1e-9:
        raise ProblemError(
            src, key,
            f"the schedule needs {schedule.total:.6g} s (dwells {schedule.dwells.sum():.6g} s + rotations "
            f"{schedule.rotation_time:.6g} s) but the fine alignment lasts {fine:.6g} s",
            "dwells plus rotation times <= alignment.fine_s")
    for k, p in enumerate(schedule.positions if check_angles else ()):
        if not problem.family.angle_min - 1e-12 <= p.angle <= problem.family.angle_max + 1e-12:
            raise ProblemError(src, key.split(".")[0] + ".angles_deg",
                               f"angle {p.angle / units.DEG:g} deg of position {k + 1} is outside the bounds",
                               f"[{problem.family.angle_min / units.DEG:g}, {problem.family.angle_max / units.DEG:g}] deg")


def parse_problem(data, source="<string>"):
    """Build a :class:`Problem` from a parsed TOML mapping (keys in engineering units)."""
    return _build(_read_tables(data, source), source)


def loads_problem(text, source="<string>"):
    """Parse a problem from TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(source, "(syntax)", f"not valid TOML: {e}") from None
    return parse_problem(data, source)


def load_problem(path):
    """Read and validate a problem file.

    Parameters
    ----------
    path : str or Path
        TOML file.

    Returns
    -------
    Problem

    Raises
    ------
    ProblemError
        With the file, the key and what is allowed.
    """
    return parse_problem(read_toml(path), str(path))


def read_toml(path):
    """Read a TOML file (problem or study) into a dict.

    Raises
    ------
    ProblemError
        Unreadable file, not UTF-8, or not valid TOML, naming the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ProblemError(str(path), "(file)", f"cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ProblemError(str(path), "(file)", "not UTF-8 text") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(str(path), "(syntax)", f"not valid TOML: {e}") from None


def reference_schedule(problem, ideal=None):
    """The problem's reference plan as a :class:`Schedule` (None if it has none).

    ``ideal`` overrides ``mechanism.ideal`` (instantaneous rotations).
    """
    r = problem.reference
    if r is None:
        return None
    mech = problem.mechanism if ideal is None else problem.mechanism.replace(ideal=bool(ideal))
    return Schedule.from_angles(r.angles, r.dwells, mech, r.axes)


def load_schedule_file(problem, path, ideal_rotations=False):
    """Read a schedule JSON for a problem.

    The schedule keeps the rotation mechanism stored in the file (the one it was
    designed or written for, so its total time is unchanged); ``ideal_rotations``
    makes the rotations instantaneous; a file without a stored mechanism takes the
    problem's. Every axis of the schedule must be on the problem's mechanism.

    Raises
    ------
    ProblemError
        Unreadable or malformed file, or an axis the problem's mechanism lacks.
    """
    try:
        sched = Schedule.load(path, problem.mechanism.replace(ideal=True) if ideal_rotations else None,
                              default_mechanism=problem.mechanism)
    except SpecError as e:
        key = e.key
        prefix = f"{path}: "
        if key.startswith(prefix):
            key = key[len(prefix):]
        elif key == str(path):
            key = "(file)"
        raise ProblemError(str(path), key, e.message) from None
    for k, p in enumerate(sched.positions):
        if p.axis not in problem.mechanism.axes:
            raise ProblemError(str(path), f"positions[{k}].axis",
                               f"axis {p.axis!r} is not on the problem's mechanism",
                               f"{list(problem.mechanism.axes)}")
    return sched


def schedule_from_args(problem, schedule_path=None, angles_deg=None, dwells_s=None, axes=None,
                       ideal_rotations=False, source="command line"):
    """Resolve the schedule a command evaluates.

    Priority: a schedule file, then angles/dwells, then the problem's reference plan.

    Parameters
    ----------
    problem : Problem
    schedule_path : str or None
        JSON schedule file.
    angles_deg, dwells_s : sequence of float or None
        Index angles [deg] and dwells [s].
    axes : sequence of str or None
        Axis per position (default: the mechanism's first axis).
    ideal_rotations : bool
        Treat rotations as instantaneous.
    source : str
        Origin named in error messages for the angle/dwell arguments.

    Raises
    ------
    ProblemError
        If nothing is given and the problem has no reference plan, or the input is invalid.
    """
    mech = problem.mechanism.replace(ideal=True) if ideal_rotations else problem.mechanism
    try:
        if schedule_path is not None:
            sched = load_schedule_file(problem, schedule_path, ideal_rotations)
            _check_fits(str(schedule_path), "dwell_s", sched, problem, check_angles=False)
            return sched
        if angles_deg is not None or dwells_s is not None:
            if angles_deg is None or dwells_s is None:
                raise ProblemError(source, "--angles/--dwells", "give both", "comma-separated lists of equal length")
            if len(angles_deg) != len(dwells_s):
                raise ProblemError(source, "--dwells", f"{len(dwells_s)} dwells for {len(angles_deg)} angles",
                                   "one dwell per angle")
            if any(d <= 0 or not np.isfinite(d) for d in dwells_s):
                raise ProblemError(source, "--dwells", "every dwell must be > 0", "numbers > 0 [s]")
            if any(not np.isfinite(a) for a in angles_deg):
                raise ProblemError(source, "--angles", "angles must be finite", "numbers [deg]")
            ax = list(axes) if axes else [mech.axes[0]] * len(angles_deg)
            if len(ax) != len(angles_deg):
                raise ProblemError(source, "--axes", f"{len(ax)} axes for {len(angles_deg)} angles", "one axis per angle")
            sched = Schedule.from_angles([a * units.DEG for a in angles_deg], dwells_s, mech, ax)
            _check_fits(source, "--dwells", sched, problem, check_angles=False)
            return sched
    except SpecError as e:
        raise ProblemError(source, e.key, e.message) from None
    sched = reference_schedule(problem, ideal=True if ideal_rotations else None)
    if sched is None:
        raise ProblemError(problem.source or source, "reference",
                           "no schedule given and the problem has no [reference] plan",
                           "--schedule FILE, --angles/--dwells, or a [reference] table")
    return sched


def describe(problem):
    """The problem in engineering units, section by section.

    Returns
    -------
    dict
        ``{section: [(key, value, unit), ...]}`` with the keys of the problem file;
        used by ``schedopt check``, reports and JSON output.
    """
    u = units
    g, a = problem.imu.gyro, problem.imu.accel
    al, me, fa = problem.alignment, problem.mechanism, problem.family

    def v3(x, f):
        return [float(v) / f for v in x]

    out = {
        "problem": [("name", problem.name, ""), ("description", problem.description, ""),
                    ("source", problem.source, "")],
        "site": [("latitude_deg", problem.site.latitude / u.DEG, "deg"), ("height_m", problem.site.height, "m"),
                 ("gravity", problem.site.gravity, "m/s^2")],
        "imu": [("sample_rate_hz", problem.imu.sample_rate, "Hz")],
        "imu.gyro": [("bias_dph", v3(g.bias, u.DPH), "deg/h"), ("arw_dpsh", g.noise / u.DPSH, "deg/sqrt(h)"),
                     ("bias_instability_dph", v3(g.bias_instability, u.DPH), "deg/h"),
                     ("bias_instability_tau_s", g.bias_instability_tau, "s"),
                     ("scale_factor_ppm", v3(g.scale_factor, u.PPM), "ppm"),
                     ("misalignment_arcsec", v3(g.misalignment, u.ARCSEC), "arcsec"),
                     ("quantization_arcsec", g.quantization / u.ARCSEC, "arcsec")],
        "imu.accel": [("bias_ug", v3(a.bias, u.UG), "ug"), ("vrw_ugpshz", a.noise / u.UGPSHZ, "ug/sqrt(Hz)"),
                      ("bias_instability_ug", v3(a.bias_instability, u.UG), "ug"),
                      ("bias_instability_tau_s", a.bias_instability_tau, "s"),
                      ("scale_factor_ppm", v3(a.scale_factor, u.PPM), "ppm"),
                      ("misalignment_arcsec", v3(a.misalignment, u.ARCSEC), "arcsec"),
                      ("quantization_mps", a.quantization, "m/s")],
        "attitude": [("pitch_deg", problem.attitude.pitch / u.DEG, "deg"),
                     ("roll_deg", problem.attitude.roll / u.DEG, "deg"),
                     ("heading_deg", problem.attitude.heading / u.DEG, "deg")],
        "alignment": [("coarse_s", al.coarse_time, "s"), ("fine_s", al.fine_time, "s")],
        "filter": [("measurement_rate_hz", al.measurement_rate, "Hz"),
                   ("velocity_noise_mps", al.velocity_noise, "m/s"),
                   ("initial_velocity_sigma_mps", al.initial_velocity_sigma, "m/s"),
                   ("initial_level_sigma_arcsec", al.initial_level_sigma / u.ARCSEC, "arcsec"),
                   ("initial_heading_sigma_deg", al.initial_heading_sigma / u.DEG, "deg"),
                   ("states", al.states, "")],
        "mechanism": [("axes", list(me.axes), ""), ("ideal", me.ideal, ""),
                      ("max_rate_dps", me.max_rate / u.DPS, "deg/s"),
                      ("max_accel_dps2", me.max_accel / u.DPS2, "deg/s^2")],
        "family": [("positions", fa.positions, ""), ("min_dwell_s", fa.min_dwell, "s"),
                   ("angle_min_deg", fa.angle_min / u.DEG, "deg"), ("angle_max_deg", fa.angle_max / u.DEG, "deg"),
                   ("first_angle_deg", None if fa.first_angle is None else fa.first_angle / u.DEG, "deg"),
                   ("axes", list(fa.axes), "")],
        "objective": [("kind", problem.objective.kind, ""), ("weights", dict(problem.objective.weights), ""),
                      ("heading_sigma_max_arcsec", None if problem.objective.heading_sigma_max is None
                       else problem.objective.heading_sigma_max / u.ARCSEC, "arcsec"),
                      ("drift_residual_max", problem.objective.drift_residual_max, "")],
        "solver": [("starts", problem.solver.starts, ""), ("seed", problem.solver.seed, ""),
                   ("max_iter", problem.solver.max_iter, ""), ("tol", problem.solver.tol, ""),
                   ("grid_step_deg", problem.solver.grid_step / u.DEG, "deg")],
    }
    if problem.reference is not None:
        r = problem.reference
        out["reference"] = [("angles_deg", [x / u.DEG for x in r.angles], "deg"),
                            ("dwells_s", list(r.dwells), "s"), ("axes", list(r.axes), ""), ("name", r.name, "")]
    return out
