"""Plain constants of the compiled kernels: the tile width, the series bounds, and values of
the numpy modules repeated here so that the kernels see plain constants.

Copies, not imports: numba freezes a global into the compiled code and the kernels' cache is
stamped with this package's digest only (``compilation.py``), so a changed original elsewhere
would not recompile them; ``test/unit/core/test_kernel_constants.py`` checks every copy against
its original."""
from __future__ import annotations

import math

TILE = 8  # filters per QR tile (the SIMD width over which the Householder sweep runs)
SINC_SERIES_MAX = 0.1  # |theta / 2| up to which sin(y) / y is a series (beyond: sin(y) / y itself)
ROT_SERIES_MAX = 0.1  # heading offset [rad] from the centre sigma point up to which it is a series
ATAN_SERIES_MAX = 0.05  # tangent of a track angle offset up to which atan is a series
# row kinds (types.ROW_NAMES order; repeated here so that the kernels see plain constants)
_NORTH, _EAST, _GNSS_UP, _BARO, _TRACK, _TURN_RATE = range(6)
_V_MIN = 0.5  # dynamics.V_MIN
_SLOW_SPEED, _CRUISE_SPEED = 1.0, 3.0  # dynamics.SLOW_SPEED, CRUISE_SPEED [m/s]
_TWO_PI = 2.0 * math.pi
_PI = math.pi
_D2R = math.pi / 180.0
_R2D = 180.0 / math.pi
_LOG_2PI = math.log(2.0 * math.pi)
# WGS-84 (geodesy.py)
_A = 6378137.0
_F = 1.0 / 298.257223563
_B = _A * (1.0 - _F)
_E2 = _F * (2.0 - _F)
_EP2 = _E2 / (1.0 - _E2)
