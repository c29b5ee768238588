"""Synthetic turntable recordings for the recording tests (exact increments plus seeded IMU errors).

The ideal increments come from the simulator's truth generator (:mod:`schedopt.sim.truth`),
whose exactness its own tests prove; here they are checked once more against the closed
form of a static IMU.
"""

import numpy as np
from numpy.testing import assert_allclose

from conftest import make_problem
from schedopt import units
from schedopt.recording import Recording
from schedopt.schedule import Schedule
from schedopt.sim.truth import ideal_increments


def synthetic(angles_deg=(0.0, 180.0), dwells=(60.0, 60.0), axes=None, mech_axes='["z"]', rate_hz=100.0,
              heading=30.0, pitch=0.0, roll=0.0, lat=34.2, arw_dpsh=0.001, vrw_ugpshz=10.0, gyro_bias_dph=0.01,
              accel_bias_ug=50.0, max_rate_dps=20.0, max_accel_dps2=20.0, seed=0):
    """A recording of a 60 s static lead-in (the problem's coarse alignment) then a schedule.

    Returns
    -------
    recording : Recording
        With ``site`` metadata; the noise of ``arw_dpsh`` [deg/sqrt(h)] and
        ``vrw_ugpshz`` [ug/sqrt(Hz)] and constant biases are drawn from ``seed``.
    schedule : Schedule
    problem : Problem
    """
    problem = make_problem(lat=lat, heading=heading, pitch=pitch, roll=roll, axes=mech_axes, rate=max_rate_dps,
                           accel=max_accel_dps2, fine=10000.0)
    sched = Schedule.from_angles(np.radians(angles_deg), dwells, problem.mechanism, axes)
    ideal = ideal_increments(problem, sched, rate_hz)
    dt = 1.0 / rate_hz
    n = ideal.dtheta.shape[0]
    rng = np.random.default_rng(seed)
    bg = rng.standard_normal(3) * gyro_bias_dph * units.DPH
    ba = rng.standard_normal(3) * accel_bias_ug * units.UG
    dth = ideal.dtheta + bg * dt + arw_dpsh * units.DPSH * np.sqrt(dt) * rng.standard_normal((n, 3))
    dv = ideal.dvel + ba * dt + vrw_ugpshz * units.UGPSHZ * np.sqrt(dt) * rng.standard_normal((n, 3))
    times = (np.arange(n) + 1) * dt
    meta = {"site": {"latitude": problem.site.latitude, "longitude": 0.0, "height": problem.site.height},
            "truth": {"gyro_bias": bg, "accel_bias": ba, "arw": arw_dpsh * units.DPSH,
                      "vrw": vrw_ugpshz * units.UGPSHZ, "lead_in": problem.alignment.coarse_time}}
    return Recording(times, dth, dv, dt, "synthetic", "memory", None, meta), sched, problem


def test_factory_static_part_is_earth_rate_and_gravity():
    rec, _, problem = synthetic(arw_dpsh=0.0, vrw_ugpshz=0.0, gyro_bias_dph=0.0, accel_bias_ug=0.0)
    mat_sn = problem.attitude.mat_nb.T
    dt = rec.sample_interval
    assert_allclose(rec.dtheta[:6000], np.broadcast_to(mat_sn @ problem.site.rate_n * dt, (6000, 3)),
                    rtol=1e-12, atol=1e-20)
    assert_allclose(rec.dvel[:6000], np.broadcast_to(mat_sn @ -problem.site.gravity_n * dt, (6000, 3)),
                    rtol=1e-12, atol=1e-18)
