import numpy as np
from numpy.testing import assert_allclose

from schedopt import earth, units


def test_normal_gravity_published_values():
    # WGS-84 (NIMA TR8350.2): equator 9.7803253359, pole 9.8321849378 m/s^2.
    assert_allclose(earth.gravity(0.0), 9.7803253359, atol=1e-10)
    assert_allclose(earth.gravity(np.pi / 2), 9.8321849378, atol=1e-9)
    # Somigliana with the published constants k = 0.00193185265241 and
    # e^2 = 0.00669437999013 (TR8350.2, table 3.4) as an independent evaluation.
    lat = np.linspace(-1.5, 1.5, 31)
    s2 = np.sin(lat) ** 2
    ref = 9.7803253359 * (1 + 0.00193185265241 * s2) / np.sqrt(1 - 0.00669437999013 * s2)
    assert_allclose(earth.gravity(lat), ref, rtol=1e-12)


def test_gravity_height_gradient():
    # Free-air gradient is about -3.086e-6 s^-2 near the surface.
    g0, g1 = earth.gravity(45 * units.DEG, 0.0), earth.gravity(45 * units.DEG, 1000.0)
    assert_allclose((g1 - g0) / 1000.0, -3.086e-6, rtol=2e-3)


def test_radii_closed_forms():
    rm, rn = earth.principal_radii(0.0)
    assert_allclose(rn, earth.A, rtol=1e-15)
    assert_allclose(rm, earth.A * (1 - earth.E2), rtol=1e-15)
    rm, rn = earth.principal_radii(np.pi / 2)
    assert_allclose(rm, rn, rtol=1e-14)  # equal at the pole: a / sqrt(1 - e^2)
    assert_allclose(rn, earth.A / np.sqrt(1 - earth.E2), rtol=1e-14)


def test_earth_rate_vector():
    lat = 34.2 * units.DEG
    w = earth.rate_n(lat)
    assert_allclose(np.linalg.norm(w), earth.RATE, rtol=1e-15)
    assert_allclose(w, [0.0, earth.RATE * np.cos(lat), earth.RATE * np.sin(lat)], rtol=1e-15)
    assert_allclose(earth.gravity_n(lat)[:2], 0.0, atol=0)
