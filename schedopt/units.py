"""Unit conversion constants: multiply an engineering value to get SI.

``x_rad = x_deg * DEG``; ``x_deg = x_rad / DEG``. Only problem files, the CLI,
reports and JSON output use engineering units.
"""

import math

#: Standard gravity used for ``g`` and micro-g units [m/s^2].
G0 = 9.80665

DEG = math.pi / 180.0                      #: degree [rad]
ARCMIN = DEG / 60.0                        #: arc minute [rad]
ARCSEC = DEG / 3600.0                      #: arc second [rad]
HOUR = 3600.0                              #: hour [s]
DPH = DEG / HOUR                           #: deg/h [rad/s]
DPSH = DEG / math.sqrt(HOUR)               #: deg/sqrt(h) [rad/sqrt(s)]
UG = 1e-6 * G0                             #: micro-g [m/s^2]
MG = 1e-3 * G0                             #: milli-g [m/s^2]
UGPSHZ = UG                                #: ug/sqrt(Hz) [m/s^2/sqrt(Hz)] == [m/s/sqrt(s)]
MPSPSH = 1.0 / math.sqrt(HOUR)             #: m/s/sqrt(h) [m/s/sqrt(s)]
PPM = 1e-6                                 #: part per million [-]
DPS = DEG                                  #: deg/s [rad/s]
DPS2 = DEG                                 #: deg/s^2 [rad/s^2]
