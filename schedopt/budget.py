"""How long a job will take and how much memory it needs, before it starts.

A command with a huge job (ten million Monte Carlo runs, a measurement rate of 1 kHz
over a day, a dual-axis design whose axis sequences grow as ``axes^(N-1)``) must say so
up front rather than start silently and run for days or run out of memory. Each
estimate is a simple cost model: counts of the expensive steps (IMU samples times runs,
filter intervals, IPOPT runs) times a per-step cost measured on a 2-core x86-64 machine
(the constants below, each with how it was measured). The estimates are meant to be
right within a factor of a few, which is what a limit needs.

:func:`enforce` prints an estimate for long work and refuses work past
:data:`MAX_SECONDS` or :data:`MAX_BYTES` unless forced (``--force`` on the command line).
"""

import math
import sys
from dataclasses import dataclass

from .problem import ProblemError
from .spec import SCENARIO_OBJECTIVES

#: Work estimated to take longer than this is refused unless forced [s] (one hour).
MAX_SECONDS = 3600.0
#: Work estimated to need more memory than this is refused unless forced [bytes] (8 GiB).
MAX_BYTES = 8 * 2**30
#: Work estimated to take longer than this prints its estimate first [s].
ANNOUNCE_SECONDS = 30.0

#: Riccati prediction: seconds per filter interval of the 12-state model, and the growth with
#: the state count (cubic in n); 240 intervals of the 12-state model take about 3-15 ms.
PREDICT_SECONDS_PER_INTERVAL = 4e-5
#: Designer: seconds per IPOPT run of a 2-position programme, growing linearly with N
#: (0.13-2.7 s for 13-16 runs of 2-3 positions).
DESIGN_SECONDS_PER_RUN = 0.1
#: Core evaluations (Riccati predictions) of one design: re-ranking and the polish.
DESIGN_CORE_EVALUATIONS = 70


def _fmt_seconds(s):
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


def _fmt_bytes(b):
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if b >= size:
            return f"{b / size:.1f} {unit}"
    return f"{b:.0f} B"


@dataclass(frozen=True)
class Estimate:
    """Expected cost of a job.

    Two estimates add (``a + b``): the times sum, the memory is the larger of the two.

    Parameters
    ----------
    what : str
        The job, e.g. ``"simulate: 1000 runs x 30000 samples"``.
    seconds : float
        Expected wall time [s].
    bytes : float
        Expected peak memory [bytes].
    """

    what: str
    seconds: float
    bytes: float

    def text(self):
        """One line: the job, its time and its memory.

        Returns
        -------
        str
            E.g. ``"design: ...: about 12 min and 1.2 GiB of memory"``.
        """
        return f"{self.what}: about {_fmt_seconds(self.seconds)} and {_fmt_bytes(self.bytes)} of memory"

    def __add__(self, other):
        return Estimate(f"{self.what}; {other.what}", self.seconds + other.seconds, max(self.bytes, other.bytes))


def filter_intervals(problem, schedule):
    """Number of filter intervals of a schedule at the problem's measurement rate [-].

    Parameters
    ----------
    problem : Problem
        Its ``alignment.measurement_rate`` [Hz].
    schedule : Schedule
        Its total time (dwells and rotations) [s].

    Returns
    -------
    int
        ``ceil(total * measurement_rate) + 1``.
    """
    return int(math.ceil(schedule.total * problem.alignment.measurement_rate)) + 1


def _n_states(problem):
    return {"basic": 12, "scale_factor": 18, "misalignment": 30}.get(problem.alignment.states, 30)


def predict(problem, schedule):
    """Cost of one Riccati prediction along a schedule (:func:`schedopt.covariance.predict`).

    Parameters
    ----------
    problem : Problem
    schedule : Schedule

    Returns
    -------
    Estimate
        Time and memory of the covariance history over the filter intervals and the
        sub-steps of the rotations, growing as the cube of the state count.
    """
    k = filter_intervals(problem, schedule)
    n = _n_states(problem)
    sub = schedule.rotation_time / 0.05
    seconds = (k + sub) * PREDICT_SECONDS_PER_INTERVAL * (n / 12.0) ** 3
    # The covariance history, and the transition and noise matrices of every interval.
    memory = 3.0 * (k + sub) * n * n * 8
    return Estimate(f"Riccati prediction over {k} filter intervals", seconds, memory)


def simulate(problem, schedule, runs, workers=1):
    """Cost of a Monte Carlo simulation (:func:`schedopt.sim.simulate`): the simulator's own
    cost model (:func:`schedopt.sim.montecarlo.estimate`).

    Parameters
    ----------
    problem : Problem
    schedule : Schedule
    runs : int
        Number of Monte Carlo runs [-].
    workers : int
        Worker processes [-].

    Returns
    -------
    Estimate
        Time and peak memory of the runs over the coarse and fine alignment.
    """
    from .sim.montecarlo import estimate
    e = estimate(problem, schedule, runs, workers)
    samples = int(round((problem.alignment.coarse_time + schedule.total) * problem.imu.sample_rate))
    return Estimate(f"simulate: {runs} runs x {samples} IMU samples", e["seconds"], e["bytes"])


#: Scenarios an epigraph (robust) design carries at once, typically (constraint generation
#: adds the worst one after each solve).
ROBUST_HELD_SCENARIOS = 3
#: Core evaluations per scenario and plan of a minimum-time design (the search over the
#: measurement instants), for the designed plan and the standard plans.
MIN_TIME_CORE_EVALUATIONS = 10 * 6


def design(problem, positions=None, starts=None, objective=None, min_time=None):
    """Cost of one design (:func:`schedopt.design.design`).

    Parameters
    ----------
    problem : Problem
    positions : int, optional
        Number of positions (default the family's).
    starts : int, optional
        Seeded starts per axis sequence (default the solver's).
    objective : str, optional
        Objective kind (default the problem's). Over the ``S`` scenarios of an
        ``[uncertainty]`` section, ``expected_heading`` carries all of them in every
        iteration (``S`` times the cost), ``robust_heading`` about
        :data:`ROBUST_HELD_SCENARIOS` plus the core's evaluation of every scenario.
    min_time : bool, optional
        A minimum-time design (default the problem's ``objective.min_time``): adds
        :data:`MIN_TIME_CORE_EVALUATIONS` core evaluations per scenario.

    Returns
    -------
    Estimate
        IPOPT runs over every axis sequence and start, plus the core evaluations
        (Riccati predictions) of re-ranking, polish and scenarios.
    """
    from .schedule import Schedule
    n = positions or problem.family.positions
    k = starts or problem.solver.starts
    kind = objective or problem.objective.kind
    min_time = problem.objective.min_time if min_time is None else min_time
    sequences = len(problem.family.axes) ** max(n - 1, 0)
    runs = sequences * (k + 5)
    seconds = runs * DESIGN_SECONDS_PER_RUN * max(n, 2) / 2.0
    probe = Schedule.from_angles([0.0], [problem.alignment.fine_time], problem.mechanism,
                                 [problem.family.axes[0]])
    core = predict(problem, probe)
    n_scen = 1
    if problem.uncertainty is not None and (kind in SCENARIO_OBJECTIVES or min_time):
        from .uncertainty import scenarios
        n_scen = len(scenarios(problem))
    factor = {"expected_heading": n_scen, "robust_heading": min(n_scen, ROBUST_HELD_SCENARIOS)}.get(kind, 1)
    seconds *= factor
    evaluations = DESIGN_CORE_EVALUATIONS * (n_scen if factor > 1 else 1) \
        + (MIN_TIME_CORE_EVALUATIONS * n_scen if min_time else 0)
    seconds += evaluations * core.seconds
    what = f"design: {sequences} axis sequence{'s' if sequences > 1 else ''} x {k + 5} IPOPT starts, N = {n}"
    if n_scen > 1:
        what += f", {n_scen} scenarios"
    return Estimate(what, seconds, core.bytes * max(1, factor) + 2e8)


def study(study, workers=None, sample=16):
    """Cost of a design study (:func:`schedopt.study.run_study`) from a sample of its points.

    Parameters
    ----------
    study : Study
    workers : int, optional
        Parallel workers (default the number of CPUs).
    sample : int
        Points (spread evenly over the sweep) whose designs are estimated.

    Returns
    -------
    Estimate
        The mean cost of the sampled points (design, plus simulation when the study
        simulates) times the number of points, divided among the workers; memory of
        ``min(workers, points)`` points at once.
    """
    import os
    n = len(study.points)
    idx = sorted({int(round(i * (n - 1) / max(sample - 1, 1))) for i in range(min(sample, n))})
    per = []
    for i in idx:
        problem = study.problem(study.points[i])
        e = design(problem)
        if study.simulate:
            from .problem import reference_schedule  # noqa: F401  (a designed schedule has the fine time)
            from .schedule import Schedule
            probe = Schedule.from_angles([0.0], [problem.alignment.fine_time], problem.mechanism,
                                         [problem.family.axes[0]])
            e = e + simulate(problem, probe, study.runs)
        per.append(e)
    w = max(1, workers or os.cpu_count() or 1)
    seconds = n * sum(e.seconds for e in per) / len(per) / w
    memory = max(e.bytes for e in per) * min(w, n) + n * 4096.0
    return Estimate(f"study: {n} points on {w} worker{'s' if w > 1 else ''}", seconds, memory)


def enforce(estimate, force=False, stream=None):
    """Print the estimate of long work; refuse work past the limits unless forced.

    Parameters
    ----------
    estimate : Estimate
    force : bool
        Run whatever the estimate.
    stream : file, optional
        Where the estimate is printed (default ``sys.stderr``).

    Raises
    ------
    ProblemError
        The estimate is past :data:`MAX_SECONDS` or :data:`MAX_BYTES` and ``force`` is False
        (the command line turns it into exit status 2).
    """
    stream = sys.stderr if stream is None else stream
    over = []
    if estimate.seconds > MAX_SECONDS:
        over.append(f"more than {_fmt_seconds(MAX_SECONDS)}")
    if estimate.bytes > MAX_BYTES:
        over.append(f"more than {_fmt_bytes(MAX_BYTES)}")
    if over and not force:
        raise ProblemError("command line", "--force",
                           f"refused: estimated {estimate.text()}, " + " and ".join(over),
                           "a smaller job (fewer runs or points, a lower rate, a shorter alignment), "
                           "or --force to run it anyway")
    if estimate.seconds > ANNOUNCE_SECONDS or over:
        print(f"estimate: {estimate.text()}", file=stream, flush=True)
