"""The tiles of the filter kernels: ``TILE`` filters with the filter index innermost.

Each loop ``for t in range(TILE)`` is the same operation on every filter of the tile (one
vector operation); a tile is padded by repeating its last filter (the padded lanes are computed
and discarded).
"""
from __future__ import annotations

from .compilation import jit
from .constants import TILE


@jit
def _lanes(b0, B, lane):
    """Filter index of each lane of the tile at b0 (the last filter repeated); returns the
    number of real lanes."""
    nt = min(TILE, B - b0)
    for t in range(TILE):
        lane[t] = b0 + min(t, nt - 1)
    return nt


@jit
def _load_sigma(x, S, lane, gamma, k_psi, xs, X):
    """xs (n, TILE) means and X (2n+1, n, TILE) sigma points of the tile's filters."""
    n = xs.shape[0]
    for j in range(n):
        for t in range(TILE):
            xs[j, t] = x[lane[t], j]
            X[0, j, t] = xs[j, t]
    for i in range(n):
        for j in range(n):
            for t in range(TILE):
                c = gamma * S[lane[t], j, i]
                X[1 + i, j, t] = xs[j, t] + c
                X[1 + n + i, j, t] = xs[j, t] - c
