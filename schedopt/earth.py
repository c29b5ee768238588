"""WGS-84 Earth model: radii of curvature, normal gravity and Earth rate."""

import numpy as np

#: Earth rotation rate [rad/s].
RATE = 7.292115e-5
#: WGS-84 semi-major axis [m].
A = 6378137.0
#: WGS-84 flattening [-].
F = 1.0 / 298.257223563
#: First eccentricity squared [-].
E2 = F * (2.0 - F)
#: Geocentric gravitational constant GM [m^3/s^2].
GM = 3.986004418e14
#: Normal gravity at the equator and at the pole [m/s^2] (WGS-84).
GAMMA_E = 9.7803253359
GAMMA_P = 9.8321849378
_B = A * (1.0 - F)
#: Somigliana constant k = b gamma_p / (a gamma_e) - 1, as published (TR8350.2).
_K = 0.00193185265241
_M = RATE**2 * A**2 * _B / GM


def principal_radii(latitude):
    """Meridian and prime-vertical radii of curvature.

    Parameters
    ----------
    latitude : float or array_like
        Geodetic latitude [rad].

    Returns
    -------
    rm, rn : float or ndarray
        Meridian radius and prime-vertical (normal) radius [m].
    """
    s2 = np.sin(latitude) ** 2
    w = np.sqrt(1.0 - E2 * s2)
    return A * (1.0 - E2) / w**3, A / w


def gravity(latitude, height=0.0):
    """Magnitude of WGS-84 normal gravity (Somigliana with height correction).

    Parameters
    ----------
    latitude : float or array_like
        Geodetic latitude [rad].
    height : float or array_like
        Height above the ellipsoid [m].

    Returns
    -------
    float or ndarray
        Normal gravity [m/s^2], pointing down.
    """
    s2 = np.sin(latitude) ** 2
    g0 = GAMMA_E * (1.0 + _K * s2) / np.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + _M - 2.0 * F * s2) * height
                 + 3.0 * height**2 / A**2)


def rate_n(latitude):
    """Earth rate resolved in the ENU navigation frame.

    Parameters
    ----------
    latitude : float
        Geodetic latitude [rad].

    Returns
    -------
    ndarray, shape (3,)
        ``[0, W cos L, W sin L]`` [rad/s].
    """
    return np.array([0.0, RATE * np.cos(latitude), RATE * np.sin(latitude)])


def gravity_n(latitude, height=0.0):
    """Gravity vector in ENU [m/s^2], shape (3,): ``[0, 0, -g]``.

    Parameters
    ----------
    latitude : float
        Geodetic latitude [rad].
    height : float
        Height above the ellipsoid [m].

    Returns
    -------
    ndarray, shape (3,)
        ``[0, 0, -g]`` with ``g`` = :func:`gravity` [m/s^2].
    """
    return np.array([0.0, 0.0, -float(gravity(latitude, height))])
