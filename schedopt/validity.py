"""Where the linearised alignment model cannot be trusted, said before anyone trusts it.

Every prediction of schedopt (the Riccati covariance, observability, the designs built
on them) comes from the linear error-state model of :mod:`schedopt.errormodel`. It is
exact for small attitude errors and for a world whose error sources are the ones the
filter models. :func:`check` lists the ways a problem (and a schedule) leaves that
domain, each as ``{"code", "message"}``; commands print them as warnings, reports show
them in a banner, and JSON carries them under ``warnings``.

Checks
------
``small_angle_prior``
    The filter's initial attitude 1-sigma exceeds :data:`SMALL_ANGLE` (the error
    model uses ``sin(phi) = phi``; at 5 deg that is a 0.1 % error, at 30 deg 5 %, and
    the neglected products of errors grow with them).
``coarse_heading``
    Analytic coarse alignment is expected to leave a heading error larger than the
    filter's prior, or than :data:`SMALL_ANGLE`. Its 1-sigma is estimated from the
    gyrocompass error of a static level IMU,
    ``sqrt((eps_h / (W cos L))^2 + (nabla_h tan L / g)^2 + (ARW / (W cos L sqrt(T_c)))^2)``
    (``eps_h``, ``nabla_h``: horizontal rms bias, constant and instability; ``T_c``: the
    coarse time): the single-position limits of the reference digest.
``heading_free_stage``
    Coarse alignment would leave the linear filter's domain, so the fine alignment starts
    with the heading-free stage (:mod:`schedopt.headingfree`): the linear prediction is then
    an approximation of the two-stage filter.
``latitude``
    ``|L|`` above :data:`HIGH_LATITUDE`: the horizontal Earth rate ``W cos L`` that
    carries the heading information vanishes at the poles.
``unmodelled_truth``
    The IMU has error sources the filter's state model does not carry (Gauss-Markov
    bias instability; scale factor or misalignment with the ``basic`` model;
    quantisation larger than the white noise of a sample): the simulated truth then
    differs from the filter and the predicted sigma is optimistic.
``world_differs``
    The ``[truth]`` section makes the simulated world differ from the filter's model:
    Monte Carlo results and predictions then answer different questions.
``schedule_shorter``
    The schedule ends before the fine alignment does; predictions and simulations
    cover the schedule only.
"""

import numpy as np

from . import earth, units

#: Largest attitude 1-sigma for which the small-angle error model is trusted [rad].
SMALL_ANGLE = 5.0 * units.DEG
#: Latitudes above this (in magnitude) weaken gyrocompassing [rad].
HIGH_LATITUDE = 80.0 * units.DEG


def coarse_heading_sigma(problem):
    """Expected 1-sigma heading error of analytic coarse alignment [rad] (module docstring).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    float
        The gyrocompass heading 1-sigma, at most pi [rad].
    """
    lat = problem.site.latitude
    w_h = earth.RATE * np.cos(lat)
    g, a = problem.imu.gyro, problem.imu.accel
    eps = float(np.sqrt(np.mean((g.bias[:2] ** 2 + g.bias_instability[:2] ** 2))))
    nab = float(np.sqrt(np.mean((a.bias[:2] ** 2 + a.bias_instability[:2] ** 2))))
    t = problem.alignment.coarse_time
    terms = (eps / w_h, nab * abs(np.tan(lat)) / problem.site.gravity, g.noise / (w_h * np.sqrt(t)))
    # Beyond pi the heading is simply unknown.
    return float(min(np.sqrt(sum(x * x for x in terms)), np.pi))


def needs_heading_free(problem):
    """True if the fine alignment should start with the heading-free stage.

    ``filter.first_stage = "heading_free"``, or ``"auto"`` where analytic coarse alignment
    is expected to leave more heading error than :data:`SMALL_ANGLE`, or the filter's
    own heading prior exceeds it (:func:`coarse_heading_sigma`).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    bool
    """
    mode = problem.alignment.first_stage
    if mode != "auto":
        return mode == "heading_free"
    return coarse_heading_sigma(problem) > SMALL_ANGLE or problem.alignment.initial_heading_sigma > SMALL_ANGLE


def _deg(x):
    return f"{x / units.DEG:.3g} deg"


def check(problem, schedule=None):
    """The validity warnings of a problem and, optionally, a schedule.

    Parameters
    ----------
    problem : Problem
    schedule : Schedule, optional

    Returns
    -------
    list of dict
        ``{"code": str, "message": str}`` in the order of the module docstring; empty
        when the linear model applies.
    """
    out = []
    al = problem.alignment

    def warn(code, message):
        out.append({"code": code, "message": message})

    coarse = coarse_heading_sigma(problem)
    heading_free = needs_heading_free(problem)
    if heading_free:
        warn("heading_free_stage",
             f"analytic coarse alignment would leave about {_deg(coarse)} (1-sigma) of heading error, so the fine "
             "alignment starts with the heading-free stage (filter.first_stage), which converges from any heading "
             "and hands over to the linear filter once its heading 1-sigma is small: the linear prediction "
             "(analysis core, designer) approximates that two-stage filter; schedopt simulate prints the filter's "
             "own")
    big = [(n, v) for n, v in (("heading", al.initial_heading_sigma), ("level", al.initial_level_sigma))
           if v > SMALL_ANGLE and not (heading_free and n == "heading")]
    for n, v in big:
        warn("small_angle_prior",
             f"the filter's initial {n} 1-sigma is {_deg(v)}, beyond the small-angle domain of the linear "
             f"error model (about {_deg(SMALL_ANGLE)}): the predicted sigma assumes a convergence the filter "
             "may not reach")
    if not heading_free and (coarse > al.initial_heading_sigma or coarse > SMALL_ANGLE):
        beyond = f", beyond the small-angle domain ({_deg(SMALL_ANGLE)})" if coarse > SMALL_ANGLE else ""
        prior = (f", more than the filter's initial heading 1-sigma {_deg(al.initial_heading_sigma)}"
                 if coarse > al.initial_heading_sigma else "")
        warn("coarse_heading",
             f"analytic coarse alignment over {al.coarse_time:g} s is expected to leave about {_deg(coarse)} "
             f"(1-sigma) of heading error{prior}{beyond}: the linear prediction does not describe the start "
             "of the fine alignment")
    if abs(problem.site.latitude) > HIGH_LATITUDE:
        warn("latitude",
             f"at latitude {problem.site.latitude / units.DEG:.6g} deg the horizontal Earth rate is "
             f"{np.cos(problem.site.latitude):.3g} of its equator value: heading from gyrocompassing degrades as "
             f"1/cos(latitude) and vanishes at the pole")
    g, a = problem.imu.gyro, problem.imu.accel
    states = al.states
    missing = []
    if (np.any(g.bias_instability > 0) or np.any(a.bias_instability > 0)) and not al.markov_states:
        missing.append("Gauss-Markov bias instability (filter.markov_states = false)")
    if states == "basic" and (np.any(g.scale_factor > 0) or np.any(a.scale_factor > 0)):
        missing.append("scale-factor errors (filter.states = \"basic\")")
    if states != "misalignment" and (np.any(g.misalignment > 0) or np.any(a.misalignment > 0)):
        missing.append(f"misalignment errors (filter.states = \"{states}\")")
    dt = 1.0 / problem.imu.sample_rate
    if g.quantization / np.sqrt(12.0) > g.noise * np.sqrt(dt):
        missing.append("gyro quantisation larger than its white noise per sample")
    if a.quantization / np.sqrt(12.0) > a.noise * np.sqrt(dt):
        missing.append("accelerometer quantisation larger than its white noise per sample")
    if missing:
        warn("unmodelled_truth",
             "the simulated IMU has error sources the filter does not model: " + "; ".join(missing)
             + ". The predicted sigma is then optimistic; compare it with the Monte Carlo result")
    if problem.world_differs:
        warn("world_differs",
             "the simulated world differs from the filter's model (" + "; ".join(world_differences(problem))
             + "): Monte Carlo results are what this world achieves, the predicted sigma what the filter "
               "believes, and the two need not agree")
    if schedule is not None and schedule.total < al.fine_time * (1 - 1e-9) - 1e-9:
        warn("schedule_shorter",
             f"the schedule lasts {schedule.total:.6g} s of the {al.fine_time:g} s fine alignment: predictions "
             f"and simulations cover those {schedule.total:.6g} s only")
    return out


def world_differences(problem):
    """What the ``[truth]`` world does that the filter does not assume, in words.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    list of str
        One phrase per difference (e.g. ``"true gyro bias, white noise"``); empty without
        a ``[truth]`` section or when it matches the filter's model.
    """
    t = problem.truth
    if t is None:
        return []
    out = []
    names = {"bias": "bias", "noise": "white noise", "bias_instability": "bias instability",
             "bias_instability_tau": "instability correlation time", "scale_factor": "scale factor",
             "misalignment": "misalignment", "quantization": "quantisation"}
    for who, true, model in (("gyro", t.gyro, problem.imu.gyro), ("accelerometer", t.accel, problem.imu.accel)):
        diff = [label for f, label in names.items()
                if not np.array_equal(np.asarray(getattr(true, f)), np.asarray(getattr(model, f)))]
        if diff:
            out.append(f"true {who} {', '.join(diff)}")
    if t.gyro_bias_value is not None or t.accel_bias_value is not None:
        out.append("fixed biases instead of drawn ones")
    if t.measurement == "none":
        out.append("no measurement disturbance (a quiet base)")
    elif t.measurement == "white":
        out.append(f"measurement noise {t.measurement_noise:g} m/s instead of {problem.alignment.velocity_noise:g} m/s")
    if t.sway is not None and t.sway.active:
        out.append("angular sway of the base")
    if t.vibration is not None and t.vibration.active:
        out.append("linear vibration of the base")
    return out


def consistency(result):
    """Warnings from a Monte Carlo result whose errors refute the filter's predicted covariance.

    Parameters
    ----------
    result : SimulationResult
        From :func:`schedopt.sim.simulate`.

    Returns
    -------
    list of dict
        One ``nees_inconsistent`` warning per state group (or for the whole state when the
        result has no groups) whose mean NEES lies outside its 95 % chi-square bounds.
    """
    if (getattr(result, "options", None) or {}).get("fixed_errors"):
        # One IMU's constant errors are not a sample of the filter's prior: NEES tests nothing.
        return []
    nees = result.nees
    groups = nees.get("groups") or {"all states": nees}
    out = []
    for name, g in groups.items():
        if not g.get("consistent", True):
            side = "larger" if g["mean"] > g["upper"] else "smaller"
            out.append({"code": "nees_inconsistent",
                        "message": f"the Monte Carlo errors of {name} are {side} than the filter predicts: mean "
                                   f"NEES {g['mean']:.3g} for {g['dof']} states, outside the 95 % bounds "
                                   f"[{g['lower']:.3g}, {g['upper']:.3g}]: the predicted sigma does not describe "
                                   "this simulated world"})
    return out


def format_warnings(warnings, prefix="warning: "):
    """Text lines of a warnings list (empty list: no lines).

    Parameters
    ----------
    warnings : list of dict
        From :func:`check`.
    prefix : str
        Text put before every message.

    Returns
    -------
    list of str
        ``"{prefix}{message} [{code}]"`` per warning.
    """
    return [f"{prefix}{w['message']} [{w['code']}]" for w in warnings]
