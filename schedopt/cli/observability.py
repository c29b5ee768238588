"""``schedopt observability``: rank, observability degrees and predicted accuracy of a schedule."""


from .. import budget, covariance, units, validity
from ..metrics import state_unit
from ..observability import ROTATION_MODES, analyze
from ..problem import assumed_values
from ..spec import STATE_MODELS
from ._common import (add_force_arg, add_json_arg, add_problem_arg, add_schedule_args, load, print_assumed,
                      print_json)

_EULER = ("pitch", "roll", "heading")


def register(sub):
    p = sub.add_parser(
        "observability", help="observability rank, per-state degrees and predicted 1-sigma of a schedule",
        description="Rank of the total observability matrix of the piece-wise constant error model, SVD "
                    "observability degree of every state, unobservable directions, Ham & Brown covariance "
                    "degree and the Kalman-predicted final 1-sigma of every state and of heading, pitch, roll.")
    add_problem_arg(p)
    add_schedule_args(p)
    p.add_argument("--states", choices=STATE_MODELS, help="error-state model (default: the problem's filter.states)")
    p.add_argument("--rotations", choices=ROTATION_MODES, default="segment",
                   help="rotations add observation rows with F at mid-rotation (segment, default) or only "
                        "propagate the state (transition)")
    add_force_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def report(problem, schedule, states=None, rotations="segment"):
    """The command's result as a JSON-ready dictionary (engineering units)."""
    hist = covariance.predict(problem, schedule, states, final_only=True)
    res = analyze(problem, schedule, states, rotations=rotations, history=hist)
    sig = dict(zip(hist.states, hist.sigma[-1]))
    rows = []
    for k, name in enumerate(res.states):
        factor, unit = state_unit(name)
        rows.append({"name": name, "degree": float(res.degrees[k]),
                     "covariance_degree": float(res.covariance_degrees[k]),
                     "predicted_sigma": float(sig[name] / factor), "prior_sigma": float(res.scale[k] / factor),
                     "unit": unit, "predicted_sigma_si": float(sig[name]),
                     "practically_unobservable": name in res.practically_unobservable})
    d = res.to_dict()
    return {
        "rank": res.rank, "stripped_rank": res.stripped_rank, "n_states": res.n_states,
        "observable": res.observable, "rotations": rotations, "tolerance": d["tolerance"],
        "states": rows,
        "singular_values": d["singular_values"], "dominant_state": d["dominant_state"],
        "unobservable": d["unobservable"],
        "practically_unobservable": d["practically_unobservable"],
        "practical_fraction": d["practical_fraction"],
        "not_estimated": d["not_estimated"],
        "fisher_logdet": d["fisher"]["logdet"],
        "predicted_sigma_arcsec": {k: float(v / units.ARCSEC) for k, v in zip(_EULER, hist.attitude_sigma[-1])},
        "schedule": schedule.to_dict(),
        "warnings": validity.check(problem, schedule),
        "assumed": assumed_values(problem),
    }


def run(args):
    problem, schedule = load(args)
    budget.enforce(budget.predict(problem, schedule), args.force)
    out = report(problem, schedule, args.states, args.rotations)
    if args.json:
        print_json(out)
        return 0
    s0 = out["singular_values"][0]
    print(f"schedule: {schedule!r}, rotations {schedule.rotation_time:.6g} s")
    print(f"states: {out['n_states']}  rank {out['rank']} of {out['n_states']} "
          f"(stripped {out['stripped_rank']}; tolerance {out['tolerance']:.3g}, scaled by prior 1-sigma)")
    print(f"{'state':9s} {'degree':>10s} {'cov.degree':>10s} {'prior 1-sigma':>14s} {'predicted':>12s}  unit")
    for r in out["states"]:
        print(f"{r['name']:9s} {r['degree']:10.3e} {r['covariance_degree']:10.4f} {r['prior_sigma']:14.6g} "
              f"{r['predicted_sigma']:12.6g}  {r['unit']}")
    print("singular values of the scaled TOM (relative to the largest) and their dominant states:")
    for i, (s, name) in enumerate(zip(out["singular_values"], out["dominant_state"]), 1):
        print(f"  {i:2d}  {s:12.6g}  {s / s0 if s0 else 0.0:10.3e}  {name}")
    if out["unobservable"]:
        print("unobservable directions (coefficients in prior 1-sigma units):")
        for d in out["unobservable"]:
            print("  " + ", ".join(f"{k} {v:+.4g}" for k, v in d.items()))
    frac = out["practical_fraction"]
    if out["practically_unobservable"]:
        print(f"practically unobservable (1-sigma falls by less than {frac:.0%} of its prior over the "
              f"alignment): {', '.join(out['practically_unobservable'])}")
    else:
        print(f"practically unobservable: none (every state's 1-sigma falls by at least {frac:.0%})")
    if out["not_estimated"]:
        print(f"not estimated (zero prior: the problem declares no such error): {', '.join(out['not_estimated'])}")
    ps = out["predicted_sigma_arcsec"]
    print(f"predicted final 1-sigma: heading {ps['heading']:.4g} arcsec, pitch {ps['pitch']:.4g} arcsec, "
          f"roll {ps['roll']:.4g} arcsec")
    print_assumed(problem)
    for line in validity.format_warnings(out["warnings"]):
        print(line)
    return 0
