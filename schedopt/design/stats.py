"""The solver statistics of a design, one typed record built in one place."""

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from .nlp import SCREEN_ITER


@dataclass
class SolverStats(Mapping):
    """What the search did.

    Reads like the dictionary of the ``solver`` key of the design JSON (``stats["starts"]``,
    ``stats.get("certificate")``), which users' scripts rely on.

    Parameters
    ----------
    starts : int
        Starting points of the multi-start search (all axis sequences).
    iterations : int
        IPOPT iterations of every run.
    wall_s : float
        Wall time of the whole design [s].
    ipopt_runs : int
        IPOPT runs (screening, refinement, tie-break and calibration runs included).
    ipopt_statuses : dict
        ``{status: count}``; capped screening runs counted apart.
    sequences : list of list of str
        Axis sequences searched.
    build_s : float
        Time spent building the programmes [s].
    runs : list of dict
        Per-run statistics (:meth:`schedopt.design.nlp.LocalSolution.to_dict`).
    convex : list of dict
        The convex allocations solved for starts.
    certificate : str or None
        The global certificate when the status is ``optimal``.
    details : dict
        Stage reports: ``tie_break``, ``refinement``, ``dwell_check``,
        ``heading_limit_calibration``, ``dwell_adjust_s``, ``rejected_schedule`` where
        they apply (top-level keys of :meth:`to_dict`).
    """

    starts: int = 0
    iterations: int = 0
    wall_s: float = 0.0
    ipopt_runs: int = 0
    ipopt_statuses: dict = field(default_factory=dict)
    sequences: list = field(default_factory=list)
    build_s: float = 0.0
    runs: list = field(default_factory=list)
    convex: list = field(default_factory=list)
    certificate: object = None
    details: dict = field(default_factory=dict)

    @classmethod
    def collect(cls, runs, wall_s, starts=0, sequences=(), build_s=0.0, convex=(), certificate=None, details=None):
        """The record of a search from its IPOPT runs (:class:`LocalSolution`).

        Parameters
        ----------
        runs : list of LocalSolution
            Every IPOPT run of the search; iterations, statuses and per-run statistics
            are taken from them.
        wall_s : float
            Wall time of the whole design [s].
        starts : int
            Starting points of the multi-start search.
        sequences : sequence of sequence of str
            Axis sequences searched.
        build_s : float
            Time spent building the programmes [s].
        convex : sequence of dict
            The convex allocations solved for starts.
        certificate : str or None
            The global certificate of an ``optimal`` design.
        details : dict, optional
            Stage reports (None: none).

        Returns
        -------
        SolverStats
            The record.
        """
        return cls(starts=int(starts), iterations=int(sum(max(r.iterations, 0) for r in runs)), wall_s=float(wall_s),
                   ipopt_runs=len(runs), ipopt_statuses=status_counts(runs), sequences=[list(s) for s in sequences],
                   build_s=float(build_s), runs=[r.to_dict() for r in runs], convex=list(convex),
                   certificate=certificate, details=dict(details or {}))

    def to_dict(self):
        """JSON-ready dictionary: the fields, with ``details`` merged at the top level.

        Returns
        -------
        dict
            Every field but ``details`` by name, then the keys of ``details``.
        """
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "details"}
        out.update(self.details)
        return out

    @classmethod
    def from_dict(cls, data):
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        data : dict
            A dictionary of :meth:`to_dict`; keys that are not fields go to ``details``.

        Returns
        -------
        SolverStats
            The record.
        """
        names = {f.name for f in fields(cls)} - {"details"}
        return cls(**{k: v for k, v in data.items() if k in names},
                   details={k: v for k, v in data.items() if k not in names})

    # Mapping protocol over the JSON view.
    def __getitem__(self, key):
        return self.to_dict()[key]

    def __iter__(self):
        return iter(self.to_dict())

    def __len__(self):
        return len(self.to_dict())


def status_counts(runs):
    """IPOPT return statuses counted; screening runs (capped on purpose) and runs that
    stopped on joining a known solution apart.

    Parameters
    ----------
    runs : list of LocalSolution
        The IPOPT runs.

    Returns
    -------
    dict of str to int
        ``{label: count}``: the IPOPT status, ``"<status> (screening, at most ...
        iterations)"`` for a screening run, ``"stopped: joined a known solution"``.
    """
    def label(r):
        if r.origin.endswith(":joined"):
            return "stopped: joined a known solution"
        if r.origin.endswith(":screen"):
            return f"{r.status} (screening, at most {SCREEN_ITER} iterations)"
        return r.status
    return dict(Counter(label(r) for r in runs))
