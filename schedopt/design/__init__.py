"""Optimal schedule design: the best rotation schedule of a problem, and how sure it is.

Decision variables are the index angle and the dwell of every position (N = 1, 2,
...) for a fixed sequence of gimbal axes; with several axes every sequence is
solved (position 1 on the family's first axis by convention) and the best is kept.
The fine-alignment time is fixed and includes the rotations, whose durations follow
smoothly from the angle changes and the rate and acceleration limits
(:mod:`schedopt.symbolic`).

Objective terms, all dimensionless and combinable with weights
(``objective.kind = "weighted"``):

``drift``
    ``r_g^2``, the squared generalised horizontal drift residual: ``r^2 =
    ||M[E,N,:]||^2 / (2 T^2)`` of the integrated IMU orientation ``M`` (the same
    matrix multiplies the gyro drift and the accelerometer bias, rotations
    included), plus the integrated horizontal drift and bias of the scale-factor
    errors during rotations where the problem has any.
``heading``
    ``sigma_h^2 / sigma_1^2``: the Kalman-predicted final heading variance (Riccati
    recursion in CasADi) over that of one static position held for the whole
    alignment.
``observability``
    The D_s-optimal criterion of the misalignment angles in the quasi-static
    information model (:mod:`schedopt.quasistatic`): ``(1/3) log det`` of their
    posterior covariance in prior units (alone), or its exponential (inside a
    weighted sum).
``drift_estimation``
    The D-optimal criterion of the gyro drifts in the designer's Riccati model:
    ``(1/n) log det`` of their final covariance over their prior (alone), or its
    exponential (inside a weighted sum), over the drifts with a positive prior. It
    rewards schedules that let the filter learn the drifts, the one along the
    rotation axis included: a single axis cannot modulate ``eps_z`` (every
    single-axis plan leaves it at its prior), a second gimbal can, and this is the
    term that asks for it. (The quasi-static model is no guide here: it treats the
    gyro outputs as measurements of the Earth rate and credits every drift with
    ``ARW / sqrt(T)`` whatever the schedule.)

``objective.drift_residual_max`` and ``objective.heading_sigma_max`` turn terms into
epsilon constraints; :func:`design_pareto` sweeps them into a Pareto front.

Over what the user does not know (:mod:`.scenarios`; the scenarios of the problem's
``[uncertainty]`` section, each a matched filter): ``robust_heading`` minimises the
worst predicted heading 1-sigma over the scenarios (epigraph form, by constraint
generation), ``expected_heading`` their mean. ``objective.min_time`` (``design(...,
min_time=True, heading_target=...)``) designs instead the shortest fine alignment, at
most ``alignment.fine_time``, whose heading 1-sigma meets ``objective.heading_target``:
nominally, in every scenario or on their mean; ``infeasible`` with the best sigma
reachable when no time up to the bound meets it. These results carry
:attr:`DesignResult.robustness`: the sigma of the designed plan, the nominal design and
the standard plans in every scenario with their regret, and the sensitivities of the
designed plan to the uncertain parameters (:mod:`schedopt.sensitivity`).

Global search: IPOPT from deterministic starts (equal spacing, back-and-forth half
turns), from the convex allocations on the angle grid (:mod:`.convex`) and from
``solver.starts`` seeded random starts (:mod:`.starts`); the best converged local
solution wins. With a Riccati term every start first takes a few screening
iterations and stops early when it reaches a solution an earlier start found; the
best distinct screened points then run to convergence. The reported values are the
analysis core's (:func:`schedopt.metrics.evaluate`) for the returned schedule.
Where the objective has a Riccati term (heading, drift estimation) the best local
solutions are ranked with the core and refined on it (:func:`.evaluation.refine`):
the designer's Riccati model is the discrete filter on dwells of whole measurement
intervals but lumps a rotation's measurements into its sub-steps (0.1 % class
agreement, :mod:`schedopt.symbolic`), and the refinement corrects the model's
gradient with the core's until a step agrees with its prediction.

Ties. From three positions on the drift optimum is a family, and so is the
observability optimum (or several isolated optima of one value, mirror images
turning the other way); among equally optimal schedules the designer returns the
best predicted heading (:mod:`.tiebreak`, ``solver["tie_break"]``). A schedule that
returns to an orientation it has held (0 and 360 deg, or within 3 deg) is reported
in ``distinct_orientations`` and in the message (:mod:`.orientations`).

Status: ``optimal`` only with a certificate, else ``locally_optimal``:

* drift: the residual attains its analytic lower bound
  (:func:`schedopt.symbolic.drift_lower_bound`, the unmodulated column along the
  axis of a single-axis family, 0 with several axes);
* observability on a single axis: the criterion attains the moment-relaxation
  bound of :func:`schedopt.design.convex.observability_bound`, valid for every
  number of positions, angle and rotation profile;
* heading, weighted, robust, expected and minimum-time objectives have no certificate.

``infeasible`` when no schedule fits (dwells that do not fit the time, or an
epsilon constraint out of reach; the message gives the least value reached);
``failed`` when IPOPT converged from no start. A heading epsilon constraint is on
the analysis core's sigma: the model's limit is calibrated against the core at a
start and re-calibrated at the solution until the core meets it.

What the designer finds
-----------------------
Two positions, drift, instantaneous rotations, any attitude: 180 deg apart with
equal dwells (paper eqs. 11-13); ``r`` is then the floor ``|C_b^n[E,N rows, z]| /
sqrt 2`` of the unmodulated eps_z column. With real rotations the turn itself
integrates ``C_s^n`` along its path: a rest-to-rest turn from 0 to ~180 deg has a
time integral pointing to the mid-turn direction 90 deg. The designer overshoots
the half turn by ``delta ~ S / tau`` (``S``: the turn's integral of ``sin theta``,
about ``2 / w`` seconds; ``tau``: the dwell), so that the two dwells leave exactly
the opposite residual; the dwells stay equal because the turn's integral is
symmetric about its middle. For the paper problem (30 deg/s, 30 deg/s^2) that is
181.89 deg and 2 x 116.47 s, and the x, y columns still cancel exactly.

Drift ties. From three positions on the drift optimum is a family: the x, y
columns of ``M`` cancel on a manifold of angles and dwells (with ideal rotations:
``sum_k tau_k exp(i alpha_k) = 0``, every closed polygon of dwell-length sides) and
the column along the rotation axis is a floor no single-axis schedule changes.
When the reduced Hessian at the optimum has flat directions the designer breaks
the tie by the predicted heading: it minimises the heading variance on the
drift-optimal set and returns the drift-optimal schedule with the best heading
(``solver["tie_break"]``).

Interrupts and progress: ``design(..., progress=None|True|False)`` shows one step
per IPOPT start on stderr (:class:`schedopt._progress.Progress`); after every IPOPT
run the designer calls :func:`schedopt._interrupt.check`, so an interrupted search
raises :class:`schedopt._interrupt.Interrupted` instead of returning a status.
"""

from .designer import axis_sequences, design
from .pareto import design_pareto
from .result import DesignResult

__all__ = ["design", "design_pareto", "DesignResult", "axis_sequences"]
