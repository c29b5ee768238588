import math

from numpy.testing import assert_allclose

from schedopt import units


def test_angle_units_chain():
    assert_allclose(180 * units.DEG, math.pi, rtol=1e-15)
    assert_allclose(3600 * units.ARCSEC, units.DEG, rtol=1e-15)
    assert_allclose(60 * units.ARCMIN, units.DEG, rtol=1e-15)


def test_rate_and_noise_units():
    # 1 deg/h is 4.8481e-6 rad/s; 1 deg/sqrt(h) is 2.9089e-4 rad/sqrt(s) (Titterton & Weston).
    assert_allclose(units.DPH, 4.84813681109536e-6, rtol=1e-12)
    assert_allclose(units.DPSH, 2.908882086657216e-4, rtol=1e-12)
    assert_allclose(units.UG, 9.80665e-6, rtol=1e-15)
    assert_allclose(units.PPM, 1e-6, rtol=0)
