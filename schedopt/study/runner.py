"""Run a study: every point once, recorded as it finishes, resumable.

Files in the output folder ``DIR``:

``points.jsonl``
    The journal: one JSON object per finished point, appended (flushed and
    fsynced) the moment the point finishes. On start the journal is read and the
    points it holds are skipped; a truncated last line (a run killed mid-write) is
    cut off and its point computed again. Points whose computation raised (status
    ``error``) are retried.
``results.csv``
    Tidy table, one row per point in sweep order, written at the end from the
    journal. It holds no timing, so the same study gives the same bytes whatever
    the backend, the number of workers or the interruptions.
``timing.csv``
    Wall times per point [s] (they differ from run to run).
``results.json``
    Metadata: study, base problem, sweep, seeds, versions, column units, the run.
``*.png``
    Summary figures (:mod:`schedopt.study.figures`).
"""

import csv
import io
import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from .._io import atomic_write_text
from ..problem import ProblemError
from ..spec import Family
from .backends import make_backend
from .._io import jsonable
from .point import ERROR, run_task
from .spec import EAGER_POINTS, canonical_json
from .._progress import Progress

JOURNAL = "points.jsonl"
TABLE = "results.csv"
TIMING = "timing.csv"
METADATA = "results.json"
_LOCK = ".lock"
#: Statuses counted as failed points.
FAILED_STATUSES = ("failed", ERROR)


class Journal:
    """Append-only record of finished points (``points.jsonl``).

    Parameters
    ----------
    path : str or Path
        The journal file.
    """

    def __init__(self, path):
        self.path = Path(path)
        self._file = None

    def read(self):
        """Records in file order, after cutting off a truncated last line.

        Returns
        -------
        records : list of dict
            The valid records (JSON objects with a string ``id``); empty without a file.
        ignored : int
            Lines that were not valid records (a truncated tail included).
        """
        if not self.path.exists():
            return [], 0
        data = self.path.read_bytes()
        ignored = 0
        end = data.rfind(b"\n") + 1
        if end < len(data):
            # The tail after the last newline is a record cut by a kill: drop it so the
            # next append starts on a fresh line; its point is computed again.
            with open(self.path, "r+b") as f:
                f.truncate(end)
                f.flush()
                os.fsync(f.fileno())
            ignored += 1
        records = []
        for line in data[:end].splitlines():
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                ignored += 1
                continue
            if isinstance(rec, dict) and isinstance(rec.get("id"), str):
                records.append(rec)
            else:
                ignored += 1
        return records, ignored

    def append(self, record):
        """Append one record durably (flush and fsync before returning).

        Parameters
        ----------
        record : dict
            JSON-ready point record (no NaN or infinity), written as one line.
        """
        if self._file is None:
            new = not self.path.exists()
            self._file = open(self.path, "a", encoding="utf-8")
            if new:
                _fsync_dir(self.path.parent)
        self._file.write(json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self):
        """Flush and close the journal file."""
        if self._file is not None:
            self._file.close()
            self._file = None


def _fsync_dir(path):
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class _Lock:
    """Exclusive advisory lock on the output folder: one run writes a journal at a time."""

    def __init__(self, folder):
        self.path = Path(folder) / _LOCK
        self._fd = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return self
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._fd)
            self._fd = None
            raise ProblemError(str(self.path.parent), "--out", "another schedopt study is writing to this folder",
                               "a folder no running study uses") from None
        return self

    def __exit__(self, *exc):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


@dataclass
class StudyResult:
    """Outcome of :func:`run_study`.

    Parameters
    ----------
    study : Study
        The study that was run.
    out_dir : Path
        Output folder.
    records : list of dict
        One journal record per point, in sweep order.
    computed : int
        Points computed by this run.
    skipped : int
        Points found in the journal and not recomputed.
    failed : int
        Points with status ``failed`` or ``error``.
    backend : str
        ``serial``, ``process`` or ``dask``.
    workers : int
        Workers of the backend (Dask: workers connected to the scheduler).
    wall_s : float
        Wall time of the run [s].
    files : dict
        ``{role: path}`` of the files written.
    """

    study: object
    out_dir: Path
    records: list
    computed: int
    skipped: int
    failed: int
    backend: str
    workers: int
    wall_s: float
    files: dict = field(default_factory=dict)

    @property
    def status_counts(self):
        """``{status: number of points}``."""
        out = {}
        for r in self.records:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return dict(sorted(out.items()))

    def to_dict(self):
        """JSON summary (what ``schedopt study --json`` prints).

        Returns
        -------
        dict
            ``study`` (file), ``name``, ``out``, ``points``, ``finished`` (computed),
            ``skipped``, ``failed``, ``status`` (:attr:`status_counts`), ``backend``,
            ``workers``, ``files`` (paths as strings) and ``wall_s`` [s].
        """
        return {"study": self.study.path, "name": self.study.name, "out": str(self.out_dir),
                "points": len(self.records), "finished": self.computed, "skipped": self.skipped,
                "failed": self.failed, "status": self.status_counts, "backend": self.backend,
                "workers": self.workers, "files": {k: str(v) for k, v in self.files.items()},
                "wall_s": self.wall_s}


def _record(study, point, result, error):
    if error is not None:
        result = {"status": ERROR, "message": f"{type(error).__name__}: {error}", "objective": None,
                  "objective_value": None, "objective_unit": "",
                  "schedule": None, "metrics": None, "solver": None, "simulation": None,
                  "timing": {"wall_s": None, "design_s": None, "simulate_s": None}}
    rec = {"id": point.id, "index": point.index, "fingerprint": study.fingerprint, "seed": point.seed,
           "params": jsonable(point.params)}
    rec.update(result)
    return rec


def run_study(study, out_dir, workers=None, scheduler=None, client=None, progress=None):
    """Compute every point of a study that is not already recorded in ``out_dir``.

    Parameters
    ----------
    study : Study
        From :func:`schedopt.study.load_study`.
    out_dir : str or Path
        Output folder (created); a folder holding a journal of the same study is resumed.
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``; 1 runs in this process).
    scheduler : str, optional
        Dask distributed scheduler address; runs the points on that cluster.
    client : distributed.Client, optional
        Existing Dask client (instead of ``scheduler``).
    progress : bool, optional
        True / False / None (default: a bar on a terminal, periodic lines otherwise;
        :mod:`schedopt._progress`).

    Returns
    -------
    StudyResult
        All points' records in sweep order and the files written.

    Raises
    ------
    ProblemError
        The folder holds results of a different study (another fingerprint), or
        another run is writing to it, or both ``scheduler`` and ``client`` are given.
    """
    if scheduler is not None and client is not None:
        raise ProblemError("command line", "--scheduler", "give a scheduler address or a client, not both")
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    journal = Journal(out / JOURNAL)
    with _Lock(out):
        records, _ = journal.read()
        done = {}
        for rec in records:
            if rec.get("fingerprint") != study.fingerprint:
                raise ProblemError(str(journal.path), "fingerprint",
                                   f"holds points of another study (fingerprint {rec.get('fingerprint')!r}, "
                                   f"this study {study.fingerprint!r}): the base problem, [set], seed or "
                                   "simulation settings differ",
                                   "a new --out folder, or remove the journal to start over")
            done[rec["id"]] = rec  # the last record of a point wins (an error retried later)
        # Every point is checked by the problem parser before any work (small studies were
        # checked when read).
        points = list(study.points.validated() if len(study.points) > EAGER_POINTS else study.points)
        wanted = {p.id for p in points}
        kept = {k: r for k, r in done.items() if r.get("status") != ERROR}
        pending = [p for p in points if p.id not in kept]
        skipped = sum(1 for k in kept if k in wanted)
        backend = make_backend(workers, scheduler, client, pending=len(pending))
        by_id = {p.id: p for p in points}
        computed = 0
        bar = Progress(len(points), study.name, progress, unit="point", initial=skipped)
        try:
            tasks = (study.task(p) for p in pending)
            for task, result, error in backend.map_unordered(run_task, tasks):
                rec = _record(study, by_id[task["id"]], result, error)
                journal.append(rec)
                done[rec["id"]] = rec
                computed += 1
                bar.update(1)
        except BaseException:
            # Interrupted: what is recorded stays recorded; do not wait for running points.
            backend.close(abort=True)
            raise
        else:
            backend.close()
        finally:
            journal.close()
            bar.close()
        # Index and values as this study file names them (a longer sweep shifts the
        # indices, a renamed grade its name); the results belong to the id.
        rows = [dict(done[p.id], index=p.index, params=jsonable(p.params)) for p in points]
        failed = sum(1 for r in rows if r["status"] in FAILED_STATUSES)
        result = StudyResult(study, out, rows, computed, skipped, failed, backend.name, backend.workers, 0.0)
        result.files = write_outputs(study, rows, out)
        result.wall_s = time.perf_counter() - t0
        _write_metadata(study, result)
    return result


# -- tables ------------------------------------------------------------------------

def _max_positions(study):
    default = Family().positions
    return max((study.point_data(p).get("family", {}).get("positions", default) for p in study.points),
               default=default)


def _min_time_study(study):
    """True when the study's points are minimum-time designs (``objective.min_time`` set or swept)."""
    fixed = (study.base_data.get("objective") or {}).get("min_time", False)
    swept = any(a.key == "objective.min_time" and any(a.values) for a in study.axes)
    return bool(fixed) or swept


def columns(study):
    """Columns of ``results.csv``: ``[(name, unit, description)]``; a study of minimum-time
    designs also has ``min_time_s`` and ``best_at_bound_arcsec``.

    Parameters
    ----------
    study : Study
        The study: its axes, largest number of positions and ``simulate`` decide the
        columns.

    Returns
    -------
    list of tuple of str
        ``(name, unit, description)`` in table order; the unit is ``""`` for
        dimensionless or text columns.
    """
    cols = [("point", "", "index of the point in sweep order"),
            ("id", "", "stable point id (hash of the point's problem changes)")]
    for a in study.axes:
        cols.append((a.key, a.unit, "swept problem key" + (" (named [grades] table)" if a.key == "imu.grade" else "")))
    cols += [("seed", "", "seed of the point's designer and simulator"),
             ("status", "", "optimal, locally_optimal, infeasible, failed (designer) or error (the point raised)"),
             ("objective", "", "objective kind the schedule was designed for"),
             ("objective_value", "", "the designer's objective on the schedule (unit in objective_unit)"),
             ("objective_unit", "", "unit of objective_value"),
             ("positions", "", "number of positions of the schedule")]
    k = _max_positions(study)
    cols += [(f"angle_{i}_deg", "deg", f"index angle of position {i}") for i in range(1, k + 1)]
    cols += [(f"dwell_{i}_s", "s", f"dwell at position {i}") for i in range(1, k + 1)]
    cols += [("axes", "", "gimbal axis of every position, ';'-joined"),
             ("rotation_s", "s", "time spent rotating"),
             ("total_s", "s", "schedule duration"),
             ("horizontal_drift_residual", "", "r: 1 for one level position, 0 for cancelled horizontal drift"),
             ("heading_sigma_arcsec", "arcsec", "predicted heading 1-sigma at the end of fine alignment"),
             ("pitch_sigma_arcsec", "arcsec", "predicted pitch 1-sigma"),
             ("roll_sigma_arcsec", "arcsec", "predicted roll 1-sigma"),
             ("observability_rank", "", "rank of the observability matrix"),
             ("min_observability_degree", "", "weakest SVD observability degree"),
             ("solver_starts", "", "designer starts"),
             ("solver_iterations", "", "designer iterations")]
    if _min_time_study(study):
        cols += [("min_time_s", "s", "minimum-time design: the shortest fine alignment meeting the heading target "
                                     "(empty when no time up to the bound meets it)"),
                 ("best_at_bound_arcsec", "arcsec", "minimum-time design: the best heading 1-sigma reachable "
                                                    "within the bound alignment.fine_s")]
    if study.simulate:
        cols += [("sim_runs", "", "Monte Carlo runs")]
        cols += [(f"sim_{q}_{s}_arcsec", "arcsec", f"Monte Carlo {q} error {s}")
                 for q in ("heading", "pitch", "roll") for s in ("mean", "std", "rms", "one_sigma")]
        cols += [("sim_nees_mean", "", "mean normalised estimation error squared of the full state"),
                 ("sim_nees_consistent", "", "the mean NEES lies within its 95 % chi-square bounds")]
    cols.append(("message", "", "designer or error message"))
    return cols


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return ";".join(_cell(x) for x in v)
    if isinstance(v, dict):
        return canonical_json(v)
    return str(v)


def row(study, rec, max_positions=None):
    """One table row ``{column: value}`` from a journal record.

    ``max_positions`` (the number of angle/dwell columns) defaults to the study's largest N.

    Parameters
    ----------
    study : Study
        The study the record belongs to.
    rec : dict
        Journal record of one point.
    max_positions : int, optional
        Number of ``angle_<i>_deg`` / ``dwell_<i>_s`` columns; None: the study's
        largest number of positions.

    Returns
    -------
    dict
        ``{column name: value}`` for the columns of :func:`columns`, in the table's
        units (angles [deg], times [s], sigmas [arcsec]); None for a missing value.
    """
    sched = rec.get("schedule") or {}
    pos = sched.get("positions", [])
    met = rec.get("metrics") or {}
    sig = met.get("predicted_sigma_arcsec") or {}
    sol = rec.get("solver") or {}
    r = {"point": rec["index"], "id": rec["id"]}
    for a in study.axes:
        r[a.key] = rec["params"].get(a.key)
    r.update(seed=rec["seed"], status=rec["status"], objective=rec.get("objective"),
             objective_value=rec.get("objective_value"), objective_unit=rec.get("objective_unit"),
             positions=len(pos) if pos else None)
    k = _max_positions(study) if max_positions is None else max_positions
    for i in range(k):
        r[f"angle_{i + 1}_deg"] = pos[i]["angle_deg"] if i < len(pos) else None
        r[f"dwell_{i + 1}_s"] = pos[i]["dwell_s"] if i < len(pos) else None
    r.update(axes=[p["axis"] for p in pos] if pos else None,
             rotation_s=met.get("rotation_s"), total_s=met.get("total_s"),
             horizontal_drift_residual=met.get("horizontal_drift_residual"),
             heading_sigma_arcsec=sig.get("heading"), pitch_sigma_arcsec=sig.get("pitch"),
             roll_sigma_arcsec=sig.get("roll"), observability_rank=met.get("observability_rank"),
             min_observability_degree=met.get("min_observability_degree"),
             solver_starts=sol.get("starts"), solver_iterations=sol.get("iterations"))
    if _min_time_study(study):
        mt = rec.get("min_time") or {}
        r["min_time_s"] = mt.get("min_time_s")
        r["best_at_bound_arcsec"] = mt.get("best_at_bound_arcsec")
    if study.simulate:
        sim = rec.get("simulation") or {}
        r["sim_runs"] = sim.get("runs")
        for q in ("heading", "pitch", "roll"):
            stats = sim.get(f"{q}_error_arcsec") or {}
            for s in ("mean", "std", "rms", "one_sigma"):
                r[f"sim_{q}_{s}_arcsec"] = stats.get(s)
        nees = sim.get("nees") or {}
        r["sim_nees_mean"] = nees.get("mean")
        r["sim_nees_consistent"] = nees.get("consistent")
    r["message"] = rec.get("message")
    return r


def _csv_text(header, rows):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_cell(r.get(h)) for h in header])
    return buf.getvalue()


def table_text(study, records):
    """``results.csv`` content for records in sweep order.

    Parameters
    ----------
    study : Study
        The study the records belong to.
    records : list of dict
        Journal records in sweep order.

    Returns
    -------
    str
        CSV text: a header line of :func:`columns` names, then one line per record.
    """
    cols = [c[0] for c in columns(study)]
    k = _max_positions(study)
    return _csv_text(cols, [row(study, r, k) for r in records])


def _timing_text(records):
    rows = []
    for r in records:
        t = r.get("timing") or {}
        rows.append({"point": r["index"], "id": r["id"], "wall_s": t.get("wall_s"), "design_s": t.get("design_s"),
                     "simulate_s": t.get("simulate_s"), "solver_wall_s": (r.get("solver") or {}).get("wall_s")})
    return _csv_text(["point", "id", "wall_s", "design_s", "simulate_s", "solver_wall_s"], rows)


def write_outputs(study, records, out_dir):
    """Write ``results.csv``, ``timing.csv`` and the figures; returns ``{role: path}``.

    Parameters
    ----------
    study : Study
        The study the records belong to.
    records : list of dict
        Journal records in sweep order.
    out_dir : str or Path
        Output folder (existing).

    Returns
    -------
    dict
        ``{role: Path}``: ``journal``, ``table``, ``timing``, ``metadata`` and
        ``figure_1``, ``figure_2``, ...; the journal and metadata files are listed
        but not written here.
    """
    from .figures import write_figures
    out = Path(out_dir)
    files = {"journal": out / JOURNAL, "table": out / TABLE, "timing": out / TIMING,
             "metadata": out / METADATA}
    atomic_write_text(files["table"], table_text(study, records))
    atomic_write_text(files["timing"], _timing_text(records))
    for i, path in enumerate(write_figures(study, records, out)):
        files[f"figure_{i + 1}"] = path
    return files


def versions():
    """Versions of schedopt, Python and the numerical libraries.

    Returns
    -------
    dict
        ``{name: version string}`` for schedopt, Python and those of numpy, scipy,
        casadi, cvxpy, matplotlib, dask and distributed that import (None when a
        module has no ``__version__``).
    """
    out = {"schedopt": __version__, "python": platform.python_version()}
    for mod in ("numpy", "scipy", "casadi", "cvxpy", "matplotlib", "dask", "distributed"):
        m = sys.modules.get(mod)
        if m is None:
            try:
                m = __import__(mod)
            except ImportError:
                continue
        out[mod] = getattr(m, "__version__", None)
    return out


def _write_metadata(study, result):
    rows = result.records
    meta = {
        "study": {"path": study.path, "name": study.name, "description": study.description,
                  "seed": study.seed, "simulate": study.simulate, "runs": study.runs if study.simulate else None,
                  "fingerprint": study.fingerprint},
        "base_problem": {"path": study.base_path, "name": study.base_data.get("problem", {}).get("name"),
                         "reference_dropped": True},
        "set": study.fixed,
        "sweep": [{"key": a.key, "values": list(a.values), "unit": a.unit} for a in study.axes],
        "grades": study.grades,
        "points": len(rows),
        "status": result.status_counts,
        "seeds": {"study": study.seed,
                  "point": "numpy.random.SeedSequence(entropy=study seed, spawn_key=(int(point id, 16),))"
                           ".generate_state(1, uint32)[0]"},
        "columns": [{"name": n, "unit": u, "description": d} for n, u, d in columns(study)],
        "files": {k: Path(v).name for k, v in result.files.items()},
        "versions": versions(),
        "run": {"backend": result.backend, "workers": result.workers, "finished": result.computed,
                "skipped": result.skipped, "failed": result.failed, "wall_s": result.wall_s},
    }
    atomic_write_text(result.out_dir / METADATA, json.dumps(jsonable(meta), indent=2, allow_nan=False) + "\n")
