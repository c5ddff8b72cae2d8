"""Frames -> time-stamped samples per aircraft (the receiver side of the tracker).

:class:`AdsbReceiver` decodes each frame with rs1090 (``decode.py``) and turns what it says
into the estimator's samples (``estimation/samples.py``), stamped with the frame's reception
time:

* a position (DF17/18, BDS 0,5 airborne or 0,6 surface), resolved per aircraft
  (``positions.py``) -> :class:`FixSample` (lat, lon [deg]; alt NaN, except the GNSS height
  [m] of type codes 20-22; covariance ENU (3, 3) [m^2] from NACp (else none), ``accuracy.py``,
  DIAGONAL_KNOWN) and, for an airborne one with a barometric altitude, an
  :class:`AltitudeSample` (pressure altitude re 1013.25 hPa [m]) at the same stamp;
* an airborne velocity over ground (BDS 0,9 subtypes 1-2) -> :class:`VelocitySample`, local
  NED [m/s] from groundspeed [kt], track [deg] and vertical rate [ft/min]; a surface position
  gives a zero one when its groundspeed is 0, and none while it moves (counted
  ``surface_movement_unused``; the fixes' motion gives the velocity: the movement field is
  coarser than the positions, and slow its angle can be the heading, decisions.md I6);
  airspeed-and-heading velocities (subtypes 3-4) are not a ground velocity and are counted,
  not used;
* the altitude of Mode S replies (DF0/4/16/20) of an aircraft heard in a CRC-checked
  extended squitter (their address is read through the parity, so an unknown one may be
  noise) -> :class:`AltitudeSample`, with ``use_altitude_replies``, while no airborne position
  gave one in the last :data:`REPLY_ALTITUDE_GAP_S` (on the ground: a surface fix needs a
  height to start from; in flight the positions' altitude at 2 Hz suffices, and every sample
  is one more filter step);
* the callsign (BDS 0,8); NACp from the operational status (BDS 6,5) or target state (6,2).

Frames repeated within :data:`DUPLICATE_S` (several receivers, Beast echoes) count once.
:attr:`stats` counts every outcome (``frames``, ``decode_failures``, ``positions``,
``positions_rejected``, ``positions_unresolved``, ...).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ...estimation.samples import AltitudeSample, FixSample, Sample, VelocitySample
from ..tables.columns import FT_M as FT
from ..tables.columns import FT_PER_MIN_MPS as FPM
from ..tables.columns import KT_MPS as KT
from .accuracy import fix_covariance, horizontal_sigma
from .decode import decode
from .frames import Frame
from .positions import PositionResolver, PositionRules

DUPLICATE_S = 0.1
REPLY_ALTITUDE_GAP_S = 5.0  # s
SQUITTERS = ("17", "18")  # extended squitters: CRC-checked address
ALTITUDE_REPLIES = ("0", "4", "16", "20")
GNSS_HEIGHT_TYPECODES = (20, 21, 22)


@dataclass
class Decoded:
    """What one frame said about aircraft ``icao24``: its samples (maybe none), the resolved
    position (lat, lon) [deg] if it was a usable one, and the callsign known so far."""

    icao24: str
    samples: list[Sample] = field(default_factory=list)
    position: tuple[float, float] | None = None
    callsign: str | None = None


@dataclass
class _Aircraft:
    resolver: PositionResolver
    callsign: str | None = None
    nac_p: int | None = None
    baro_stamp: float = -math.inf  # stamp [s] of the last airborne position's altitude
    recent: dict = field(default_factory=dict)  # hex -> stamp, for duplicates


class AdsbReceiver:
    """Frames -> samples per aircraft (module docstring). ``reference``: the receiver's
    (lat, lon) [deg] or None (then the first resolved position once there is one)."""

    def __init__(self, rules: PositionRules, reference: tuple[float, float] | None = None,
                 use_altitude_replies: bool = True) -> None:
        self.rules = rules
        self.reference = reference
        self.use_altitude_replies = use_altitude_replies
        self.aircraft: dict[str, _Aircraft] = {}
        self.stats: Counter = Counter()

    def forget(self, icao24: str) -> None:
        """Drop the state of an aircraft (silent for long: its CPR frames are stale)."""
        self.aircraft.pop(icao24, None)

    def receive(self, frame: Frame) -> Decoded | None:
        """The samples of ``frame`` (None if it says nothing usable about a known aircraft)."""
        self.stats["frames"] += 1
        msg = decode(frame.hex)
        if msg is None:
            self.stats["decode_failures"] += 1
            return None
        icao, df = msg.get("icao24"), str(msg.get("df"))
        if not icao:
            self.stats["no_address"] += 1
            return None
        ac = self.aircraft.get(icao)
        if ac is None:
            if df not in SQUITTERS:
                self.stats["unknown_address"] += 1
                return None
            ac = self.aircraft[icao] = _Aircraft(PositionResolver(self.rules))
        if frame.stamp - ac.recent.get(frame.hex, -math.inf) < DUPLICATE_S:
            self.stats["duplicates"] += 1
            return None
        ac.recent = {h: t for h, t in ac.recent.items() if frame.stamp - t < DUPLICATE_S}
        ac.recent[frame.hex] = frame.stamp
        out = Decoded(icao, callsign=ac.callsign)
        if df in SQUITTERS:
            self._squitter(frame, msg, ac, out)
        elif df in ALTITUDE_REPLIES and self.use_altitude_replies and msg.get("altitude") is not None \
                and frame.stamp - ac.baro_stamp > REPLY_ALTITUDE_GAP_S:
            out.samples.append(AltitudeSample(frame.stamp, float(msg["altitude"]) * FT))
            self.stats["altitudes"] += 1
        return out

    def _squitter(self, frame: Frame, msg: dict, ac: _Aircraft, out: Decoded) -> None:
        bds = msg.get("bds")
        if bds in ("05", "06"):
            self._position(frame, msg, ac, out)
        elif bds == "09":
            v = _ground_velocity(msg)
            if v is None:
                self.stats["velocity_not_ground"] += 1
            else:
                out.samples.append(VelocitySample(frame.stamp, v))
                self.stats["velocities"] += 1
        elif bds == "08" and msg.get("callsign"):
            ac.callsign = out.callsign = str(msg["callsign"]).strip()
        elif bds in ("65", "62") and msg.get("NACp") is not None:
            ac.nac_p = int(msg["NACp"])

    def _position(self, frame: Frame, msg: dict, ac: _Aircraft, out: Decoded) -> None:
        result = ac.resolver.resolve(frame.stamp, frame.hex, msg, self.reference)
        if isinstance(result, str):
            self.stats[f"positions_{'rejected' if result == 'implausible' else result}"] += 1
            return
        self.stats["positions"] += 1
        if self.reference is None:
            self.reference = result
        out.position = result
        surface = msg.get("bds") == "06"
        alt_ft = msg.get("altitude")
        gnss = msg.get("tc") in GNSS_HEIGHT_TYPECODES and alt_ft is not None
        cov, cov_type = fix_covariance(horizontal_sigma(ac.nac_p))
        height = float(alt_ft) * FT if gnss else math.nan
        out.samples.append(FixSample(frame.stamp, result[0], result[1], height, covariance_enu=cov,
                                     covariance_type=cov_type))
        if not surface and not gnss and alt_ft is not None:
            out.samples.append(AltitudeSample(frame.stamp, float(alt_ft) * FT))
            ac.baro_stamp = frame.stamp
        gs = msg.get("groundspeed")
        if surface and gs is not None:
            if float(gs) == 0.0:  # stopped: zero, whatever the angle
                out.samples.append(VelocitySample(frame.stamp, np.zeros(3)))
            elif msg.get("track") is not None:
                self.stats["surface_movement_unused"] += 1


def _ground_velocity(msg: dict) -> np.ndarray | None:
    """Local NED ground velocity [m/s] of an airborne velocity reading, or None."""
    gs, track = msg.get("groundspeed"), msg.get("track")
    if gs is None or (track is None and gs > 0):
        return None
    vr = msg.get("vertical_rate")
    if vr is None:
        return None
    psi = math.radians(track or 0.0)
    speed = float(gs) * KT
    return np.array([speed * math.cos(psi), speed * math.sin(psi), -float(vr) * FPM])
