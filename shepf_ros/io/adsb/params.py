"""The settings of the ADS-B tracker (the ``adsb_tracker`` node and ``shepf-adsb``).

One :class:`AdsbParams` (the schema of ``estimation/settings.py``: type, unit, range,
description, default) serves the node's ROS parameters, the CLI's options and the parameter
file ``config/adsb_tracker.yaml`` (``adsb_tracker: ros__parameters:``; it holds exactly the
defaults, a test checks). The estimator settings of each aircraft's pipeline are a subset of
``EstimatorParams`` with ADS-B defaults (:meth:`AdsbParams.estimator_params`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...core.methods import METHODS
from ...estimation.params import ROS_OWNED, EstimatorParams, _datum_problem, read_parameter_file
from ...estimation.settings import Settings, setting, settings_of
from .positions import PositionRules

NODE_NAME = "adsb_tracker"
# Settings handed to each aircraft's EstimationPipeline (EstimatorParams fields of the same name).
ESTIMATOR_SETTINGS = ("model_file", "method", "particles", "seed", "rate_hz", "latency_s",
                      "input_timeout_s", "rejection_probability", "track_loss_fixes", "track_loss_s",
                      "frame_id")
NODE_ONLY = ("frame_id", "publish_period_s", "tracks_period_s")  # not options of shepf-adsb


def _receiver_problem(value: list) -> str | None:
    problem = _datum_problem(value)
    return None if problem is None else problem.replace("'datum'", "'receiver'")


@dataclass
class AdsbParams(Settings):
    """Every parameter of the ADS-B tracker."""

    source: str = setting("localhost:30005", "Frames from: beast://HOST:PORT, avr://HOST:PORT, HOST:PORT "
                                             "(port 30002 = AVR text, else Beast binary) or a recording "
                                             "(.jsonl / .jsonl.gz, .avr, .bin / .beast)", non_empty=True)
    rate: float = setting(1.0, "Replay speed of a recording (1 = as recorded, 0 = as fast as possible); "
                               "a receiver is read as it sends", low=0.0, high=1e6)
    receiver: list = setting([], "Receiver position [lat_deg, lon_deg, alt_m]: the CPR reference (surface "
                                 "positions need one) and the origin of the shared NED frame of every "
                                 "track; empty = the first position seen", unit="deg, deg, m",
                             extra=_receiver_problem, read_only=False,  # declared writable: a list
                             # parameter must be (ros/parameters.py); the node refuses a change
                             constraints="empty or 3 numbers, |lat| <= 90, |lon| <= 180")
    silence_s: float = setting(60.0, "An aircraft silent this long is dropped (its track ends)", unit="s",
                               low=0.0, high=86400.0, open_low=True)
    pair_window_s: float = setting(10.0, "Even and odd CPR frames at most this far apart are paired",
                                   unit="s", low=0.0, high=60.0, open_low=True)
    local_window_s: float = setting(30.0, "A position resolves against the aircraft's last one if that is at "
                                          "most this old", unit="s", low=0.0, high=600.0)
    max_speed_mps: float = setting(400.0, "A jump that needs more ground speed than this is an implausible "
                                          "position (rejected, counted)", unit="m/s", low=1.0, high=2000.0)
    position_slack_m: float = setting(500.0, "Distance allowed on top of max_speed_mps x time (CPR "
                                             "quantisation, report errors)", unit="m", low=0.0, high=1e5)
    max_range_km: float = setting(600.0, "An aircraft's first position further than this from the receiver "
                                         "is implausible; 0 = no limit", unit="km", low=0.0, high=20040.0)
    use_altitude_replies: bool = setting(True, "Use the altitude of Mode S replies (DF0/4/16/20) of tracked "
                                               "aircraft while no airborne position gave one for 5 s (on "
                                               "the ground: a surface fix needs a height to start)")
    clock_resync_s: float = setting(10.0, "Re-anchor the receiver's 12 MHz counter to UTC when the two "
                                          "differ by more than this; 0 = only when the counter goes back "
                                          "(a replay faster than real time needs 0)",
                                    unit="s", low=0.0, high=1e6)
    reconnect_max_s: float = setting(10.0, "Longest wait between reconnection attempts", unit="s",
                                     low=0.1, high=3600.0)
    model_file: str = setting("aircraft", "Hybrid model of every aircraft (a packaged model's name or a "
                                          "YAML file)", non_empty=True)
    position_timing: float = setting(0.001, "Floor of the positions' age diffusion, in place of the model's "
                                            "process.timing: a frame is stamped at its reception, so its "
                                            "position is as old as the transponder's latency, new at every "
                                            "frame (the model's value is for a network's resampled state "
                                            "vectors); the filter raises it where the positions show more; "
                                            "0 = no age term", unit="s^2/s", low=0.0, high=10.0)
    method: str = setting("asr_upf", "Estimator of every aircraft", choices=METHODS)
    particles: int = setting(100, "Mode histories (particles) of asr_upf per aircraft", low=2, high=100000)
    seed: int = setting(0, "Random seed of every aircraft's filter", low=0, high=2**63 - 1)
    rate_hz: float = setting(1.0, "Least estimate rate of a track (time-update steps where positions are "
                                  "sparser)", unit="Hz", low=0.0, high=100.0, open_low=True)
    latency_s: float = setting(0.5, "A frame is used if it arrives at most this long after the newest one "
                                    "of its aircraft", unit="s", low=0.0, high=60.0, open_low=True)
    input_timeout_s: float = setting(30.0, "Velocity older than this restarts the aircraft's filter",
                                     unit="s", low=0.0, high=3600.0, open_low=True)
    rejection_probability: float = setting(0.001, "Fix / altitude innovations less likely than this are "
                                                  "not fused; 0 = fuse everything",
                                           low=0.0, high=1.0, open_high=True)
    # 3 (the pipeline's default is 5): positions come at 2 Hz and the decoder has already refused
    # the implausible ones, so refusals in a row are the track's error more often than the
    # positions'; 5 held a take-off roll's track 60 m behind for 2.5 s (decisions.md M15)
    track_loss_fixes: int = setting(3, "Refused fixes in a row that restart an aircraft's filter; 0 = never",
                                    low=0, high=10**6)
    track_loss_s: float = setting(10.0, "Refused fixes spanning this long also restart it; 0 = never",
                                  unit="s", low=0.0, high=3600.0)
    frame_id: str = setting("map_ned", "frame_id of the poses: NED at the receiver (x, y, z = n, e, d)",
                            non_empty=True)
    publish_period_s: float = setting(0.1, "Node: period of reading frames and publishing the new estimates "
                                           "(steady clock)", unit="s", low=0.001, high=10.0)
    tracks_period_s: float = setting(1.0, "Node: period of /adsb/tracks and /diagnostics (steady clock)",
                                     unit="s", low=0.01, high=3600.0)

    # ----------------------------------------------------------------------------------------
    def estimator_params(self, datum) -> EstimatorParams:
        """The ``EstimatorParams`` of one aircraft's pipeline in the NED frame at ``datum``."""
        values = {name: getattr(self, name) for name in ESTIMATOR_SETTINGS}
        return EstimatorParams.from_dict({**values, "datum": [float(v) for v in datum]})

    def position_rules(self) -> PositionRules:
        return PositionRules(pair_window_s=self.pair_window_s, local_window_s=self.local_window_s,
                             max_speed_mps=self.max_speed_mps, slack_m=self.position_slack_m,
                             max_range_m=self.max_range_km * 1e3, receiver_configured=bool(self.receiver))

    @classmethod
    def from_dict(cls, values: dict, ignore: tuple[str, ...] = ROS_OWNED) -> AdsbParams:
        return super().from_dict(values, ignore)

    @classmethod
    def from_yaml(cls, path: str | Path) -> AdsbParams:
        """The ``adsb_tracker:`` section of a ROS 2 parameter file; ``ValueError`` (one line)."""
        values = read_parameter_file(path, NODE_NAME)
        try:
            return cls.from_dict(values)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None


SETTINGS = settings_of(AdsbParams)
