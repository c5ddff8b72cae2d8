"""The compiled kernels' constants (``core/kernels/constants.py``) against the numpy modules they
copy: the same values, to the bit.

They are copies, not imports, on purpose: numba freezes a global into the compiled code, and
the kernels' cache is stamped with the digest of the kernels package only
(``kernels/compilation.py``), so an imported constant changed in ``dynamics.py`` would leave
every cached kernel with the old value. A copy inside the package recompiles them; this test
keeps the copy equal to its original.
"""
import math

import numpy as np

from shepf_ros.core import bank, dynamics, frames, geodesy, state, types
from shepf_ros.core.kernels import constants

# every constant of kernels/constants.py -> its originals in the numpy modules
ORIGINALS = {
    "_NORTH": [types.NORTH], "_EAST": [types.EAST], "_GNSS_UP": [types.GNSS_UP], "_BARO": [types.BARO],
    "_TRACK": [types.TRACK], "_TURN_RATE": [types.TURN_RATE],
    "_V_MIN": [dynamics.V_MIN], "_SLOW_SPEED": [dynamics.SLOW_SPEED],
    "_CRUISE_SPEED": [dynamics.CRUISE_SPEED],
    "_TWO_PI": [frames.TWO_PI, state.TWO_PI, 2.0 * np.pi],
    "_PI": [np.pi],
    "_D2R": [float(np.radians(1.0))],
    "_R2D": [float(np.degrees(1.0))],
    "_LOG_2PI": [bank.LOG_2PI],
    "_A": [geodesy.WGS84_A], "_F": [geodesy.WGS84_F], "_B": [geodesy.WGS84_B], "_E2": [geodesy.WGS84_E2],
    "_EP2": [geodesy.WGS84_EP2],
}
# the kernels' own settings: no numpy original (the numpy code has no tiles, no series)
KERNEL_OWN = {"TILE", "SINC_SERIES_MAX", "ROT_SERIES_MAX", "ATAN_SERIES_MAX"}


def _constants() -> dict:
    return {name: value for name, value in vars(constants).items()
            if name.lstrip("_").isupper() and isinstance(value, (int, float))}


def test_every_kernel_constant_is_its_numpy_original():
    found = _constants()
    assert set(found) == set(ORIGINALS) | KERNEL_OWN, "a constant without its original here"
    for name, originals in ORIGINALS.items():
        for original in originals:
            assert type(found[name]) is type(original), name
            assert found[name] == original, f"constants.py {name} = {found[name]!r}, original {original!r}"


def test_the_conversions_are_those_the_numpy_code_applies():
    x = np.linspace(-400.0, 400.0, 1601)
    assert np.array_equal(x * constants._D2R, np.radians(x))
    assert np.array_equal(x * constants._R2D, np.degrees(x))
    assert constants._LOG_2PI == math.log(2.0 * math.pi)
