"""``schedopt align``: the attitude from a recorded IMU file, with its sigma."""

import tomllib
from pathlib import Path

from .. import units
from ..problem import ProblemError, load_problem
from ._common import add_json_arg, add_progress_args, check_out_path, dumps, print_json


def register(sub):
    from ..align import NOMINALS, SCHEDULE_SOURCES
    from ..recording import FORMATS
    p = sub.add_parser(
        "align", help="align a recorded IMU file (turntable log): attitude, sigma, detected schedule",
        description="Read a recorded IMU file, check it (gravity, Earth rate, static dwells, lead-in), detect "
                    "the dwells and turns the turntable ran, run the coarse alignment on the lead-in "
                    "(alignment.coarse_s) and the fine-alignment Kalman filter of the designer and the simulator "
                    "on the rest. Prints pitch, roll and heading with their 1-sigma, the detected schedule and, "
                    "when the file tells them, the error against its truth and the difference from another "
                    "tool's result.")
    p.add_argument("data", metavar="DATA", help="recorded file (.mat PSINS, .csv, .npz, .h5)")
    p.add_argument("--problem", metavar="PROBLEM.toml",
                   help="site, IMU error model and filter settings (its [data] table describes the file); "
                        "default: the file's site, noise estimated from the data, drift and bias assumed")
    p.add_argument("--format", choices=FORMATS, help="file format (default: from the problem's [data] or the "
                                                     "file name)")
    p.add_argument("--data", dest="data_keys", action="append", default=[], metavar="KEY=VALUE",
                   help="a [data] key of the file's description, e.g. --data axes=frd --data gyro_unit=deg/s "
                        "(repeatable; overrides the problem's [data])")
    p.add_argument("--schedule-source", choices=SCHEDULE_SOURCES, default="auto",
                   help="the schedule the filter uses: the file's turntable log if it has one, else the "
                        "detected one (auto, default), or either explicitly")
    p.add_argument("--nominal", choices=NOMINALS, default="estimate",
                   help="attitude the filter is linearised about: the coarse (or heading-free) estimate "
                        "(default) or the problem's [attitude]")
    p.add_argument("--out", metavar="DIR", help="write DIR/align.json and DIR/alignment.png (atomically)")
    add_progress_args(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    return p


def _value(text):
    """A flag value as TOML reads it (numbers, booleans, lists), else the plain string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _description(args, problem):
    from ..recording import default_description, description_from_dict, psins_preset, schedopt_layout
    if not args.data_keys:
        return None
    flags = {}
    for item in args.data_keys:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ProblemError("command line", "--data", f"cannot read {item!r}", "KEY=VALUE, e.g. axes=frd")
        flags[key.strip()] = _value(value.strip())
    if "preset" in flags or "format" in flags:
        return description_from_dict(flags, "command line")
    if problem is not None and problem.data is not None:
        base = problem.data
    elif args.format:
        base = psins_preset() if args.format == "psins-mat" else schedopt_layout(args.format)
    else:
        base = default_description(args.data)
    merged = base.to_dict()
    if "kind" in flags and flags["kind"] != base.kind:
        # Another kind has its own columns and units: the base's do not carry over.
        for k in ("gyro_columns", "accel_columns", "gyro_unit", "accel_unit"):
            merged.pop(k, None)
    return description_from_dict({**merged, **flags}, "command line")


def run(args):
    from ..align import align
    if args.out:
        check_out_path(args.out, "dir")
    if not Path(args.data).is_file():
        raise ProblemError(args.data, "file", "no such file" if not Path(args.data).exists() else "not a file",
                           "a recorded IMU file")
    problem = load_problem(args.problem) if args.problem else None
    res = align(args.data, problem, description=_description(args, problem), format=args.format,
                schedule_source=args.schedule_source, nominal=args.nominal, progress=args.progress)
    out = res.to_dict()
    if args.out:
        from .._io import atomic_write_text
        from ..figures import plot_alignment, save_figure
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        save_figure(plot_alignment(res), d / "alignment.png")
        atomic_write_text(d / "align.json", dumps(out) + "\n")
    if args.json:
        print_json(out)
        return 0
    print_text(res, out)
    if args.out:
        print(f"wrote {Path(args.out) / 'align.json'} and {Path(args.out) / 'alignment.png'}")
    return 0


def _sig(v):
    return "  n/a" if v is None else f"{v:8.3f}\""


def print_text(res, out):
    """The result for people."""
    fs = out["sample_rate_hz"]
    print(f"data: {out['data']['file']} ({out['data']['format']}), {out['samples']} samples at {fs:g} Hz, "
          f"{out['duration_s']:g} s; lead-in {out['lead_in_s']:g} s for the coarse alignment, fine alignment "
          f"{out['fine_s']:g} s")
    det = res.detected
    print(f"detected schedule ({out['schedule_source']} schedule used by the filter):")
    for k, p in enumerate(det.positions):
        extra = " (after the lead-in)" if k == 0 else ""
        print(f"  position {k + 1}: {p.axis} {p.angle / units.DEG:10.4f} deg, dwell {p.dwell:8.2f} s{extra}")
        if k < len(det.transitions):
            t = det.transitions[k]
            print(f"  turn {k + 1}:     {t.axis} {t.angle / units.DEG:+10.4f} deg in {t.duration:.2f} s (peak "
                  f"{t.peak_rate / units.DPS:.3g} deg/s) from t = {t.start:.2f} s")
    print("attitude of the IMU at the end (filter 1-sigma):")
    for a in ("pitch", "roll", "heading"):
        print(f"  {a:8s} {out['attitude_deg'][a]:14.6f} deg  +- {_sig(out['sigma_arcsec'][a])}")
    b = out["body_attitude_deg"]
    print(f"base (IMU at gimbal angles zero; {out['body_attitude_source']}): pitch {b['pitch']:.6f}, roll "
          f"{b['roll']:.6f}, heading {b['heading']:.6f} deg")
    if not out["converged"]:
        print(f"  {out['sigma_note']}")
    lp = out.get("linear_prediction_arcsec")
    if lp:
        print(f"designer's prediction for this schedule: heading 1-sigma {lp['heading']:.3f}\" (the filter's "
              f"{_sig(out['body_sigma_arcsec']['heading']).strip()})")
    se = out["sensor_estimates"]
    print("sensor estimates: drift [" + ", ".join(f"{x:.4g}" for x in se["gyro_bias_dph"]) + "] deg/h, bias ["
          + ", ".join(f"{x:.4g}" for x in se["accel_bias_ug"]) + "] ug")
    t = out.get("truth")
    if t:
        e, s = t["error_arcsec"], t["in_sigmas"]
        print("error against the file's truth: " + ", ".join(
            f"{a} {e[a]:+.3f}\"" + ("" if s[a] is None else f" ({s[a]:+.2f} sigma)") for a in ("pitch", "roll",
                                                                                                "heading"))
              + "  (one recording: one draw of the error, not its spread)")
    r = out.get("reference")
    if r:
        d = r["difference_arcsec"]
        line = f"difference from the file's reference result ({r.get('name', 'reference')}): heading " \
               f"{d['heading']:+.3f}\""
        if "phi_sigma_ratio" in r:
            ratio = r["phi_sigma_ratio"]["up"]
            line += f"; its 1-sigma {r['phi_sigma_arcsec']['up']:.3f}\"" + \
                ("" if ratio is None else f" (this filter's / its: {ratio:.4f})")
        print(line)
    for w in out["warnings"]:
        print(f"warning [{w['code']}]: {w['message']}")
    print("assumptions: " + "; ".join(out["assumptions"]))
    print(f"wall time {out['wall_s']:.2f} s")
