"""Scenarios of what the user does not know, from a problem's ``[uncertainty]`` section.

The paper states no noise densities, and neither do most datasheets at the accuracy a
design needs: a plan must be judged over the plausible values, not at one corner. An
``[uncertainty]`` section names problem keys with a range ``{min, max}`` or a list of
values, and a sampling rule:

``vertices``
    Every corner of the box: each range contributes its two ends, each list its values,
    all combined (at most :data:`MAX_SCENARIOS`).
``latin_hypercube``
    ``samples`` points of a seeded Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`):
    ranges uniform between their ends, lists by equally likely value.
``scenarios``
    The ``[[uncertainty.scenarios]]`` tables as given.

Every scenario is the nominal problem with its values set through the problem parser's
own checks (:func:`schedopt.problem.with_values`). The filter of each scenario is matched
to it: a scenario answers "what does the plan give if the IMU turns out to be like this".
"""

import itertools
from dataclasses import dataclass

import numpy as np

from .problem import ProblemError, with_values

#: Largest number of scenarios a set may have.
MAX_SCENARIOS = 4096


@dataclass(frozen=True)
class Scenario:
    """One point of an uncertainty set.

    Parameters
    ----------
    name : str
        ``"nominal"``, ``"vertex 3"``, ``"sample 7"`` or the scenario's own name.
    values : dict
        ``{problem key: value}`` in engineering units.
    problem : Problem
        The nominal problem with those values (its own ``uncertainty`` removed).
    """

    name: str
    values: dict
    problem: object


def _points(u):
    keys = [k for k, _, _ in u.ranges] + [k for k, _ in u.lists]
    if u.sampling == "scenarios":
        return [(name, dict(items)) for name, items in u.scenarios]
    if u.sampling == "vertices":
        axes = [(lo, hi) if lo != hi else (lo,) for _, lo, hi in u.ranges] + [vals for _, vals in u.lists]
        count = int(np.prod([len(a) for a in axes]))
        if count > MAX_SCENARIOS:
            raise ProblemError("uncertainty", "uncertainty.sampling",
                               f"the box has {count} vertices, more than {MAX_SCENARIOS}",
                               "fewer ranges or values, or sampling = \"latin_hypercube\"")
        return [(f"vertex {i + 1}", dict(zip(keys, combo))) for i, combo in enumerate(itertools.product(*axes))]
    from scipy.stats import qmc
    unit = qmc.LatinHypercube(d=len(keys), seed=np.random.default_rng(u.seed)).random(u.samples)
    out = []
    for i, row in enumerate(unit):
        vals = {}
        for j, (k, lo, hi) in enumerate(u.ranges):
            vals[k] = float(lo + row[j] * (hi - lo))
        for j, (k, options) in enumerate(u.lists, start=len(u.ranges)):
            vals[k] = float(options[min(int(row[j] * len(options)), len(options) - 1)])
        out.append((f"sample {i + 1}", vals))
    return out


def scenarios(problem):
    """The scenarios of a problem's uncertainty set (see the module docstring).

    Parameters
    ----------
    problem : Problem
        With an ``uncertainty`` section.

    Returns
    -------
    list of Scenario

    Raises
    ------
    ProblemError
        No uncertainty section, too many vertices, or a scenario that is not a valid problem.
    """
    u = problem.uncertainty
    if u is None:
        raise ProblemError(problem.source or problem.name, "uncertainty", "the problem has no [uncertainty] section",
                           "an [uncertainty] table with ranges, lists or scenarios")
    base = problem.replace(uncertainty=None)
    src = f"{problem.source or problem.name} [uncertainty]"
    return [Scenario(name, vals, with_values(base, vals, src)) for name, vals in _points(u)]


def nominal(problem):
    """The nominal problem as a :class:`Scenario` (its own values, uncertainty removed).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    Scenario
        Named ``"nominal"``, with no values set.
    """
    return Scenario("nominal", {}, problem.replace(uncertainty=None))
