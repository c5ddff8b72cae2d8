"""The held-out-fix protocol over one flight's samples: hold out, replay, predict, compare.

:func:`run_holdout` takes the samples of one recording (any source: a bag, a table, a log),
removes what the protocol holds out (:mod:`.holdout`), runs them through the estimation
pipeline (the replay's code path, with the smoother when asked), and returns the horizontal
distances [m] of the filter's, the smoother's and the straight line's predictions to the
held-out fixes. Every position is compared as latitude / longitude: estimates and fixes are put
at the datum's height in the pipeline's ``map_ned`` frame (``horizontal_ne``), so that an
estimate at its own height is not compared with the n, e of a fix computed at another.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from shepf_ros.estimation.samples import FixSample
from shepf_ros.evaluation.holdout import (
    distance_stats,
    every_nth,
    excursions,
    interpolate_track,
    line_span,
    periodic_gaps,
    straight_line,
)

PROTOCOLS = ("every5", "gaps")


@dataclass
class HoldoutResult:
    """Per-fix predictions (Q, 2) n, e [m] of the held-out fixes ``fixes_ne`` at stamps ``t`` (Q,)."""

    protocol: str
    t: np.ndarray
    fixes_ne: np.ndarray
    predictions: dict[str, np.ndarray]  # "filter", "smoother", "line" -> (Q, 2)
    far_estimates: int  # estimates far from the line between the fixes around them (holdout.excursions)
    estimates: int
    restarts: dict = field(default_factory=dict)
    wall_s: float = math.nan
    datum: object = None  # the replay's datum (core.geodesy.Datum): the frame of every position
    line_span: np.ndarray | None = None  # (Q,) [m] between the kept fixes the line runs between
    untracked: int = 0  # held-out fixes where the track has no estimate (holdout.interpolate_track): left out

    def stats(self) -> dict[str, dict[str, float]]:
        return {k: distance_stats(p, self.fixes_ne) for k, p in self.predictions.items()}


def measured_fixes(samples: list) -> np.ndarray:
    """Indices of the fixes of ``samples`` (in stamp order) that are measurements: a finite
    position that differs from the previous fix's. A receiver that forward-fills repeats a
    stale position; such a repeat measures nothing, so it is neither held out nor a neighbour
    of the straight line (it stays in the replay: the product gets what a user gives it)."""
    out, last = [], None
    for i, s in enumerate(samples):
        if isinstance(s, FixSample) and math.isfinite(s.lat_deg) and math.isfinite(s.lon_deg):
            if (s.lat_deg, s.lon_deg) != last:
                out.append(i)
            last = (s.lat_deg, s.lon_deg)
    return np.array(out, dtype=int)


def held_out_mask(samples: list, protocol: str, fix_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S,) bool over ``samples`` (stamp order): removed from the replay; (S,) bool: the held-out
    fixes among ``fix_idx`` (:func:`measured_fixes` of ``samples``).

    A removed fix's repeats (the fixes after it with its position, a forward-filled receiver's)
    are removed with it: they are the same measurement, and the replay would otherwise take
    the first of them for a new one, seconds stale (the product refuses a repeat only of a fix
    it was given)."""
    t_fix = np.array([samples[i].stamp for i in fix_idx])
    removed = np.zeros(len(samples), dtype=bool)
    held = np.zeros(len(samples), dtype=bool)
    if protocol == "every5":
        held[fix_idx[every_nth(t_fix, 5)]] = True
        removed |= held
    elif protocol == "gaps":
        stamps = np.array([s.stamp for s in samples])
        removed = periodic_gaps(stamps, float(t_fix.min()) if t_fix.size else 0.0)
        held[fix_idx] = removed[fix_idx]
    else:
        raise ValueError(f"protocol {protocol!r}: one of {', '.join(PROTOCOLS)}")
    return _with_repeats(samples, removed), held


def _with_repeats(samples: list, removed: np.ndarray) -> np.ndarray:
    """``removed`` (S,) with the repeats of every removed fix removed too (held_out_mask)."""
    out = removed.copy()
    last, last_removed = None, False
    for i, s in enumerate(samples):
        if not isinstance(s, FixSample):
            continue
        position = (s.lat_deg, s.lon_deg)
        if position == last and last_removed:
            out[i] = True
        else:
            last, last_removed = position, bool(out[i])
    return out


def run_holdout(samples: list, params, model, protocol: str = "every5", smooth: bool = True
                ) -> HoldoutResult:
    """Replay ``samples`` (one flight, any order) without what ``protocol`` holds out and predict
    the held-out fixes; ``params``: :class:`EstimatorParams`, ``model``: a ``HybridModel``. A
    fix measured the position ``params.fix_delay_s`` before its stamp, so the track predicts it
    from there (the straight line between fixes is the same either way). Held-out fixes where the
    filter's track has no estimate (before its first, after its last, in a hole longer than
    ``params.input_timeout_s``, where it restarted, or where the replay left out the estimates of
    a refuted start) are left out for every predictor and counted (``untracked``)."""
    from shepf_ros.io.replay.outputs import estimate_horizontal_ne, horizontal_ne
    from shepf_ros.io.replay.run import FilterPass

    samples = sorted(samples, key=lambda s: s.stamp)
    fix_idx = measured_fixes(samples)
    removed, held = held_out_mask(samples, protocol, fix_idx)
    kept = [s for s, r in zip(samples, removed, strict=True) if not r]
    replay = FilterPass(params, model, smooth)  # the replay's pipeline and smoother
    wall0 = time.perf_counter()
    track = [(est.t, *est.x[:3]) for est in replay.estimates(kept)]
    track_t, track_ned = np.array([r[0] for r in track]), np.array([r[1:] for r in track]).reshape(-1, 3)
    datum = replay.pipeline.datum
    if datum is None or not track_t.size:
        raise ValueError("nothing was estimated")

    def horizontal(ned: np.ndarray) -> np.ndarray:  # (Q, 3) n, e, d -> (Q, 2) n, e at the datum's height
        return np.column_stack(estimate_horizontal_ne(*ned.T, datum, model.projection))

    fixes = [samples[i] for i in fix_idx]
    t_fix = np.array([f.stamp for f in fixes])
    ne = np.column_stack(horizontal_ne([f.lat_deg for f in fixes], [f.lon_deg for f in fixes],
                                       datum, model.projection))
    is_held = held[fix_idx]
    q = t_fix[is_held]
    q_track = q - params.fix_delay_s  # the time of the position a fix measured: the track's time
    hole = params.input_timeout_s  # estimates further apart: the filter restarted between them
    withheld = np.sort(replay.withheld_t)  # estimates of refuted starts: no track there either
    predictions = {"filter": horizontal(interpolate_track(track_t, track_ned, q_track, hole, withheld))}
    smoothed = replay.smoothed()
    if smoothed is not None:
        predictions["smoother"] = horizontal(interpolate_track(smoothed.t, smoothed.x[:, :3], q_track, hole,
                                                               withheld))
    predictions["line"] = straight_line(t_fix[~is_held], ne[~is_held], q)
    wall = time.perf_counter() - wall0
    far = excursions(track_t, horizontal(track_ned), t_fix - params.fix_delay_s, ne)
    tracked = np.isfinite(predictions["filter"]).all(axis=1)  # (Q,) every predictor on these only
    return HoldoutResult(protocol, q[tracked], ne[is_held][tracked],
                         {k: p[tracked] for k, p in predictions.items()}, far, int(track_t.size),
                         dict(replay.pipeline.restarts), wall, datum,
                         line_span(t_fix[~is_held], ne[~is_held], q)[tracked], int((~tracked).sum()))
