"""The result object of a schedule design."""

import json
from dataclasses import dataclass, field
from pathlib import Path

from .._io import atomic_write_text, jsonable
from .stats import SolverStats

#: Values of :attr:`DesignResult.status`.
STATUSES = ("optimal", "locally_optimal", "infeasible", "failed")


def problem_summary(problem):
    """What the design JSON records of the problem (name, source, positions, objective
    kind, ideal rotations, fine-alignment time).

    Parameters
    ----------
    problem : Problem or dict
        The problem, or a summary already (returned as a copy).

    Returns
    -------
    dict
        ``name``, ``source``, ``positions``, ``objective`` (kind), ``ideal_rotations``
        and ``fine_s`` (fine-alignment time) [s].
    """
    if isinstance(problem, dict):
        return dict(problem)
    return {"name": problem.name, "source": problem.source, "positions": problem.family.positions,
            "objective": problem.objective.kind, "ideal_rotations": problem.mechanism.ideal,
            "fine_s": problem.alignment.fine_time}


@dataclass
class DesignResult:
    """Outcome of :func:`schedopt.design.design`.

    Parameters
    ----------
    status : str
        ``"optimal"`` (a global certificate holds, see ``solver["certificate"]``),
        ``"locally_optimal"`` (best of the local solutions found, no certificate),
        ``"infeasible"`` (no schedule satisfies the constraints; ``message`` says
        why) or ``"failed"`` (the solver did not converge from any start).
    message : str
        IPOPT's own reason, the certificate, or why the problem is infeasible; it
        says so when the schedule visits fewer distinct orientations than positions.
    schedule : Schedule or None
        The designed schedule (exact rotations, total equal to the fine-alignment
        time), None unless optimal or locally optimal.
    metrics : dict
        :func:`schedopt.metrics.evaluate` of the schedule (empty without one).
    objective : dict
        ``kind``, ``value`` (the objective evaluated with the analysis core on the
        returned schedule), ``terms`` (each term, core values), ``model_value``
        (the designer's own model at its optimum).
    solver : SolverStats or dict
        ``starts``, ``iterations`` (total), ``wall_s`` (whole design), per-run
        statistics ``runs``, IPOPT return statuses, convex results, certificate and
        stage reports; reads like a dictionary. A dict is converted with
        :meth:`SolverStats.from_dict`.
    problem : Problem or dict
        The problem as designed (positions, objective and rotation model applied),
        or its summary (:func:`problem_summary`) for a result read back with
        :meth:`from_dict`.
    distinct_orientations : list of dict, optional
        The schedule's positions grouped by physical orientation
        (:func:`schedopt.design.orientations.distinct_orientations`); empty without
        a schedule.
    robustness : dict, optional
        Designs over a scenario set and minimum-time designs
        (:mod:`schedopt.design.scenarios`): the heading 1-sigma of the designed plan,
        the nominal design and the standard plans in every scenario with their regret
        (:func:`schedopt.robust.regret_table`), ``rule``, the scenarios the epigraph held
        (``epigraph_scenarios``) and, for a minimum-time design, ``min_time`` (the
        minimum time of every plan's pattern). Empty for other designs.
    """

    status: str
    message: str
    schedule: object
    metrics: dict
    objective: dict
    solver: SolverStats
    problem: object = field(repr=False)
    distinct_orientations: list = field(default_factory=list)
    robustness: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if isinstance(self.solver, dict):
            self.solver = SolverStats.from_dict(self.solver)

    @property
    def success(self):
        """True when a schedule was found (optimal or locally optimal)."""
        return self.status in ("optimal", "locally_optimal")

    def to_dict(self):
        """JSON-ready dictionary.

        Keys: ``status``, ``message``, ``schedule`` (:meth:`Schedule.to_dict` or
        None), ``distinct_orientations``, ``metrics``, ``objective``, ``solver``,
        ``problem`` (:func:`problem_summary`) and, where the design has them,
        ``robustness``.

        Returns
        -------
        dict
            The keys above, made of JSON types only (NumPy values converted,
            non-finite floats None).
        """
        out = {
            "status": self.status,
            "message": self.message,
            "schedule": None if self.schedule is None else self.schedule.to_dict(),
            "distinct_orientations": self.distinct_orientations,
            "metrics": self.metrics,
            "objective": self.objective,
            "solver": self.solver.to_dict(),
            "problem": problem_summary(self.problem),
        }
        if self.robustness:
            out["robustness"] = self.robustness
        return jsonable(out)

    @classmethod
    def from_dict(cls, data, problem=None):
        """Rebuild from :meth:`to_dict` output (``from_dict(d).to_dict() == d``).

        Parameters
        ----------
        data : dict
            A dictionary written by :meth:`to_dict` (or read from ``design.json``).
        problem : Problem, optional
            The problem designed; without it :attr:`problem` is the stored summary.

        Returns
        -------
        DesignResult
            The rebuilt result.
        """
        from ..schedule import Schedule

        sched = data.get("schedule")
        return cls(status=data["status"], message=data["message"],
                   schedule=None if sched is None else Schedule.from_dict(sched, source="design result"),
                   metrics=dict(data.get("metrics") or {}), objective=dict(data.get("objective") or {}),
                   solver=SolverStats.from_dict(data.get("solver") or {}),
                   problem=problem if problem is not None else dict(data.get("problem") or {}),
                   distinct_orientations=list(data.get("distinct_orientations") or []),
                   robustness=dict(data.get("robustness") or {}))

    def to_json(self, indent=2):
        """The result as JSON text (see :meth:`to_dict`).

        Parameters
        ----------
        indent : int or None
            Indentation of the JSON text (None: one line).

        Returns
        -------
        str
            The JSON text.
        """
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def save(self, directory):
        """Write ``directory/design.json`` atomically; returns its path.

        The file is accepted by :meth:`schedopt.schedule.Schedule.load` (it reads the
        ``schedule`` key) and so by ``--schedule`` of every command.

        Parameters
        ----------
        directory : str or Path
            Directory to write into (created if missing).

        Returns
        -------
        Path
            Path of ``design.json``.
        """
        path = Path(directory) / "design.json"
        atomic_write_text(path, self.to_json() + "\n")
        return path
