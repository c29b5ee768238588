"""The result object of a schedule design."""

import json
from dataclasses import dataclass, field
from pathlib import Path

from .._io import atomic_write_text, jsonable

#: Values of :attr:`DesignResult.status`.
STATUSES = ("optimal", "locally_optimal", "infeasible", "failed")


@dataclass
class DesignResult:
    """Outcome of :func:`schedopt.design.design`.

    Attributes
    ----------
    status : str
        ``"optimal"`` (a global certificate holds, see ``solver["certificate"]``),
        ``"locally_optimal"`` (best of the local solutions found, no certificate),
        ``"infeasible"`` (no schedule satisfies the constraints; ``message`` says
        why) or ``"failed"`` (the solver did not converge from any start).
    message : str
        IPOPT's own reason, the certificate, or why the problem is infeasible.
    schedule : Schedule or None
        The designed schedule (exact rotations, total equal to the fine-alignment
        time), None unless optimal or locally optimal.
    metrics : dict
        :func:`schedopt.metrics.evaluate` of the schedule (empty without one).
    objective : dict
        ``kind``, ``value`` (the objective evaluated with the analysis core on the
        returned schedule), ``terms`` (each term, core values), ``model_value``
        (the designer's own model at its optimum).
    solver : dict
        ``starts`` (IPOPT runs), ``iterations`` (total), ``wall_s`` (whole design),
        per-start statistics ``runs``, IPOPT return statuses, convex results,
        certificate and polishing details.
    problem : Problem
        The problem as designed (positions, objective and rotation model applied).
    """

    status: str
    message: str
    schedule: object
    metrics: dict
    objective: dict
    solver: dict
    problem: object = field(repr=False)

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @property
    def success(self):
        """True when a schedule was found (optimal or locally optimal)."""
        return self.status in ("optimal", "locally_optimal")

    def to_dict(self):
        """JSON-ready dictionary.

        Keys: ``status``, ``message``, ``schedule`` (:meth:`Schedule.to_dict` or
        None), ``metrics``, ``objective``, ``solver`` and ``problem`` (name, source,
        positions, objective kind, ideal rotations).
        """
        p = self.problem
        return jsonable({
            "status": self.status,
            "message": self.message,
            "schedule": None if self.schedule is None else self.schedule.to_dict(),
            "metrics": self.metrics,
            "objective": self.objective,
            "solver": self.solver,
            "problem": {"name": p.name, "source": p.source, "positions": p.family.positions,
                        "objective": p.objective.kind, "ideal_rotations": p.mechanism.ideal,
                        "fine_s": p.alignment.fine_time},
        })

    def to_json(self, indent=2):
        """The result as JSON text (see :meth:`to_dict`)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def save(self, directory):
        """Write ``directory/design.json`` atomically; returns its path.

        The file is accepted by :meth:`schedopt.schedule.Schedule.load` (it reads the
        ``schedule`` key) and so by ``--schedule`` of every command.
        """
        path = Path(directory) / "design.json"
        atomic_write_text(path, self.to_json() + "\n")
        return path
