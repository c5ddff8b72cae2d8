"""The hybrid model: a procedure's modes, guards and noise, as the estimators use it (a frozen
record, built and validated from a model file by :mod:`.model_file`). The filter's settings are
apart (:mod:`.filter_config`); the model keeps only the ones its file asks for
(``filter_defaults``), which ``estimators.make_estimator`` starts from.

Modes are products of a lateral sub-mode (``LATERAL``) and a vertical one (``VERTICAL``), their
kind (:mod:`.mode_kind`); guards act on the features ``FEATURES`` (:mod:`.model_file` gives
their meaning, the transition probabilities are in :mod:`.transitions`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from .filter_config import FilterSettings
from .geodesy import Datum
from .mode_kind import LATERAL, VERTICAL, ModeKind, lateral_index, vertical_index
from .state import StateLayout

FEATURES = ("n", "e", "down", "psi_deg", "turn_rate_deg_s", "climb_rate_mps")


@dataclass(frozen=True)
class ModeSpec:
    name: str
    kind: ModeKind  # lateral x vertical sub-model

    @property
    def lateral(self) -> str:  # "heading_hold" | "turning"
        return self.kind.lateral

    @property
    def vertical(self) -> str:  # "constant_height" | "descent" | "climb"
        return self.kind.vertical


@dataclass(frozen=True)
class Guard:
    """State-dependent transition ``src -> dst``: fires when ``L f(x, u) - mu >= 0``.

    ``src``, ``dst`` index the modes (``HybridModel.guards``) or the sub-modes of one axis,
    ``LATERAL`` / ``VERTICAL`` (``lateral_guards`` / ``vertical_guards``).
    L: (r, 6) over ``FEATURES``, mu: (r,), Sigma: (r, r) positive definite.
    """

    src: int
    dst: int
    L: np.ndarray
    mu: np.ndarray
    Sigma: np.ndarray
    a: float
    b: float

    @cached_property
    def angle_rows(self) -> np.ndarray:  # (r,) bool: rows that read psi (wrapped to +-180 deg)
        return self.L[:, 3] != 0

    @cached_property
    def columns(self) -> np.ndarray:  # (c,) int64: the features L reads (nonzero columns)
        return np.flatnonzero(np.any(self.L != 0, axis=0))

    @cached_property
    def L_read(self) -> np.ndarray:  # (r, c): L on those features only
        return self.L[:, self.columns]


class GuardTable(NamedTuple):
    """One group of G guards (a model's mode, lateral or vertical guards) as arrays, the form the
    compiled transitions read (``kernels.guards``); rows beyond a guard's r are zero.

    src, dst, rows (G,) int64; L (G, 2, 6); mu (G, 2); Sigma (G, 2, 2); angle (G, 2) bool;
    a, b (G,). A guard with more than two rows keeps its r in ``rows`` and zeros elsewhere."""

    src: np.ndarray
    dst: np.ndarray
    rows: np.ndarray
    L: np.ndarray
    mu: np.ndarray
    Sigma: np.ndarray
    angle: np.ndarray
    a: np.ndarray
    b: np.ndarray


def guard_table(guards: tuple[Guard, ...]) -> GuardTable:
    """``guards`` as a :class:`GuardTable`."""
    G = len(guards)
    L, mu, Sigma, angle = np.zeros((G, 2, 6)), np.zeros((G, 2)), np.zeros((G, 2, 2)), np.zeros((G, 2), bool)
    for i, g in enumerate(guards):
        r = g.L.shape[0]
        if r <= 2:
            L[i, :r], mu[i, :r], Sigma[i, :r, :r], angle[i, :r] = g.L, g.mu, g.Sigma, g.angle_rows
    src, dst, rows = (np.array(v, np.int64) for v in ([g.src for g in guards], [g.dst for g in guards],
                                                      [g.L.shape[0] for g in guards]))
    return GuardTable(src, dst, rows, L, mu, Sigma, angle,
                      np.array([g.a for g in guards], float), np.array([g.b for g in guards], float))


@dataclass(frozen=True)
class ProcessNoise:
    """Model-error spectral densities (per second) added to the inputs' noise (noise.py)."""

    horizontal: float = 1e-4  # m^2/s on n and e
    vertical: float = 1e-4  # m^2/s on d in climb / descent modes
    level: float = 1e-4  # m^2/s on d in constant-height modes
    heading_hold: float = 1e-6  # rad^2/s on psi
    turning: float = 1e-5  # rad^2/s on psi
    turn_rate: float = 1e-6  # rad^2/s^3 on omega (a random walk)
    lateral_acceleration: float = 0.0  # m/s^2: unpredictable lateral acceleration, psi noise (a/V)^2
    velocity_bias: float = 1e-8  # (m/s)^2/s on each velocity bias
    baro_bias: float = 1e-3  # m^2/s on the baro bias
    timing: float = 0.0  # s^2/s: diffusion of the data's timing error; n and e get timing * V^2
    timing_correlation: float = 0.0  # s: correlation time of that error (0: a random walk), noise.py
    acceleration: float = 0.0  # m^2/s^3: white acceleration the velocity samples miss: a velocity held
    # for tau s errs by a random walk of this intensity, its position by acceleration * tau^3 / 3 (noise.py)


@dataclass(frozen=True)
class HybridModel:
    """Everything the estimators need to know about a procedure, validated."""

    name: str
    modes: tuple[ModeSpec, ...]
    initial_mode: int
    datum: Datum | None
    projection: str
    dt_nominal: float
    layout: StateLayout
    track_measurement: bool
    guards: tuple[Guard, ...]
    lateral_guards: tuple[Guard, ...]
    vertical_guards: tuple[Guard, ...]
    imm_rates: np.ndarray | None  # (M, M) generator [1/s], rows sum to 0
    P0: np.ndarray  # (n,) initial variances, layout order
    velocity_var: np.ndarray  # (3,) velocity input noise per sample [m^2/s^2], local N, E, D
    acceleration_var: float  # IMU acceleration noise per sample [m^2/s^4] (the turn-rate row)
    R0: np.ndarray  # (4,) north, east, GNSS up, baro [m^2]
    r_max: np.ndarray  # (4,) ceilings of the adaptive R, may be inf
    process: ProcessNoise
    terminal_modes: tuple[int, ...] = ()
    unused_modes: tuple[int, ...] = ()
    level_vertical_speed_var: float | None = None  # [m^2/s^2] (vertical_speed.py); None: no such evidence
    vertical_speed_max: float = 20.0  # [m/s] climb / descent speeds are uniform within +-this
    # floor of the adaptive R scale of a row that reports its variance: what the sensors' reports
    # mean (an estimate: 1; a bound, as an ADS-B NACp: below 1), so the model's, as r_max is
    reported_scale_min: float = 1.0
    filter_defaults: FilterSettings = FilterSettings()  # the model file's filter section

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.modes)

    @cached_property
    def guard_features_read(self) -> np.ndarray:
        """(u,) int64: the indices into ``FEATURES`` that some guard's ``L`` reads (a nonzero
        column), ascending; the transitions compute only these (``transitions.guard_features``)."""
        read = np.zeros(len(FEATURES), bool)
        for g in (*self.guards, *self.lateral_guards, *self.vertical_guards):
            read[g.columns] = True
        return np.flatnonzero(read)

    @cached_property
    def guard_tables(self) -> tuple[GuardTable, GuardTable, GuardTable]:
        """The mode, lateral and vertical guards as :class:`GuardTable` s."""
        return guard_table(self.guards), guard_table(self.lateral_guards), guard_table(self.vertical_guards)

    @property
    def kinds(self) -> np.ndarray:  # (M,) int64 ModeKind codes (mode_kind.py)
        return np.array([m.kind for m in self.modes], np.int64)

    @property
    def lateral_index(self) -> np.ndarray:  # (M,) index into LATERAL
        return lateral_index(self.kinds)

    @property
    def vertical_index(self) -> np.ndarray:  # (M,) index into VERTICAL
        return vertical_index(self.kinds)


def transition_graph(model: HybridModel) -> np.ndarray:
    """(M, M) bool: which mode changes the model can make (guards that can fire, rates > 0)."""
    M = len(model.modes)
    edge = np.zeros((M, M), bool)
    for g in model.guards:
        edge[g.src, g.dst] |= g.a + g.b > 0
    lat, ver = model.lateral_index, model.vertical_index
    lat_edge = np.eye(len(LATERAL), dtype=bool)
    ver_edge = np.eye(len(VERTICAL), dtype=bool)
    for g in model.lateral_guards:
        lat_edge[g.src, g.dst] |= g.a + g.b > 0
    for g in model.vertical_guards:
        ver_edge[g.src, g.dst] |= g.a + g.b > 0
    if model.lateral_guards or model.vertical_guards:
        edge |= lat_edge[lat[:, None], lat[None, :]] & ver_edge[ver[:, None], ver[None, :]]
    if model.imm_rates is not None:
        edge |= model.imm_rates > 0
    edge[np.diag_indices(M)] = False
    return edge
