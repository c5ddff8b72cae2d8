"""The ISA troposphere (ICAO Doc 7488): static pressure <-> pressure altitude above a QNH.

Valid below 11 km. Used to read ``sensor_msgs/FluidPressure`` as an altitude and to write an
altitude as a pressure.
"""
from __future__ import annotations

import numpy as np

from ..core.frames import GRAVITY

# Sea-level temperature [K], lapse rate [K/m], gas constant of dry air [J/(kg K)].
ISA_T0 = 288.15
ISA_LAPSE = 0.0065
ISA_R = 287.05287
ISA_EXPONENT = ISA_R * ISA_LAPSE / GRAVITY  # ~0.190263 [-]


def isa_altitude(pressure_pa, qnh_pa: float = 101325.0):
    """ISA pressure altitude [m] above the QNH reference (MSL) of static pressure [Pa]."""
    p = np.asarray(pressure_pa, dtype=float)
    return (ISA_T0 / ISA_LAPSE) * (1.0 - (p / qnh_pa) ** ISA_EXPONENT)


def isa_pressure(altitude_m, qnh_pa: float = 101325.0):
    """Inverse of :func:`isa_altitude`: static pressure [Pa] at altitude [m] MSL."""
    h = np.asarray(altitude_m, dtype=float)
    return qnh_pa * (1.0 - ISA_LAPSE * h / ISA_T0) ** (1.0 / ISA_EXPONENT)


def isa_slope(pressure_pa, qnh_pa: float = 101325.0):
    """d(altitude) / d(pressure) [m/Pa] of :func:`isa_altitude` at ``pressure_pa`` [Pa]."""
    p = pressure_pa
    return -(ISA_T0 / ISA_LAPSE) * ISA_EXPONENT * (p / qnh_pa) ** (ISA_EXPONENT - 1.0) / qnh_pa
