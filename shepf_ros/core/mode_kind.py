"""A mode's kind: its lateral sub-model times its vertical one, as one small integer.

``code = lateral index * len(VERTICAL) + vertical index`` (:class:`ModeKind`). The model's modes
carry it (``ModeSpec.kind``, ``HybridModel.kinds``), and one int array of codes travels to the
process noise, the dynamics, the vertical-speed evidence and the compiled time update, which
decode it with :func:`turning` and :func:`level`: plain integer arithmetic, so the same two
functions run on numpy arrays and, compiled, inside the kernels (``kernels/process.py``).
"""
from __future__ import annotations

from enum import IntEnum

LATERAL = ("heading_hold", "turning")
VERTICAL = ("constant_height", "descent", "climb")  # descent and climb follow the vertical input
_N_VERTICAL = len(VERTICAL)
_TURNING = LATERAL.index("turning")
_LEVEL = VERTICAL.index("constant_height")


class ModeKind(IntEnum):
    """The six kinds of mode: lateral sub-model x vertical sub-model."""

    HEADING_HOLD_CONSTANT_HEIGHT = 0
    HEADING_HOLD_DESCENT = 1
    HEADING_HOLD_CLIMB = 2
    TURNING_CONSTANT_HEIGHT = 3
    TURNING_DESCENT = 4
    TURNING_CLIMB = 5

    @classmethod
    def of(cls, lateral: str, vertical: str) -> ModeKind:
        """The kind of a mode with these sub-models (names in ``LATERAL``, ``VERTICAL``)."""
        return cls(LATERAL.index(lateral) * _N_VERTICAL + VERTICAL.index(vertical))

    @property
    def lateral(self) -> str:
        return LATERAL[lateral_index(int(self))]

    @property
    def vertical(self) -> str:
        return VERTICAL[vertical_index(int(self))]


def lateral_index(kind):
    """Index into ``LATERAL`` of kind codes (int or int array)."""
    return kind // _N_VERTICAL


def vertical_index(kind):
    """Index into ``VERTICAL`` of kind codes (int or int array)."""
    return kind % _N_VERTICAL


def turning(kind):
    """True where the kind's lateral sub-model turns (int or int array -> bool or bool array)."""
    return kind // _N_VERTICAL == _TURNING


def level(kind):
    """True where the kind's vertical sub-model holds the height (constant height)."""
    return kind % _N_VERTICAL == _LEVEL

