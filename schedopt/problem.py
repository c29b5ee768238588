"""Problem files: TOML, parsed and validated in one place.

Every key is a row of :data:`schedopt.keys.KEYS` (unit, physical range, the
specification field it fills); the unit is converted to SI once, here. Unknown tables
or keys, wrong types and values out of range raise :class:`ProblemError` naming the
file, the key and what is allowed. A UTF-8 byte-order mark at the start of a file is
accepted.
"""

import math
import tomllib
from pathlib import Path

import numpy as np

from . import units
from .keys import KEYS, OPTIONAL_TABLES, TABLES, by_field, table_keys
from .schedule import Schedule
from .spec import (GIMBAL_AXES, OBJECTIVE_TERMS, SCENARIO_OBJECTIVES, Alignment, Attitude, Family, Imu, Mechanism,
                   Objective, Oscillation, Problem, ReferencePlan, Site, SensorErrors, Solver, SpecError, Truth,
                   Uncertainty)


class ProblemError(ValueError):
    """Invalid problem file or schedule input.

    The message reads ``"{source}: {key}: {message} (allowed: {allowed})"``; the
    arguments are kept as attributes of the same names.

    Parameters
    ----------
    source : str
        File (or other origin) of the bad input.
    key : str
        Dotted key, e.g. ``site.latitude_deg``.
    message : str
        What is wrong.
    allowed : str
        What the key accepts (``""``: not stated).
    """

    def __init__(self, source, key, message, allowed=""):
        text = f"{source}: {key}: {message}"
        if allowed:
            text += f" (allowed: {allowed})"
        super().__init__(text)
        self.source, self.key, self.message, self.allowed = source, key, message, allowed


#: ``{table: {name: Key}}`` of every problem-file table (from :data:`schedopt.keys.KEYS`).
SCHEMA = {t: {k.name: k for k in table_keys(t)} for t in TABLES}
#: Tables nested in other tables (``[imu.gyro]``, ``[truth.imu.gyro]``); ``truth.imu`` only holds tables.
_SUBTABLES = {"imu": ("gyro", "accel"), "truth": ("imu", "sway", "vibration"), "truth.imu": ("gyro", "accel")}
#: Specification classes filled from the keys, by the object part of :attr:`Key.field`.
_SPECS = {"site": Site, "imu.gyro": SensorErrors, "imu.accel": SensorErrors, "attitude": Attitude,
          "alignment": Alignment, "mechanism": Mechanism, "family": Family, "objective": Objective,
          "solver": Solver}


def _num(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _finite(x):
    # TOML integers are unbounded: 10**400 overflows a float rather than being inf.
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _weight_terms():
    return list(OBJECTIVE_TERMS)


def _convert(src, k, value):
    """Engineering-unit value of key ``k`` checked for type and range, converted to SI."""
    name = k.path

    def bad(msg="wrong type"):
        raise ProblemError(src, name, msg, k.allowed)

    def in_range(v, where=""):
        why = k.out_of_range(v)
        if why:
            bad(where + why)

    kind = k.kind
    if kind == "str":
        if not isinstance(value, str):
            bad()
        if k.choices and value not in k.choices:
            bad(f"{value!r} is not allowed")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            bad()
        return value
    if kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            bad()
        in_range(value)
        return value
    if kind == "num":
        if not _num(value):
            bad()
        if not _finite(value):
            bad("must be finite")
        in_range(value)
        return float(value) * k.factor
    if kind in ("vec3", "vec6"):
        n = 3 if kind == "vec3" else 6
        if _num(value):
            value = [value] * n
        if not isinstance(value, list) or len(value) != n or not all(_num(v) for v in value):
            bad()
        if not all(_finite(v) for v in value):
            bad("must be finite")
        for i, v in enumerate(value):
            in_range(v, f"element {i + 1}: ")
        return np.array(value, dtype=float) * k.factor
    if kind == "numlist":
        if not isinstance(value, list) or not value or not all(_num(v) for v in value):
            bad()
        if not all(_finite(v) for v in value):
            bad("must be finite")
        for i, v in enumerate(value):
            in_range(v, f"element {i + 1}: ")
        return [float(v) * k.factor for v in value]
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
        terms = _weight_terms()
        for w, v in value.items():
            if w not in terms:
                raise ProblemError(src, f"{name}.{w}", "unknown key", ", ".join(terms))
            if not _num(v) or not _finite(v):
                raise ProblemError(src, f"{name}.{w}", "must be a number", k.allowed)
            why = k.out_of_range(v)
            if why:
                raise ProblemError(src, f"{name}.{w}", why, k.allowed)
            out[w] = float(v)
        return tuple(out.items())
    if kind == "keylist":
        from .keys import BY_PATH
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            bad()
        for v in value:
            key = BY_PATH.get(v)
            if key is None or key.field is None or key.kind not in ("num", "vec3", "vec6", "int", "numlist"):
                bad(f"{v!r} is not a problem key that holds a number")
        if len(set(value)) != len(value):
            bad("keys repeat")
        return tuple(value)
    if kind == "ranges":
        if not isinstance(value, dict) or not value:
            bad("must be a table of problem keys")
        ranges, lists = [], []
        for path, spec in value.items():
            uk = _uncertain_key(src, f"{name}.{path}", path)
            if isinstance(spec, dict):
                if set(spec) != {"min", "max"}:
                    raise ProblemError(src, f"{name}.{path}", "a range needs exactly min and max",
                                       "{min = low, max = high}, or a list of values")
                lo, hi = (_uncertain_value(src, f"{name}.{path}.{b}", uk, spec[b]) for b in ("min", "max"))
                if lo > hi:
                    raise ProblemError(src, f"{name}.{path}", f"min {lo:g} > max {hi:g}", "min <= max")
                ranges.append((path, lo, hi))
            elif isinstance(spec, list) and spec:
                vals = tuple(_uncertain_value(src, f"{name}.{path}[{i}]", uk, v) for i, v in enumerate(spec))
                lists.append((path, vals))
            else:
                raise ProblemError(src, f"{name}.{path}", "wrong type", "{min = low, max = high}, or a list of values")
        return tuple(ranges), tuple(lists)
    if kind == "scenarios":
        if not isinstance(value, list) or not value or not all(isinstance(v, dict) for v in value):
            bad("must be an array of tables ([[uncertainty.scenarios]])")
        out = []
        for i, sc in enumerate(value):
            where = f"{name}[{i}]"
            label = sc.get("name", f"scenario {i + 1}")
            if not isinstance(label, str):
                raise ProblemError(src, f"{where}.name", "must be a string")
            items = []
            for path, v in sc.items():
                if path == "name":
                    continue
                uk = _uncertain_key(src, f"{where}.{path}", path)
                items.append((path, _uncertain_value(src, f"{where}.{path}", uk, v)))
            if not items:
                raise ProblemError(src, where, "sets nothing", "problem keys with values")
            out.append((label, tuple(items)))
        return tuple(out)
    raise AssertionError(kind)


def _uncertain_key(src, where, path):
    from .keys import BY_PATH, UNCERTAIN_KEYS
    if path not in UNCERTAIN_KEYS:
        raise ProblemError(src, where, "not a key an uncertainty set may vary", ", ".join(UNCERTAIN_KEYS))
    return BY_PATH[path]


def _uncertain_value(src, where, k, v):
    if not _num(v) or not _finite(v):
        raise ProblemError(src, where, "must be a finite number", k.allowed)
    why = k.out_of_range(v)
    if why:
        raise ProblemError(src, where, why, k.allowed)
    return float(v)


def _flatten_tables(data, src):
    """``{table: {key: value}}`` of a parsed file, nested tables (``[imu.gyro]``) split out."""
    tops = [t for t in SCHEMA if "." not in t]
    tables = {}

    def walk(name, body):
        if not isinstance(body, dict):
            raise ProblemError(src, name, f"must be a table ([{name}])")
        items = dict(body)
        for sub in _SUBTABLES.get(name, ()):
            if sub in items:
                walk(f"{name}.{sub}", items.pop(sub))
        if name in SCHEMA:
            tables[name] = items
        elif items:
            k = next(iter(items))
            raise ProblemError(src, f"{name}.{k}", "unknown key",
                               ", ".join(f"[{name}.{s}]" for s in _SUBTABLES.get(name, ())))

    for top, body in data.items():
        if top not in tops:
            raise ProblemError(src, top, "unknown table", ", ".join(tops + ["data"]))
        walk(top, body)
    return tables


def _read_tables(data, src):
    if not isinstance(data, dict):
        raise ProblemError(src, "(top level)", "must be a table")
    out = {}
    for name, items in _flatten_tables(data, src).items():
        schema = SCHEMA[name]
        conv = {}
        for k, v in items.items():
            if k not in schema:
                allowed = ", ".join(list(schema) + [f"[{name}.{s}]" for s in _SUBTABLES.get(name, ())])
                raise ProblemError(src, f"{name}.{k}", "unknown key", allowed)
            conv[k] = _convert(src, schema[k], v)
        out[name] = conv
    for k in KEYS:
        if not k.required or k.name in out.get(k.table, {}):
            continue
        if k.table in OPTIONAL_TABLES and k.table not in out:
            continue
        raise ProblemError(src, k.path, "required key is missing", k.allowed)
    return out


def _build_truth(t, fields, imu, src):
    """The ``[truth]`` world, or None when the file has no ``[truth.*]`` table."""
    if not any(name == "truth" or name.startswith("truth.") for name in t):
        return None

    def sensor(obj, base):
        try:
            return base.replace(**fields.get(obj, {}))
        except SpecError as e:
            _spec_error(src, obj, e)

    def osc(obj):
        if obj not in fields:
            return None
        try:
            return Oscillation(**fields[obj])
        except SpecError as e:
            _spec_error(src, obj, e)

    kw = dict(fields.get("truth", {}))
    try:
        return Truth(gyro=sensor("truth.gyro", imu.gyro), accel=sensor("truth.accel", imu.accel),
                     sway=osc("truth.sway"), vibration=osc("truth.vibration"), **kw)
    except SpecError as e:
        _spec_error(src, "truth", e)


def _spec_error(src, obj, e):
    """A :class:`SpecError` of a specification object as a :class:`ProblemError` naming the file key."""
    k = by_field(f"{obj}.{e.key}" if obj else e.key)
    if k is None:
        raise ProblemError(src, f"{obj}.{e.key}" if obj else e.key, e.message) from None
    raise ProblemError(src, k.path, e.message, k.allowed) from None


def _build(t, src):
    fields = {}
    for table, items in t.items():
        for name, value in items.items():
            k = SCHEMA[table][name]
            if k.field is None:
                continue
            obj, _, attr = k.field.rpartition(".")
            fields.setdefault(obj, {})[attr] = value

    def spec(obj, **extra):
        kwargs = dict(fields.get(obj, {}), **extra)
        try:
            return _SPECS[obj](**kwargs)
        except SpecError as e:
            _spec_error(src, obj, e)

    site = spec("site")
    gyro, accel = spec("imu.gyro"), spec("imu.accel")
    try:
        imu = Imu(gyro=gyro, accel=accel, **fields.get("imu", {}))
    except SpecError as e:
        _spec_error(src, "imu", e)
    attitude = spec("attitude")
    alignment = spec("alignment")
    mechanism = spec("mechanism")
    extra = {}
    if "axes" not in fields.get("family", {}):
        extra["axes"] = mechanism.axes
    if t.get("family", {}).get("first_angle_free", False):
        if "first_angle_deg" in t.get("family", {}):
            raise ProblemError(src, "family.first_angle_free", "conflicts with family.first_angle_deg",
                               "give one of the two")
        extra["first_angle"] = None
    family = spec("family", **extra)
    objective = spec("objective")
    solver = spec("solver")
    reference = None
    if "reference" in t:
        r = t["reference"]
        for name in ("angles_deg", "dwells_s"):
            if name not in r:
                raise ProblemError(src, f"reference.{name}", "required key is missing", SCHEMA["reference"][name].allowed)
        ref = dict(fields.get("reference", {}))
        ref.setdefault("axes", (mechanism.axes[0],) * len(ref["angles"]))
        try:
            reference = ReferencePlan(**ref)
        except SpecError as e:
            _spec_error(src, "reference", e)
    truth = _build_truth(t, fields, imu, src)
    uncertainty = None
    if "uncertainty" in t:
        u = t["uncertainty"]
        ranges, lists = u.get("ranges", ((), ()))
        try:
            uncertainty = Uncertainty(ranges=ranges, lists=lists, scenarios=u.get("scenarios", ()),
                                      **fields.get("uncertainty", {}))
        except SpecError as e:
            k = SCHEMA["uncertainty"].get(e.key)
            raise ProblemError(src, f"uncertainty.{e.key}", e.message, k.allowed if k else "") from None
    if objective.kind in SCENARIO_OBJECTIVES and uncertainty is None:
        raise ProblemError(src, "objective.kind", f"{objective.kind!r} is taken over the scenarios of an "
                           "[uncertainty] section, and the file has none",
                           "an [uncertainty] section, or another objective kind")
    meta = fields.get("", {})
    name = meta.get("name", Path(src).stem if src else "problem")
    try:
        problem = Problem(name=name, site=site, imu=imu, attitude=attitude, alignment=alignment,
                          mechanism=mechanism, family=family, objective=objective, solver=solver,
                          reference=reference, description=meta.get("description", ""), source=str(src),
                          truth=truth, uncertainty=uncertainty, assumed=tuple(meta.get("assumed", ())))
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
    """Build a :class:`Problem` from a parsed TOML mapping (keys in engineering units).

    The ``[data]`` table (the layout of recorded IMU files, for ``schedopt align``) is
    validated by :func:`schedopt.recording.description_from_dict`, which lists its keys.

    Parameters
    ----------
    data : dict
        Parsed TOML: ``{table: {key: value}}`` with values in the keys' engineering units.
    source : str
        Origin named in error messages and kept as ``Problem.source``; its stem is the
        problem's name when the file gives none.

    Returns
    -------
    Problem
        Validated, in SI units (with ``data`` set when the mapping has a ``[data]`` table).

    Raises
    ------
    ProblemError
        Unknown table or key, wrong type, value out of range, missing required key or an
        incoherent problem, naming the source, the key and what is allowed.
    """
    layout = None
    if isinstance(data, dict) and "data" in data:
        from .recording.description import description_from_dict
        data = dict(data)
        layout = description_from_dict(data.pop("data"), source)
    problem = _build(_read_tables(data, source), source)
    return problem if layout is None else problem.replace(data=layout)


def loads_problem(text, source="<string>"):
    """Parse a problem from TOML text.

    Parameters
    ----------
    text : str
        TOML text of a problem file (a leading byte-order mark is accepted).
    source : str
        Origin named in error messages (see :func:`parse_problem`).

    Returns
    -------
    Problem

    Raises
    ------
    ProblemError
        Invalid TOML, or an invalid problem (:func:`parse_problem`).
    """
    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))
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

    Parameters
    ----------
    path : str or Path
        TOML file, UTF-8 (a leading byte-order mark is accepted).

    Returns
    -------
    dict
        The parsed TOML, values as written (no unit conversion, no validation).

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
        # Editors on some systems start UTF-8 files with a byte-order mark; TOML has none.
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(str(path), "(syntax)", f"not valid TOML: {e}") from None


def reference_schedule(problem, ideal=None):
    """The problem's reference plan as a :class:`Schedule` (None if it has none).

    ``ideal`` overrides ``mechanism.ideal`` (instantaneous rotations).

    Parameters
    ----------
    problem : Problem
    ideal : bool, optional
        Instantaneous rotations (True) or timed by the mechanism (False); None keeps the
        problem's ``mechanism.ideal``.

    Returns
    -------
    Schedule or None
        The ``[reference]`` angles, dwells and axes on the problem's mechanism, or None if
        the problem has no reference plan.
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

    Parameters
    ----------
    problem : Problem
        Supplies the mechanism for a file without one, and the axes allowed.
    path : str or Path
        Schedule JSON file (:meth:`schedopt.schedule.Schedule.save`).
    ideal_rotations : bool
        Replace the stored mechanism by the problem's with instantaneous rotations.

    Returns
    -------
    Schedule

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

    Returns
    -------
    Schedule
        Checked to fit in the fine alignment (``alignment.fine_time``).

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


def _field_value(problem, field):
    obj = problem
    for part in field.split("."):
        if obj is None:
            return None
        obj = getattr(obj, part)
    return obj


def _engineering(k, v):
    if v is None:
        return None
    if k.kind in ("vec3", "vec6", "numlist"):
        return [float(x) / k.factor for x in v]
    if k.kind == "num":
        return float(v) / k.factor
    if k.kind in ("axes", "axes_seq", "keylist"):
        return list(v)
    if k.kind == "weights":
        return dict(v)
    return v


def table_keys_unit(path):
    """Engineering unit of a problem key path (``''`` if none).

    Parameters
    ----------
    path : str
        Dotted problem key, e.g. ``"imu.gyro.arw_dpsh"``.

    Returns
    -------
    str
        The key's unit as written in :data:`schedopt.keys.KEYS`; ``""`` for a unitless or
        unknown key.
    """
    from .keys import BY_PATH
    k = BY_PATH.get(path)
    return k.unit if k is not None else ""


def describe(problem):
    """The problem in engineering units, section by section.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    dict
        ``{section: [(key, value, unit), ...]}`` with the keys of the problem file
        (:data:`schedopt.keys.KEYS`, plus the file it came from and the site's normal
        gravity); used by ``schedopt check``, reports and JSON output.
    """
    out = {}
    for table in TABLES:
        if table == "reference" and problem.reference is None:
            continue
        if table.startswith("truth") and problem.truth is None:
            continue
        if table in ("truth.sway", "truth.vibration") and getattr(problem.truth, table[6:]) is None:
            continue
        if table == "uncertainty" and problem.uncertainty is None:
            continue
        rows = [(k.name, _engineering(k, _field_value(problem, k.field)), k.unit)
                for k in table_keys(table) if k.field is not None]
        if table == "uncertainty":
            u = problem.uncertainty
            for key, lo, hi in u.ranges:
                rows.append((f"ranges.{key}", [lo, hi], table_keys_unit(key)))
            for key, vals in u.lists:
                rows.append((f"ranges.{key}", list(vals), table_keys_unit(key)))
            for label, items in u.scenarios:
                rows.append((f"scenarios.{label}", dict(items), ""))
        if table == "problem":
            rows.append(("source", problem.source, ""))
        if table == "site":
            rows.append(("gravity", problem.site.gravity, "m/s^2"))
        out[table] = rows
    if problem.data is not None:
        out["data"] = [(k, v, "") for k, v in problem.data.to_dict().items()]
    return out


def assumed_values(problem):
    """The values of the problem that its source does not give (``[problem] assumed``).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    list of dict
        ``{"key", "value", "unit"}`` per assumed key, the value in the key's engineering
        unit (a list for a per-axis key) [unit of the key]; empty when nothing is marked.
    """
    from .keys import BY_PATH
    out = []
    for path in problem.assumed:
        k = BY_PATH[path]
        out.append({"key": path, "value": _engineering(k, _field_value(problem, k.field)), "unit": k.unit})
    return out


def format_assumed(problem):
    """One line naming the assumed values, or "" when the problem marks none.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    str
        ``"assumed, not given by the source: imu.gyro.arw_dpsh = 0.0005 deg/sqrt(h), ..."``.
    """
    items = assumed_values(problem)
    if not items:
        return ""

    def text(v):
        if isinstance(v, list):
            return "[" + ", ".join(f"{x:g}" for x in v) + "]" if len(set(v)) > 1 else f"{v[0]:g}"
        return f"{v:g}"

    return ("assumed, not given by the source (the predictions rest on them): "
            + ", ".join(f"{a['key']} = {text(a['value'])} {a['unit']}".rstrip() for a in items))


def with_values(problem, values, source="values"):
    """The problem with some keys set, each validated like a problem file's.

    Parameters
    ----------
    problem : Problem
    values : dict
        ``{problem key: value}`` in the key's engineering unit, e.g.
        ``{"imu.gyro.arw_dpsh": 0.001}``.
    source : str
        Origin named in error messages.

    Returns
    -------
    Problem

    Raises
    ------
    ProblemError
        Unknown key, a value outside its physical range, or an incoherent result.
    """
    from .keys import BY_PATH
    out = problem
    for path, value in values.items():
        k = BY_PATH.get(path)
        if k is None or k.field is None:
            raise ProblemError(source, path, "not a problem key that holds a value",
                               "keys of the problem-file reference (schedopt.keys)")
        si = _convert(source, k, value)
        if k.kind in ("axes", "axes_seq", "weights"):
            si = tuple(si)
        try:
            out = _replace_path(out, k.field.split("."), si)
        except SpecError as e:
            raise ProblemError(source, path, e.message, k.allowed) from None
    return out


def _replace_path(obj, parts, value):
    if len(parts) == 1:
        return obj.replace(**{parts[0]: value})
    return obj.replace(**{parts[0]: _replace_path(getattr(obj, parts[0]), parts[1:], value)})
