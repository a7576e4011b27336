"""Units: the SI value of one unit, written once (``x_si = x_deg * DEG``, ``x_deg = x_si / DEG``).

flightnav computes in SI (see :mod:`flightnav.nav`); names with a unit suffix (``alt_ft``,
``heading_deg``, ``gyro_bias_deg_h``) hold values in that unit and are converted with these
factors at the edges: file and scenario readers, the command line, the HUD, figures.
"""

from __future__ import annotations

import math

#: One degree, rad.
DEG = math.pi / 180.0
#: One arc minute, rad.
ARCMIN = DEG / 60.0
#: One arc second, rad.
ARCSEC = DEG / 3600.0
#: One degree per hour, rad/s.
DEG_H = DEG / 3600.0
#: One degree per root hour (angle random walk), rad/sqrt(s).
DEG_SQRT_H = DEG / 60.0
#: Standard gravity, m/s^2 (the unit ``g``; also JSBSim's constant for load factors).
G0 = 9.80665
#: One milli-g, m/s^2.
MG = 1e-3 * G0
#: One micro-g, m/s^2.
UG = 1e-6 * G0
#: One foot, m (exact).
FT = 0.3048
#: One knot, m/s (exact).
KT = 1852.0 / 3600.0
