"""Ground velocity derived from the fixes, for the stretches where no velocity sample comes.

A recording without a velocity topic (a ground robot's bag), or with one that starts late (an
ADS-B aircraft taxiing before it broadcasts its velocity), or one that is wrong (an ADS-B track
stored as a wrapped 8-bit angle; :class:`VelocityCheck`), would otherwise give no estimate:
the process model needs a velocity input. :class:`FixVelocity` fits, at each fix, the
least-squares slope of north and east [m] (tangent plane at that fix) over the fixes of the
last ``window_s`` seconds, stamped at the fix: causal, with a lag of about half the window.
Where fewer than ``min_fixes`` fixes fall in that window (1 Hz ADS-B with gaps), the window
stretches back to the last ``min_fixes`` fixes, up to ``max_window_s``; where only two fall in
``max_window_s`` (fixes 5-10 s apart: a forward-filled ADS-B position that moves every ~10 s),
those two are enough when they span half of it (the slope of two fixes 5 s or more apart,
rather than no velocity at all: a take-off's velocity was otherwise held for 30 s, 500 m off).
The vertical slope comes from the same fixes when they all have an altitude, else from the
altitude samples of the window (:meth:`add_height`: a constant offset such as a barometric
bias cancels in a slope), else it is zero. The fixes used must span 40 % of ``window_s``. Units: stamps [s],
altitudes [m], velocities [m/s] in the local NED axes at the newest fix.

A least-squares slope is the velocity at the fixes' mean stamp (exactly so under a constant
acceleration), not at the newest fix: the sample says so in its ``lag_s`` (the newest stamp less
the mean, ~half the window), and the pipeline widens the position's process noise as for a
velocity held that long (``buffer.StepInputs.noise_age``: a taxiing aircraft that turns or
starts its take-off roll between fixes is no longer held to a velocity a second old).
"""
from __future__ import annotations

import math

import numpy as np

from ..core import geodesy
from .samples import FixSample, VelocitySample

MIN_SPAN = 0.4  # the fixes (or heights) used must span this share of the window
TWO_FIX_SPAN = 0.5  # two fixes are enough when they span this share of max_window_s (sparse fixes)
# The velocity input against the velocity derived from the fixes: they disagree when their
# horizontal difference exceeds AGREE_M_S + AGREE_SHARE x the derived speed (wide: the derived
# velocity lags by half its window, 15 deg in a rate-one turn over 10 s)
AGREE_M_S, AGREE_SHARE = 10.0, 0.5
# One sample this far off the derived velocity (and off the last sample used, which agrees with
# the derived one) is refused even while the input is trusted: at equal speeds a direction more
# than 60 deg off (no turn within the derivation's window lags it that much); an interpolated
# row across a wrapped track byte is 100 deg off (decisions M16)
REFUSE_M_S, REFUSE_SHARE = AGREE_M_S, 2 * AGREE_SHARE
CHECK_DT_S = 1.0  # a velocity sample is compared when stamped this close to the fix [s]
CHECK_RUN, CHECK_S = 3, 15.0  # comparisons in a row, and their span [s], that lose (or regain) the trust
CHECK_WINDOW_S = 25.0  # the check's derivation stretches this far back [s] (three 10 s fixes)


class FixVelocity:
    """Least-squares velocity (local NED, m/s) from the recent fixes and heights."""

    def __init__(self, window_s: float = 2.0, min_fixes: int = 3, max_window_s: float = 10.0):
        self.window_s = float(window_s)
        self.min_fixes = int(min_fixes)
        self.max_window_s = max(float(max_window_s), self.window_s)
        self._fixes: list[FixSample] = []
        self._heights: list[tuple[float, float]] = []  # (stamp [s], altitude [m]) of altitude samples

    def restart(self) -> None:
        """Forget the fixes (a lost track: the next ones start a new one); the heights stay."""
        self._fixes = []

    def add_height(self, stamp: float, alt_m: float) -> None:
        """An altitude sample (any datum: only its slope is used)."""
        if math.isfinite(alt_m):
            self._heights = [h for h in self._heights if stamp - self.max_window_s <= h[0] < stamp]
            self._heights.append((stamp, alt_m))

    def update(self, fix: FixSample) -> VelocitySample | None:
        """The velocity at this fix's stamp, or None before enough fixes."""
        if fix.status < 0 or not (math.isfinite(fix.lat_deg) and math.isfinite(fix.lon_deg)):
            return None
        self._fixes = [f for f in self._fixes if fix.stamp - self.max_window_s <= f.stamp < fix.stamp]
        self._fixes.append(fix)
        recent = [f for f in self._fixes if fix.stamp - self.window_s <= f.stamp]
        used = recent if len(recent) >= self.min_fixes else self._fixes[-self.min_fixes:]
        span = fix.stamp - used[0].stamp
        enough = len(used) >= self.min_fixes or (len(used) == 2 and span >= TWO_FIX_SPAN * self.max_window_s)
        if not enough or span < MIN_SPAN * self.window_s:
            return None
        geo = np.array([(f.lat_deg, f.lon_deg, f.alt_m) for f in used])  # (F, 3)
        with_height = bool(np.isfinite(geo[:, 2]).all())
        # without a fix altitude the fixes sit at the newest altitude sample's height (else at 0 m:
        # distances then shrink by h / R, 1e-4 at 640 m)
        h = geo[:, 2] if with_height else np.full(len(geo), self._heights[-1][1] if self._heights else 0.0)
        ref = geodesy.Datum(fix.lat_deg, fix.lon_deg, float(h[-1]))
        n, e, d = geodesy.geodetic_to_ned(geo[:, 0], geo[:, 1], h, ref)
        t = np.array([f.stamp for f in used])  # (F,)
        down = _slope(t, d) if with_height else self._down_slope(fix.stamp, max(span, self.window_s))
        v = np.array([_slope(t, n), _slope(t, e), down])
        return VelocitySample(fix.stamp, v, lag_s=fix.stamp - float(t.mean()))

    def _down_slope(self, stamp: float, window_s: float) -> float:
        """Down velocity [m/s] from the altitude samples of the window [s] ending at ``stamp``."""
        hs = [h for h in self._heights if stamp - window_s <= h[0] <= stamp]
        if len(hs) < 2 or hs[-1][0] - hs[0][0] < MIN_SPAN * self.window_s:
            return 0.0
        t, alt = np.array(hs).T
        return -_slope(t, alt)


def _gap(a, b) -> float:
    """Horizontal distance [m/s] between two velocities (their first two components)."""
    return float(np.hypot(a[0] - b[0], a[1] - b[1]))


def _slope(t: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y (F,) against t (F,)."""
    tc = t - t.mean()
    return float(tc @ (y - y.mean()) / (tc @ tc))


class VelocityCheck:
    """Whether to trust the velocity input, from its agreement with the velocity derived from
    the fixes (:attr:`derived`, set by the caller at each fix).

    A velocity sample stamped within ``CHECK_DT_S`` of the derived one is compared with it: trust
    is lost when they have disagreed at every comparison for ``CHECK_S`` (at least ``CHECK_RUN``
    comparisons), and regained the same way. A jump in the fixes spoils the derived velocity for
    one window only (``FixVelocity.window_s`` at 1 Hz; fixes 10 s apart stretch it to three fixes,
    up to ``max_window_s``, and a jump then spoils two comparisons, fewer than ``CHECK_RUN``).
    A trusted input's sample that is grossly off (``REFUSE_SHARE``) both the derived velocity and
    the last sample let through, while those two agree, is :attr:`refused` alone: one such
    sample held over the steps to the next one carries the track hundreds of metres off.
    """

    def __init__(self) -> None:
        self.derived: VelocitySample | None = None  # the velocity derived at the newest fix
        # its own derivation: not restarted with a lost track (the input's velocity is what loses
        # a track when it is wrong, and must then be judged), stretched to three 10 s fixes
        self._from_fixes = FixVelocity(max_window_s=CHECK_WINDOW_S)
        self.trusted = True
        self.refused = False  # the last sample compared was too far off to use (REFUSE_SHARE)
        self._used: np.ndarray | None = None  # (2,) [m/s] north, east of the last sample let through
        self._votes = 0  # comparisons in a row against the current trust
        self._since = 0.0  # stamp [s] of the first of them

    def add_height(self, stamp: float, alt_m: float) -> None:
        """An altitude sample, for the derivation's vertical (:meth:`FixVelocity.add_height`)."""
        self._from_fixes.add_height(stamp, alt_m)

    def add_fix(self, fix: FixSample) -> None:
        """A fix: the velocity derived from the fixes up to it becomes :attr:`derived`."""
        derived = self._from_fixes.update(fix)
        if derived is not None:
            self.derived = derived

    def trusts(self, v: VelocitySample) -> bool:
        """Compare ``v`` (when a derived velocity is close in time) and return the trust;
        :attr:`refused` says whether ``v`` alone is refused (the trust kept)."""
        trusted = self._judge(v)
        if trusted and not self.refused:
            self._used = np.asarray(v.v_ned[:2], dtype=float)
        return trusted

    def _judge(self, v: VelocitySample) -> bool:
        d = self.derived
        self.refused = False
        if d is None or abs(v.stamp - d.stamp) > CHECK_DT_S:
            return self.trusted
        speed = float(np.hypot(*d.v_ned[:2]))
        disagrees = _gap(v.v_ned, d.v_ned) > AGREE_M_S + AGREE_SHARE * speed

        def far(a, b) -> bool:
            return _gap(a, b) > REFUSE_M_S + REFUSE_SHARE * speed

        # the odd one out: far from the fixes' motion and from the last sample used, while
        # those two agree (where the fixes jumped, the derived velocity is the odd one)
        used = self._used
        self.refused = (self.trusted and used is not None and far(v.v_ned, d.v_ned)
                        and far(v.v_ned, used) and not far(d.v_ned, used))
        if disagrees != self.trusted:  # agrees with the current trust
            self._votes = 0
            return self.trusted
        if self._votes == 0:
            self._since = v.stamp
        self._votes += 1
        if self._votes >= CHECK_RUN and v.stamp - self._since >= CHECK_S:
            self.trusted, self._votes = not self.trusted, 0
        return self.trusted
