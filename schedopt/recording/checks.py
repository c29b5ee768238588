"""Physical checks of a recording's static parts: units, sample interval, static base, lead-in.

On a static base an IMU senses only gravity and the Earth rate, so the static dwells
(found by :func:`schedopt.recording.detect_schedule`) tell whether the file was read
right:

gravity
    First over the whole recording (the median of 1 s means, before any dwell is
    detected), then over each dwell: the mean specific force magnitude must be the
    local normal gravity (WGS-84 at the site, or 9.780-9.833 m/s^2 without one) within
    ``gravity_tolerance`` plus four standard deviations of the mean. A factor ``1/dt`` means rates read as
    increments, ``dt`` increments read as rates, 9.81 a unit of g taken for m/s^2, ...;
    the message names the likely mistake.
earth_rate
    The mean angular rate magnitude must be the Earth rate (15.04 deg/h) within
    ``gyro_bias_tolerance`` plus four standard deviations of the mean; with a site its
    vertical component (along the measured specific force) must also be
    ``W sin(latitude)``. This catches degrees taken for radians, deg/h for deg/s,
    increments for rates and a wrong sample interval. Set ``gyro_bias_tolerance`` to
    None for gyros too coarse to sense the Earth rate (most MEMS).
static_gyro, static_accel
    A dwell must be still. The Allan deviation of the block means at ``block_s`` and at
    ten times it must fall like white noise (by ``sqrt(10)``); base motion slower than
    the short block (sway, a vehicle rocking) does not average out and fails the test
    when the long-block deviation exceeds ``scatter_factor`` times the white-noise
    value. With the IMU's noise densities given, the short-block deviation must also be
    within ``scatter_factor`` of what they predict.
lead_in
    The static time before the first turn must hold the coarse alignment: at least
    :data:`MIN_LEAD_IN_S` and at least the given ``lead_in_s``.
"""

from dataclasses import dataclass

import numpy as np

from .. import earth, units
from .detect import detect_schedule
from .recording import RecordingError

#: Shortest static lead-in accepted for the analytic coarse alignment [s]. Averaging
#: gravity and the Earth rate over 10 s leaves a navigation-grade gyro (ARW 0.0005
#: deg/sqrt(h)) a heading noise of a few arc minutes at mid latitudes, well inside the
#: fine alignment's usual 1 deg initial heading sigma; shorter lead-ins leave the
#: coarse heading to noise and transients of the last turn.
MIN_LEAD_IN_S = 10.0
#: Normal gravity between the equator and the poles at sea level [m/s^2] (WGS-84).
GRAVITY_RANGE = (earth.GAMMA_E, earth.GAMMA_P)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check.

    Parameters
    ----------
    name : str
        ``gravity``, ``earth_rate``, ``earth_rate_vertical``, ``static_gyro``,
        ``static_accel`` or ``lead_in``.
    position : int or None
        1-based position (dwell) checked; None for the whole-recording checks.
    passed : bool
        True when the check passed.
    value, expected, tolerance : float
        Measured value, expected value and accepted deviation, SI: [m/s^2] for
        ``gravity`` and the Allan deviations of ``static_accel``, [rad/s] for the
        Earth-rate checks and ``static_gyro``, [s] for ``lead_in``.
    message : str
        What was found and, on failure, the likely cause.
    span : tuple of float or None
        Time span ``(start, end)`` [s] checked; None for ``lead_in``.
    """

    name: str
    position: int
    passed: bool
    value: float
    expected: float
    tolerance: float
    message: str
    span: tuple = None

    def to_dict(self):
        """JSON-ready (SI values).

        Returns
        -------
        dict
            The fields by name, ``span`` as ``span_s`` (a list ``[start, end]`` [s] or None).
        """
        return {"name": self.name, "position": self.position, "passed": self.passed, "value": self.value,
                "expected": self.expected, "tolerance": self.tolerance, "message": self.message,
                "span_s": None if self.span is None else list(self.span)}


@dataclass(frozen=True)
class CheckReport:
    """All checks of a recording.

    Parameters
    ----------
    results : tuple of CheckResult
        The checks in the order they ran.
    detected : DetectedSchedule or None
        The dwells the checks ran on; None when a whole-recording check failed before
        the schedule was detected.
    source : str
        File (or other origin) of the recording.
    """

    results: tuple
    detected: object
    source: str

    @property
    def passed(self):
        """True when every check passed."""
        return all(r.passed for r in self.results)

    @property
    def failures(self):
        """The failed checks."""
        return tuple(r for r in self.results if not r.passed)

    def raise_if_failed(self):
        """Raise :class:`RecordingError` for the first failed check.

        Raises
        ------
        RecordingError
            Keyed ``check <name> (position <k>)`` or ``(whole recording)``, with the check's message.
        """
        for r in self.results:
            if not r.passed:
                where = f"position {r.position}" if r.position else "whole recording"
                raise RecordingError(self.source, f"check {r.name} ({where})", r.message)

    def to_dict(self):
        """JSON-ready.

        Returns
        -------
        dict
            ``passed`` (bool) and ``results`` (list of :meth:`CheckResult.to_dict`).
        """
        return {"passed": self.passed, "results": [r.to_dict() for r in self.results]}


_FACTORS = [("1/dt", None), ("dt", None), ("g", units.G0), ("1/g", 1 / units.G0), ("1000", 1e3), ("1/1000", 1e-3),
            ("deg", units.DEG), ("1/deg", 1 / units.DEG), ("3600", 3600.0), ("1/3600", 1 / 3600.0)]


def _diagnose(ratio, dt, sensor):
    """The likely cause of a magnitude ``ratio`` times the expected one."""
    hints = {
        "1/dt": "rates or specific forces read as increments (kind = 'rates'?)",
        "dt": "increments read as rates (kind = 'increments'?)",
        "g": "m/s^2 read as g (accel_unit?)" if sensor == "accel" else None,
        "1/g": "g read as m/s^2 (accel_unit = 'g'?)" if sensor == "accel" else None,
        "1000": "a unit 1000 times too large (mm/s, mg or mrad read as m/s, g or rad?)",
        "1/1000": "a unit 1000 times too small",
        "deg": "radians read as degrees (gyro_unit?)" if sensor == "gyro" else None,
        "1/deg": "degrees read as radians (gyro_unit = 'deg' or 'deg/s'?)" if sensor == "gyro" else None,
        "3600": "deg/h read as deg/s, or s read as h (gyro_unit?)" if sensor == "gyro" else None,
        "1/3600": "deg/s read as deg/h (gyro_unit?)" if sensor == "gyro" else None,
    }
    for name, f in _FACTORS:
        f = {"1/dt": 1 / dt, "dt": dt}.get(name, f)
        if hints[name] and abs(ratio / f - 1) < 0.05:
            return hints[name]
    return f"a sample interval of {dt * ratio:.4g} s instead of {dt:.6g} s would explain it (sample_interval_s?)"


def _allan(x, m):
    """Allan deviation of the rows of ``x`` (n, 3) for blocks of ``m`` samples, rms over axes."""
    k = x.shape[0] // m
    if k < 3:
        return None, k
    means = x[:k * m].reshape(k, m, -1).mean(axis=1)
    return float(np.sqrt(0.5 * np.mean(np.sum(np.diff(means, axis=0) ** 2, axis=1)) / x.shape[1])), k


def check_recording(recording, site=None, detected=None, lead_in_s=None, gravity_tolerance=0.1,
                    gyro_bias_tolerance=5.0 * units.DPH, gyro_noise=None, accel_noise=None, scatter_factor=3.0,
                    block_s=0.1, settle_s=2.0, min_lead_in_s=MIN_LEAD_IN_S, raise_on_failure=True,
                    detect_options=None):
    """Run the physical checks of the module docstring on every static dwell.

    Parameters
    ----------
    recording : Recording
        The data to check.
    site : Site, optional
        Latitude and height of the test (default: the recording's own ``site``, if any).
    detected : DetectedSchedule, optional
        Dwells to check (default: :func:`detect_schedule` of the recording).
    lead_in_s : float, optional
        Static time the coarse alignment needs at position 1 [s].
    gravity_tolerance : float
        Accepted deviation of the specific force magnitude [m/s^2] (default 0.1, about
        10 mg: the accelerometer bias of an industrial IMU).
    gyro_bias_tolerance : float or None
        Accepted deviation of the rate magnitude from the Earth rate [rad/s] (default
        5 deg/h); None skips the Earth-rate checks.
    gyro_noise : float, optional
        Gyro angle random walk [rad/sqrt(s)], to bound the scatter on a dwell.
    accel_noise : float, optional
        Accelerometer velocity random walk [m/s/sqrt(s)].
    scatter_factor : float
        Accepted ratio of the observed scatter to the white-noise value [-].
    block_s : float
        Short averaging block of the static test [s].
    settle_s : float
        Time next to a turn left out of a dwell [s].
    min_lead_in_s : float
        Shortest static lead-in [s].
    raise_on_failure : bool
        Raise :class:`RecordingError` for the first failed check (default) instead of
        only reporting it.
    detect_options : dict, optional
        Keyword arguments of :func:`detect_schedule` when ``detected`` is not given
        (``lead_in_s``, ``gimbals``, ...); detection runs after the whole-recording
        gravity and Earth-rate checks, which tell a unit mistake first.

    Returns
    -------
    CheckReport
        Every check that ran; when the whole-recording gravity or Earth-rate check fails
        the report holds only those and ``detected`` is None.

    Raises
    ------
    RecordingError
        For the first failed check, when ``raise_on_failure``.
    """
    rec = recording
    site = rec.site if site is None else site
    dt = rec.sample_interval
    n = len(rec)
    settle = int(round(settle_s / dt))
    step = rec.intervals()
    if site is not None:
        g, g_tol = site.gravity, gravity_tolerance
    else:
        g, g_tol = 0.5 * sum(GRAVITY_RANGE), 0.5 * (GRAVITY_RANGE[1] - GRAVITY_RANGE[0]) + gravity_tolerance

    # Whole-recording magnitudes first: gravity dominates the specific force even while
    # the table turns, and an alignment recording is static most of the time, so the
    # medians of 1 s means tell a unit or interval mistake before any dwell is found
    # (detection on such data would be meaningless).
    results = []
    m = max(1, min(n, int(round(1.0 / dt))))
    k = n // m
    T_blk = step[:k * m].reshape(k, m).sum(axis=1)
    f_blk = np.linalg.norm(rec.dvel[:k * m].reshape(k, m, 3).sum(axis=1), axis=1) / T_blk
    w_blk = np.linalg.norm(rec.dtheta[:k * m].reshape(k, m, 3).sum(axis=1), axis=1) / T_blk
    f_med, w_med = float(np.median(f_blk)), float(np.median(w_blk))
    span = (rec.start_time, float(rec.times[-1]))
    ok = abs(f_med - g) <= g_tol
    msg = f"median specific force {f_med:.6g} m/s^2 over 1 s means, local gravity {g:.6g} m/s^2 (+- {g_tol:.3g})"
    if not ok:
        msg += f"; {f_med / g:.4g} times gravity: {_diagnose(f_med / g, dt, 'accel')}"
    results.append(CheckResult("gravity", None, bool(ok), f_med, g, g_tol, msg, span))
    if gyro_bias_tolerance is not None:
        noise = float(np.median(np.abs(w_blk - w_med))) * 1.4826 * 4.0
        tol = gyro_bias_tolerance + noise
        ok = abs(w_med - earth.RATE) <= tol
        msg = (f"median rate {w_med / units.DPH:.6g} deg/h over 1 s means, Earth rate {earth.RATE / units.DPH:.6g} "
               f"deg/h (+- {tol / units.DPH:.3g})")
        if not ok:
            msg += f"; {w_med / earth.RATE:.4g} times the Earth rate: {_diagnose(w_med / earth.RATE, dt, 'gyro')}"
        results.append(CheckResult("earth_rate", None, bool(ok), w_med, earth.RATE, tol, msg, span))
    if not all(r.passed for r in results):
        report = CheckReport(tuple(results), None, rec.source)
        if raise_on_failure:
            report.raise_if_failed()
        return report

    det = detect_schedule(rec, **(detect_options or {})) if detected is None else detected
    need = max(min_lead_in_s, lead_in_s or 0.0)
    ok = det.first_static >= need - 0.5 * dt
    results.append(CheckResult("lead_in", 1, bool(ok), det.first_static, need, 0.0,
                               f"static for {det.first_static:.6g} s before the first turn"
                               + ("" if ok else f"; the coarse alignment needs at least {need:.6g} s")))

    for k, p in enumerate(det.positions):
        a = p.first + (settle if p.first > 0 else 0)
        b = p.stop - (settle if p.stop < n else 0)
        if b - a < 3:
            continue
        span = (float(rec.times[a] - step[a]), float(rec.times[b - 1]))
        pos = k + 1
        T = float(step[a:b].sum())
        dv, dth = rec.dvel[a:b], rec.dtheta[a:b]
        f_mean = dv.sum(axis=0) / T
        w_mean = dth.sum(axis=0) / T
        f_samples = dv / step[a:b, None]
        w_samples = dth / step[a:b, None]
        sd_f = float(np.linalg.norm(f_samples.std(axis=0))) / np.sqrt(b - a)
        sd_w = float(np.linalg.norm(w_samples.std(axis=0))) / np.sqrt(b - a)

        f = float(np.linalg.norm(f_mean))
        tol = g_tol + 4.0 * sd_f
        ok = abs(f - g) <= tol
        msg = f"mean specific force {f:.6g} m/s^2, local gravity {g:.6g} m/s^2 (+- {tol:.3g})"
        if not ok:
            msg += f"; {f / g:.4g} times gravity: {_diagnose(f / g, dt, 'accel')}"
        results.append(CheckResult("gravity", pos, bool(ok), f, g, tol, msg, span))

        if gyro_bias_tolerance is not None:
            w = float(np.linalg.norm(w_mean))
            tol = gyro_bias_tolerance + 4.0 * sd_w
            ok = abs(w - earth.RATE) <= tol
            msg = (f"mean rate {w / units.DPH:.6g} deg/h, Earth rate {earth.RATE / units.DPH:.6g} deg/h "
                   f"(+- {tol / units.DPH:.3g})")
            if not ok:
                msg += f"; {w / earth.RATE:.4g} times the Earth rate: {_diagnose(w / earth.RATE, dt, 'gyro')}"
            results.append(CheckResult("earth_rate", pos, bool(ok), w, earth.RATE, tol, msg, span))
            if site is not None and f > 0:
                up = float(w_mean @ f_mean / f)
                expect = earth.RATE * np.sin(site.latitude)
                ok = abs(up - expect) <= tol
                msg = (f"vertical rate {up / units.DPH:.6g} deg/h, W sin(latitude) {expect / units.DPH:.6g} deg/h "
                       f"(+- {tol / units.DPH:.3g})")
                if not ok:
                    msg += "; the site's latitude or the axes (axes, e.g. frd) may be wrong"
                results.append(CheckResult("earth_rate_vertical", pos, bool(ok), up, float(expect), tol, msg, span))

        m1 = max(2, int(round(block_s / dt)))
        for name, x, noise, unit_name, unit in (("static_gyro", w_samples, gyro_noise, "deg/h", units.DPH),
                                                ("static_accel", f_samples, accel_noise, "ug", units.UG)):
            a1, _ = _allan(x, m1)
            a2, k2 = _allan(x, 10 * m1)
            if a1 is None or a2 is None or k2 < 5:
                continue
            tau1 = m1 * dt
            white = a1 / np.sqrt(10.0)
            ok = a2 <= scatter_factor * white
            msg = (f"Allan deviation {a2 / unit:.4g} {unit_name} at {10 * tau1:.3g} s against {white / unit:.4g} "
                   f"{unit_name} for white noise from {tau1:.3g} s")
            expected, value, tol = white, a2, scatter_factor * white
            if ok and noise is not None:
                pred = noise / np.sqrt(tau1)
                ok = a1 <= scatter_factor * pred
                msg = (f"scatter {a1 / unit:.4g} {unit_name} over {tau1:.3g} s blocks against {pred / unit:.4g} "
                       f"{unit_name} from the IMU's noise density")
                expected, value, tol = pred, a1, scatter_factor * pred
            if not ok:
                msg += f": far above what IMU noise explains; the base is not static (dwell {span[0]:.6g}-" \
                       f"{span[1]:.6g} s)"
            results.append(CheckResult(name, pos, bool(ok), value, float(expected), float(tol), msg, span))

    report = CheckReport(tuple(results), det, rec.source)
    if raise_on_failure:
        report.raise_if_failed()
    return report
