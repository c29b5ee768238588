"""Study files: a base problem, fixed changes and the axes to sweep.

A study file is TOML::

    [study]
    name = "latitude_positions"
    base = "../problems/paper_two_position.toml"   # relative to the study file
    seed = 7                                       # study seed (point seeds derive from it)
    simulate = false                               # also run the Monte Carlo simulator
    runs = 100                                     # Monte Carlo runs per point

    [set]                                          # changes applied to every point
    "objective.kind" = "heading"

    [sweep]                                        # full Cartesian product, first axis outermost
    "site.latitude_deg" = [0, 20, 40, 60, 80]
    "alignment.fine_s" = {start = 60, stop = 900, num = 8}
    "family.positions" = [1, 2, 3]
    "mechanism.axes" = [["z"], ["z", "x"]]
    "imu.grade" = ["navigation", "tactical"]

    [grades.navigation]                            # a named set of imu.* values
    "gyro.bias_dph" = 0.005
    "accel.bias_ug" = 30.0

    [grades.tactical]
    "gyro.bias_dph" = 0.5
    "gyro.arw_dpsh" = 0.02
    "accel.bias_ug" = 100.0

    [[marks]]                                      # published values drawn on the figures
    label = "experiment"
    axis = "alignment.fine_s"
    x = 240.0
    heading_sigma_arcsec = 36.4
    positions = 2

Keys are the problem-file keys (engineering units), quoted dotted (``"site.latitude_deg"``)
or nested (``site = {latitude_deg = [...]}``). A range is ``{start, stop, num}``
(``num`` evenly spaced values, both ends included) or ``{start, stop, step}`` (stop
included when it falls on the grid). Every point is built by changing the base
problem's TOML data and parsing it again with :func:`schedopt.problem.parse_problem`,
so all validation is the problem parser's; errors name the study file and the study
key. The base problem's ``[reference]`` plan is dropped for study points: it was
written for the base alignment time and would not fit a swept one.
Every point, ``family.positions = 1`` (single-position alignment) included, is
designed by :func:`schedopt.design.design` with the point's seed.
"""

import copy
import hashlib
import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..keys import BY_PATH
from ..problem import SCHEMA, ProblemError, parse_problem, read_toml

#: Sweep key that selects a named ``[grades.<name>]`` table of imu.* values.
GRADE_AXIS = "imu.grade"
_STUDY_KEYS = {"name": "a string", "description": "a string", "base": "a path to a problem file",
               "seed": "an integer >= 0", "simulate": "true or false", "runs": "an integer >= 1"}
_TOP = ("study", "set", "sweep", "grades", "marks", "uncertainty")
_RANGE_KEYS = {"start", "stop", "num", "step"}
_MARK_KEYS = {"label": "a string", "axis": "a sweep axis", "x": "a number",
              "heading_sigma_arcsec": "a number > 0", "positions": "an integer >= 1"}


def key_unit(key):
    """Engineering unit of a problem key (``''`` when it has none or is not a problem key).

    Parameters
    ----------
    key : str
        Dotted problem key, e.g. ``"site.latitude_deg"``.

    Returns
    -------
    str
        The key's unit from :data:`schedopt.keys.BY_PATH` (``"deg"``, ``"s"``, ...) or ``""``.
    """
    k = BY_PATH.get(key)
    return k.unit if k is not None else ""


def canonical_json(obj):
    """JSON text that depends only on the value: sorted keys, no spaces.

    Parameters
    ----------
    obj : object
        JSON-serialisable value (no NaN or infinity).

    Returns
    -------
    str
        Compact JSON with sorted keys.

    Raises
    ------
    ValueError
        ``obj`` holds NaN or infinity.
    """
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _digest(obj):
    return hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Axis:
    """One swept problem key.

    Parameters
    ----------
    key : str
        Dotted problem key (or :data:`GRADE_AXIS`).
    values : tuple
        Values in engineering units, in sweep order.
    unit : str
        Engineering unit of the values.
    """

    key: str
    values: tuple
    unit: str = ""


@dataclass(frozen=True)
class Mark:
    """A published value drawn as a marker on the heading-sigma figure.

    Parameters
    ----------
    label : str
        Legend label of the marker.
    axis : str
        Sweep axis the marker's ``x`` is a value of.
    x : float
        Value on that axis [its unit].
    heading_sigma_arcsec : float
        Heading 1-sigma [arcsec].
    positions : int or None
        Number of positions it belongs to (colour of its line); None, or a number that
        is not a ``family.positions`` value of the sweep, draws it black.
    """

    label: str
    axis: str
    x: float
    heading_sigma_arcsec: float
    positions: int | None = None


@dataclass(frozen=True)
class StudyPoint:
    """One point of a study.

    Parameters
    ----------
    index : int
        Position in the sweep order (row of the result table).
    id : str
        Stable identity: hash of the point's problem changes (16 hex digits).
    seed : int
        Seed of the point's designer and simulator, from the study seed and ``id``.
    params : dict
        ``{axis key: value}`` as written in the study file.
    overrides : dict
        ``{problem key: value}``: the changes applied to the base problem data
        (grades expanded).
    """

    index: int
    id: str
    seed: int
    params: dict
    overrides: dict


@dataclass(frozen=True)
class Study:
    """A parsed, validated study.

    Parameters
    ----------
    path : str
        Study file.
    name, description : str
        ``study.name`` (default: the study file's stem) and ``study.description``
        (default ``""``).
    base_path : str
        Base problem file.
    base_data : dict
        Base problem TOML data with ``[set]`` applied, ``[reference]`` removed and
        the study's ``[uncertainty]`` table, if any, in place of the base's.
    seed : int
        Study seed.
    simulate : bool
        Run the Monte Carlo simulator on every designed schedule.
    runs : int
        Monte Carlo runs per point.
    axes : tuple of Axis
        Swept keys, outermost first.
    fixed : dict
        ``[set]`` changes ``{problem key: value}``.
    grades : dict
        ``{grade name: {problem key: value}}``.
    marks : tuple of Mark
        ``[[marks]]`` published values for the figures.
    points : Points
        The Cartesian product of the axes, in sweep order: a sequence built on demand
        (``len``, iteration, indexing), so a study of millions of points costs no memory
        until its points are used.
    fingerprint : str
        Hash of everything but the sweep that decides a point's result (base data,
        ``[set]``, study seed, simulation settings): results recorded under
        another fingerprint belong to another study (16 hex digits).
    """

    path: str
    name: str
    description: str
    base_path: str
    base_data: dict
    seed: int
    simulate: bool
    runs: int
    axes: tuple
    fixed: dict
    grades: dict
    marks: tuple
    points: "Points" = field(repr=False)
    fingerprint: str = ""

    @property
    def axis_keys(self):
        """Swept keys in sweep order."""
        return tuple(a.key for a in self.axes)

    def point_data(self, point):
        """Problem TOML data (engineering units) of a point.

        Parameters
        ----------
        point : StudyPoint
            A point of this study.

        Returns
        -------
        dict
            A deep copy of :attr:`base_data` with the point's overrides applied.
        """
        data = copy.deepcopy(self.base_data)
        for key, value in point.overrides.items():
            _assign(data, key, value)
        return data

    def problem(self, point):
        """The validated :class:`~schedopt.spec.Problem` of a point.

        Parameters
        ----------
        point : StudyPoint
            A point of this study.

        Returns
        -------
        schedopt.spec.Problem
            :func:`schedopt.problem.parse_problem` of :meth:`point_data` (SI inside).
        """
        return parse_problem(self.point_data(point), self.base_path)

    def task(self, point):
        """Picklable, self-contained description of a point's work (sent to workers).

        Workers need schedopt importable but no access to the study or problem files.

        Parameters
        ----------
        point : StudyPoint
            A point of this study.

        Returns
        -------
        dict
            ``index``, ``id``, ``seed``, ``data`` (:meth:`point_data`), ``source`` (the
            base problem file, for messages), ``simulate`` and ``runs``: the input of
            :func:`schedopt.study.point.run_task`.
        """
        return {"index": point.index, "id": point.id, "seed": point.seed,
                "data": self.point_data(point), "source": self.base_path,
                "simulate": self.simulate, "runs": self.runs}


#: Studies with at most this many points are validated point by point when read; larger
#: ones are validated as their points are used (``study --dry-run`` streams them).
EAGER_POINTS = 10000


class Points:
    """The points of a study in sweep order, built on demand.

    Point ``i`` is the ``i``-th combination of the axis values (first axis outermost).

    Parameters
    ----------
    axes : tuple of Axis
        Swept keys, outermost first.
    grades : dict
        ``{grade name: {problem key: value}}``.
    seed : int
        Study seed.
    origin : dict
        ``{problem key: study key}`` of the ``[set]`` changes (named in error messages).
    source : str, optional
        Study file (named in error messages; default ``"study"``).
    check : callable, optional
        ``check(point, where)`` validates a point (raises ProblemError); called when a
        point is built by :meth:`validated`.
    """

    def __init__(self, axes, grades, seed, origin, source="study", check=None):
        self._src = source
        self._axes = tuple(axes)
        self._grades = grades
        self._seed = seed
        self._origin = dict(origin)
        self._check = check
        self._len = 1
        for a in self._axes:
            self._len *= len(a.values)

    def __len__(self):
        return self._len

    def _combo(self, index):
        out = []
        for a in reversed(self._axes):
            index, r = divmod(index, len(a.values))
            out.append(a.values[r])
        return tuple(reversed(out))

    def build(self, index):
        """Point ``index`` and where each of its values was set (for error messages).

        Parameters
        ----------
        index : int
            Position in the sweep order, ``0 <= index < len(self)`` (not checked here).

        Returns
        -------
        point : StudyPoint
            The point, with its id and seed.
        where : dict
            ``{problem key: study key}`` of every change, ``[set]`` changes included
            (``sweep.<key>``, ``set.<key>``, ``grades.<name>.<key>``).
        """
        combo = self._combo(index)
        params = dict(zip((a.key for a in self._axes), combo))
        overrides, where = {}, dict(self._origin)
        for k, v in params.items():
            if k == GRADE_AXIS:
                for gk, gv in self._grades[v].items():
                    overrides[gk] = gv
                    where[gk] = f"grades.{v}.{gk[len('imu.'):]}"
            else:
                overrides[k] = v
                where[k] = f"sweep.{k}"
        pid = _digest(overrides)[:16]
        return StudyPoint(index, pid, _point_seed(self._seed, pid), params, overrides), where

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self._len))]
        if index < 0:
            index += self._len
        if not 0 <= index < self._len:
            raise IndexError("study point index out of range")
        return self.build(index)[0]

    def __iter__(self):
        for i in range(self._len):
            yield self.build(i)[0]

    def validated(self):
        """Iterate the points, validating each with the problem parser and checking that no two
        points are the same problem; raises :class:`~schedopt.problem.ProblemError` naming the
        study key and the point.

        Yields
        ------
        StudyPoint
            Each point in sweep order, once it has passed the checks.
        """
        first = {}
        for i in range(self._len):
            point, where = self.build(i)
            if self._check is not None:
                self._check(point, where)
            if point.id in first:
                q = self[first[point.id]]
                raise ProblemError(self._src, "sweep",
                                   f"points {q.index} and {point.index} are the same problem ({q.params} and "
                                   f"{point.params})", "axis values (and grades) that change the problem")
            first[point.id] = i
            yield point


def _bad(src, key, msg, allowed=""):
    raise ProblemError(src, key, msg, allowed)


def _is_num(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _assign(data, key, value):
    *tables, name = key.split(".")
    node = data
    for t in tables:
        node = node.setdefault(t, {})
    node[name] = copy.deepcopy(value)


def _tables_text():
    return ", ".join(t for t in SCHEMA if t != "reference")


def _flatten(node, prefix, src, where, extra_keys=()):
    """Problem-key leaves of a (possibly nested) table of dotted keys.

    A path that names a problem table recurses; a path ``table.key`` whose key the
    table knows (or one of ``extra_keys``) is a leaf, whatever its value.
    """
    out = {}
    for k, v in node.items():
        path = prefix + tuple(k.split("."))
        dotted = ".".join(path)
        table, name = ".".join(path[:-1]), path[-1]
        if dotted in extra_keys:
            leaf = True
        elif dotted in SCHEMA:
            if not isinstance(v, dict):
                _bad(src, f"{where}.{dotted}", "is a table of the problem, not a key",
                     "keys " + ", ".join(f"{dotted}.{x}" for x in SCHEMA[dotted]))
            out.update(_flatten(v, path, src, where, extra_keys))
            continue
        elif table in SCHEMA:
            if name not in SCHEMA[table]:
                allowed = [f"{table}.{x}" for x in SCHEMA[table]]
                allowed += [x for x in extra_keys if x.startswith(table + ".")]
                _bad(src, f"{where}.{dotted}", "unknown problem key", ", ".join(allowed))
            leaf = True
        else:
            _bad(src, f"{where}.{dotted}", "unknown problem table", _tables_text())
        if leaf:
            if dotted.startswith("reference."):
                _bad(src, f"{where}.{dotted}", "the [reference] plan is not used by studies",
                     "keys of the other problem tables")
            if dotted in out:
                _bad(src, f"{where}.{dotted}", "given twice")
            out[dotted] = v
    return out


def _round_value(v):
    # Range arithmetic leaves binary residue (60 + 3 * 90.0000000001); 12 digits keep
    # the value the user meant and a stable point id.
    return float(f"{v:.12g}")


def _range_values(spec, src, key):
    unknown = set(spec) - _RANGE_KEYS
    if unknown:
        _bad(src, key, f"unknown range key {sorted(unknown)[0]!r}", "start, stop and num or step")
    for k in ("start", "stop"):
        if k not in spec:
            _bad(src, f"{key}.{k}", "required range key is missing", "a number")
        if not _is_num(spec[k]) or not np.isfinite(spec[k]):
            _bad(src, f"{key}.{k}", "must be a finite number")
    if ("num" in spec) == ("step" in spec):
        _bad(src, key, "a range needs exactly one of num and step", "{start, stop, num} or {start, stop, step}")
    start, stop = spec["start"], spec["stop"]
    integral = isinstance(start, int) and isinstance(stop, int)
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            _bad(src, f"{key}.num", "must be an integer >= 1")
        if num == 1 and start != stop:
            _bad(src, f"{key}.num", "one value needs start == stop", "an integer >= 2")
        values = np.linspace(start, stop, num)
    else:
        step = spec["step"]
        if not _is_num(step) or not np.isfinite(step) or step == 0:
            _bad(src, f"{key}.step", "must be a non-zero number")
        if (stop - start) * step < 0:
            _bad(src, f"{key}.step", "has the wrong sign for start -> stop", "a step towards stop")
        count = int(np.floor((stop - start) / step * (1 + 1e-12) + 1e-9)) + 1
        if count > 100000:
            _bad(src, f"{key}.step", f"gives {count} values", "at most 100000 values")
        values = start + step * np.arange(count)
        integral = integral and isinstance(step, int)
    if integral and np.all(values == np.round(values)):
        return [int(round(v)) for v in values]
    return [_round_value(v) for v in values]


def _axis(key, value, src, grades):
    where = f"sweep.{key}"
    if isinstance(value, dict):
        values = _range_values(value, src, where)
    elif isinstance(value, list):
        if not value:
            _bad(src, where, "needs at least one value", "a non-empty list or a range")
        values = value
    else:
        _bad(src, where, "must be a list of values or a range",
             "[v1, v2, ...], {start, stop, num} or {start, stop, step}")
    seen = set()
    for v in values:
        c = canonical_json(v)
        if c in seen:
            _bad(src, where, f"value {v!r} appears twice", "distinct values")
        seen.add(c)
    if key == GRADE_AXIS:
        for v in values:
            if not isinstance(v, str) or v not in grades:
                _bad(src, where, f"unknown grade {v!r}",
                     ", ".join(grades) if grades else "names of [grades.<name>] tables (none defined)")
    return Axis(key, tuple(values), key_unit(key))


def _grades(body, src):
    if not isinstance(body, dict):
        _bad(src, "grades", "must be a table of [grades.<name>] tables")
    out = {}
    for name, table in body.items():
        if not isinstance(table, dict):
            _bad(src, f"grades.{name}", "must be a table of imu.* keys")
        flat = {}
        for k, v in table.items():
            # Keys are relative to [imu] ("gyro.bias_dph"); a full "imu.gyro.bias_dph" is accepted too.
            prefix = () if k == "imu" or k.startswith("imu.") else ("imu",)
            head = k.split(".")[0]
            if head != "imu" and (head in SCHEMA or any(t.startswith(head + ".") for t in SCHEMA)):
                _bad(src, f"grades.{name}.{k}", "a grade sets IMU keys only",
                     "keys of [imu], [imu.gyro], [imu.accel], e.g. gyro.bias_dph")
            for fk, fv in _flatten({k: v}, prefix, src, f"grades.{name}").items():
                if not fk.startswith("imu."):
                    _bad(src, f"grades.{name}.{k}", "a grade sets IMU keys only", "imu.*, imu.gyro.*, imu.accel.*")
                if fk in flat:
                    _bad(src, f"grades.{name}.{k}", "given twice")
                flat[fk] = fv
        if not flat:
            _bad(src, f"grades.{name}", "sets nothing", "imu.* keys")
        out[name] = flat
    return out


def _marks(body, src, axis_keys):
    if not isinstance(body, list) or not all(isinstance(m, dict) for m in body):
        _bad(src, "marks", "must be an array of tables ([[marks]])")
    out = []
    for i, m in enumerate(body):
        where = f"marks[{i}]"
        for k in m:
            if k not in _MARK_KEYS:
                _bad(src, f"{where}.{k}", "unknown key", ", ".join(_MARK_KEYS))
        for k in ("label", "axis", "x", "heading_sigma_arcsec"):
            if k not in m:
                _bad(src, f"{where}.{k}", "required key is missing", _MARK_KEYS[k])
        if not isinstance(m["label"], str):
            _bad(src, f"{where}.label", "must be a string")
        if m["axis"] not in axis_keys:
            _bad(src, f"{where}.axis", f"{m['axis']!r} is not a sweep axis", ", ".join(axis_keys) or "(no axes)")
        if not _is_num(m["x"]) or not np.isfinite(m["x"]):
            _bad(src, f"{where}.x", "must be a finite number")
        h = m["heading_sigma_arcsec"]
        if not _is_num(h) or not np.isfinite(h) or h <= 0:
            _bad(src, f"{where}.heading_sigma_arcsec", "must be a number > 0")
        pos = m.get("positions")
        if pos is not None and (not isinstance(pos, int) or isinstance(pos, bool) or pos < 1):
            _bad(src, f"{where}.positions", "must be an integer >= 1")
        out.append(Mark(m["label"], m["axis"], float(m["x"]), float(h), pos))
    return tuple(out)


def _point_seed(study_seed, point_id):
    ss = np.random.SeedSequence(entropy=study_seed, spawn_key=(int(point_id, 16),))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def parse_study(data, source, base_dir=None):
    """Build a :class:`Study` from parsed study TOML.

    Parameters
    ----------
    data : dict
        Parsed TOML of the study file.
    source : str
        Study file name, used in error messages.
    base_dir : str or Path, optional
        Folder the ``base`` path is relative to (default: the study file's folder).

    Returns
    -------
    Study
        The validated study; up to :data:`EAGER_POINTS` points are all checked by the
        problem parser, larger studies only their first point.

    Raises
    ------
    ProblemError
        With the study file, the study key and what is allowed; a point that the
        problem parser rejects is reported under the study key that set the value.
    """
    src = str(source)
    for top in data:
        if top not in _TOP:
            _bad(src, top, "unknown table", ", ".join(_TOP))
    head = data.get("study")
    if not isinstance(head, dict):
        _bad(src, "study", "required table [study] is missing", "[study] with base = \"PROBLEM.toml\"")
    for k in head:
        if k not in _STUDY_KEYS:
            _bad(src, f"study.{k}", "unknown key", ", ".join(_STUDY_KEYS))
    if "base" not in head:
        _bad(src, "study.base", "required key is missing", _STUDY_KEYS["base"])
    for k in ("name", "description", "base"):
        if k in head and not isinstance(head[k], str):
            _bad(src, f"study.{k}", "must be a string")
    seed = head.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        _bad(src, "study.seed", "must be an integer >= 0")
    simulate = head.get("simulate", False)
    if not isinstance(simulate, bool):
        _bad(src, "study.simulate", "must be true or false")
    runs = head.get("runs", 100)
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        _bad(src, "study.runs", "must be an integer >= 1")

    base_dir = Path(base_dir) if base_dir is not None else Path(src).parent
    base_path = Path(head["base"])
    if not base_path.is_absolute():
        base_path = Path(os.path.normpath(base_dir / base_path))
    try:
        base_text = base_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        _bad(src, "study.base", f"cannot read {str(base_path)!r} ({getattr(e, 'strerror', None) or e})",
             _STUDY_KEYS["base"])
    try:
        base_data = tomllib.loads(base_text)
    except tomllib.TOMLDecodeError as e:
        raise ProblemError(str(base_path), "(syntax)", f"not valid TOML: {e}") from None
    parse_problem(base_data, str(base_path))  # the base's own errors name the base file
    base_data.pop("reference", None)

    grades = _grades(data.get("grades", {}), src)
    set_body = data.get("set", {})
    if not isinstance(set_body, dict):
        _bad(src, "set", "must be a table of problem keys")
    fixed = _flatten(set_body, (), src, "set")
    sweep_body = data.get("sweep", {})
    if not isinstance(sweep_body, dict):
        _bad(src, "sweep", "must be a table of axes")
    flat = _flatten(sweep_body, (), src, "sweep", extra_keys=(GRADE_AXIS,))
    axes = tuple(_axis(k, v, src, grades) for k, v in flat.items())
    axis_keys = [a.key for a in axes]
    for k in fixed:
        if k in axis_keys:
            _bad(src, f"set.{k}", "is also a sweep axis", "a key either in [set] or in [sweep]")
    origin = {k: f"set.{k}" for k in fixed}
    if GRADE_AXIS in axis_keys:
        for name, table in grades.items():
            for k in table:
                if k in axis_keys or k in fixed:
                    _bad(src, f"grades.{name}.{k}", "is also set by [sweep] or [set]",
                         "a key in one place only")
    marks = _marks(data.get("marks", []), src, axis_keys)

    for k, v in fixed.items():
        _assign(base_data, k, v)
    if "uncertainty" in data:
        # A study's [uncertainty] applies to every point (checked by the problem parser with the points).
        base_data["uncertainty"] = copy.deepcopy(data["uncertainty"])
    fingerprint = _digest({"base": base_data, "seed": seed, "simulate": simulate,
                           "runs": runs if simulate else None})

    def check(point, where):
        _check_point(src, base_data, base_path, point, where)

    points = Points(axes, grades, seed, origin, src, check)
    if len(points) <= EAGER_POINTS:
        for _ in points.validated():
            pass
    else:
        check(*points.build(0))
    return Study(path=src, name=head.get("name", Path(src).stem), description=head.get("description", ""),
                 base_path=str(base_path), base_data=base_data, seed=seed, simulate=simulate, runs=runs,
                 axes=axes, fixed=fixed, grades=grades, marks=marks, points=points,
                 fingerprint=fingerprint[:16])


def _check_point(src, base_data, base_path, point, where):
    data = copy.deepcopy(base_data)
    for k, v in point.overrides.items():
        _assign(data, k, v)
    try:
        parse_problem(data, str(base_path))
    except ProblemError as e:
        key = where.get(e.key)
        if key is None:
            # A combination fails (e.g. family.axes not on a swept mechanism): name the
            # problem key and the point.
            key = f"{e.key} (base problem {base_path})"
        desc = ", ".join(f"{k} = {v!r}" for k, v in point.params.items())
        raise ProblemError(src, key, f"{e.message} at point {point.index} ({desc})", e.allowed) from None


def load_study(path):
    """Read and validate a study file.

    Parameters
    ----------
    path : str or Path
        Study TOML file; its ``base`` problem path is relative to the file's folder.

    Returns
    -------
    Study
        As :func:`parse_study`.

    Raises
    ------
    ProblemError
        With the study file, the key and what is allowed.
    """
    return parse_study(read_toml(path), str(Path(path)))
