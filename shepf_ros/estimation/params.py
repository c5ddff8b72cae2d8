"""The parameters of the estimator node and of the offline replay, and of the MAVLink bridge.

Each parameter is a field of a settings dataclass, declared once with
:func:`~shepf_ros.estimation.settings.setting` (type, unit, range or choices, description,
default; the schema is ``estimation/settings.py``). The packaged parameter file
``shepf_ros/data/estimator.yaml`` (``config/estimator.yaml``) holds exactly the defaults (a test
checks).

:class:`EstimatorParams` holds every ROS parameter of the ``estimator`` node; the replay reads
the same file with :meth:`EstimatorParams.from_yaml`. :class:`BridgeParams` holds the
``mavlink_bridge`` node's; the ``.tlog`` replay maps MAVLink with them (a parameter file's
``mavlink_bridge`` section, :meth:`BridgeParams.from_yaml`). :func:`read_parameter_file` reads
a node's section of a ROS 2 parameter file. No ROS import here.
"""
from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import yaml

from ..core.filter_config import RESAMPLING as MODEL_RESAMPLING
from ..core.methods import METHODS
from .settings import Settings, setting, settings_of

RESAMPLING = ("", *MODEL_RESAMPLING)  # "" = the model file's
FRAMES = ("enu", "ned")
ALTITUDE_SOURCES = ("altitude", "pressure", "none")
NODE_NAME = "estimator"
# Parameters that rclpy itself owns; accepted in a parameter file and ignored here.
ROS_OWNED = ("use_sim_time",)


# --------------------------------------------------------------------------------------------
def _datum_problem(value: list) -> str | None:
    if len(value) not in (0, 3):
        return f"parameter 'datum' must be 3 finite numbers [lat_deg, lon_deg, alt_m] or empty, got {value!r}"
    if value and (abs(value[0]) > 90.0 or abs(value[1]) > 180.0):
        return f"parameter 'datum' needs |lat| <= 90 and |lon| <= 180 deg, got {value!r}"
    return None


def _model_file_problem(value: str) -> str | None:
    from ..core.model_file import data_path

    packaged = "/" not in value and data_path(f"{value}.yaml").is_file()
    if value and not (packaged or Path(value).is_file()):
        return f"parameter 'model_file': no such file or packaged model {value!r}"
    return None


@dataclass
class EstimatorParams(Settings):
    """Every parameter of the estimator node."""

    datum: list = setting([], "NED origin [lat_deg, lon_deg, alt_m] (alt MSL, as the altitude inputs); empty "
                              "= the model file's datum, else the first valid fix. Setting it at run time "
                              "re-anchors the frame and restarts the filter.",
                          unit="deg, deg, m", read_only=False, extra=_datum_problem,
                          constraints="empty or 3 numbers, |lat| <= 90, |lon| <= 180")
    model_file: str = setting("", "Hybrid model YAML (modes, guards, noise), or a packaged model's name "
                                  "(aircraft, base_turn, base_turn_paper, ground_vehicle); empty = "
                                  "aircraft, the general flight model", extra=_model_file_problem,
                              constraints="empty, a packaged model's name or an existing file")
    method: str = setting("asr_upf", "Estimator: hybrid ASR-UPF, hybrid SR-UKF, adaptive SR-UKF or IMM-UKF "
                                     "(the baseline)", choices=METHODS)
    particles: int = setting(300, "Budget of mode histories (particles) of asr_upf", low=2, high=100000)
    forgetting_factor: float = setting(0.0, "Forgetting factor of the adaptive measurement noise; 0 = the "
                                            "model file's", low=0.0, high=1.0)
    resampling: str = setting("", "Selection of the particles; empty = the model file's", choices=RESAMPLING)
    seed: int = setting(0, "Random seed of the particle filter (same seed + same messages = same output)",
                        low=0, high=2**63 - 1)
    rate_hz: float = setting(10.0, "Tick rate, and the least estimate rate: the stamp-time grid of "
                                   "time-update-only steps where measurements are sparser",
                             unit="Hz", low=0.0, high=1000.0, open_low=True)
    latency_s: float = setting(0.5, "A sample may arrive this long after its stamp (GNSS fixes arrive "
                                    "0.1-0.3 s late) and still be used; later ones are dropped. With "
                                    "use_sim_time the wait is this long in both the stamp clock and the "
                                    "wall clock, so it holds at fast playback", unit="s", low=0.0, high=60.0)
    fix_delay_s: float = setting(0.0, "A fix measures the position this long before its stamp (a driver "
                                      "that stamps at reception: the receiver's latency; PX4's "
                                      "EKF2_GPS_DELAY, 0.11 s by default); the fix is used at stamp - "
                                      "delay. 0 = the stamp is the time of the position (REP: "
                                      "NavSatFix header.stamp)", unit="s", low=0.0, high=5.0)
    velocity_delay_s: float = setting(0.0, "The same for the velocity: a receiver's velocity (MAVROS "
                                           "gps_vel, PX4's GNSS velocity) is as late as its fix; an EKF's "
                                           "is not. "
                                           "Used at stamp - delay; 0 = the stamp is its time",
                                      unit="s", low=0.0, high=5.0)
    input_timeout_s: float = setting(30.0, "Velocity older than this is stale: the filter restarts at the "
                                           "next valid fix (until then it predicts with the last velocity "
                                           "and the mode model, through a reception gap); a fix silent "
                                           "this long is reported in diagnostics",
                                     unit="s", low=0.0, high=3600.0, open_low=True)
    track_loss_fixes: int = setting(5, "Consecutive fixes (or baro altitudes) refused by the outlier gate "
                                       "after which the track (or its height) counts as lost and the filter "
                                       "restarts from the next fix; 0 = never",
                                    low=0, high=10**6)
    track_loss_s: float = setting(4.0, "Refused fixes (or baro altitudes) in a row over this long also mean "
                                       "a lost track (sparse fixes: two ADS-B fixes 5 s apart); 0 never",
                                  unit="s", low=0.0, high=3600.0)
    max_datum_distance_km: float = setting(500.0, "A model file's datum further than this from the first "
                                                  "fix is an error (the model is for another place); the "
                                                  "replay warns there too (decisions.md E11)",
                                           unit="km", low=0.0, high=20040.0, open_low=True)
    future_tolerance_s: float = setting(1.0, "Samples stamped more than this after the clock are rejected",
                                        unit="s", low=0.0, high=3600.0, open_low=True)
    max_measurement_rate_hz: float = setting(25.0, "Fixes (or altitudes) closer than 1/rate to the previous "
                                                   "one are dropped (bounds the work of a message burst)",
                                             unit="Hz", low=0.0, high=1e6, open_low=True)
    buffer_limit: int = setting(10000, "Maximum number of buffered samples; more are rejected",
                                low=10, high=10**7)
    frame_id: str = setting("map_ned", "frame_id of pose and odometry: the NED frame at the datum",
                            non_empty=True)
    child_frame_id: str = setting("base_link", "child_frame_id of odometry: track-aligned frame (x along "
                                               "the track azimuth, z down)", non_empty=True)
    velocity_frame: str = setting("enu", "Axes of the velocity TwistStamped: enu (REP 103, MAVROS) or ned",
                                  choices=FRAMES)
    imu_frame: str = setting("enu", "Conventions of the Imu message: enu (ENU world, FLU body, REP 103) or "
                                    "ned (NED world, FRD body)", choices=FRAMES)
    use_imu: bool = setting(True, "Use the Imu acceleration; false (or no Imu) = differences of velocity")
    altitude_source: str = setting("altitude", "What feeds the height besides the fix: altitude "
                                               "(PointStamped z, MSL), pressure (FluidPressure, ISA) or none",
                                   choices=ALTITUDE_SOURCES)
    qnh_pa: float = setting(101325.0, "QNH for the ISA pressure altitude", unit="Pa",
                            low=80000.0, high=110000.0)
    rejection_probability: float = setting(0.001, "A measurement whose innovation is less likely than "
                                                  "this (chi-square of its rows) is not fused; 0 = fuse "
                                                  "everything",
                                           low=0.0, high=1.0, open_high=True)
    velocity_sigma_mps: float = setting(0.5, "1-sigma of the velocity input, reported in the odometry twist "
                                             "covariance", unit="m/s", low=0.0, high=1e6, open_low=True)
    qos_depth: int = setting(20, "History depth of the best-effort sensor subscriptions", low=1, high=10000)
    diagnostics_period_s: float = setting(1.0, "Period of /diagnostics (steady clock)", unit="s",
                                          low=0.0, high=3600.0, open_low=True)
    reset_keeps_datum: bool = setting(True, "~/reset keeps the datum in use (false: back to the configured "
                                            "datum, or the next fix)")
    smoothing_lag_s: float = setting(0.0, "Fixed-lag smoothing: also publish smoothed_pose and "
                                          "smoothed_mode_probabilities, each estimate smoothed with the "
                                          "data of this long after it (a sliding-window smoother); "
                                          "0 = off", unit="s", low=0.0, high=600.0)

    # ----------------------------------------------------------------------------------------
    def validate(self) -> None:
        """Each setting's own check, then those between two: a fix (a velocity sample) is held
        at its stamp minus ``fix_delay_s`` (``velocity_delay_s``) and the processing horizon is
        ``latency_s`` behind the newest stamp, so a delay of ``latency_s`` or more would make
        every such sample late."""
        super().validate()
        for name in ("fix_delay_s", "velocity_delay_s"):
            delay = getattr(self, name)
            if delay > 0.0 and delay >= self.latency_s:
                raise ValueError(f"{name} {delay:g} s must be less than latency_s {self.latency_s:g} s "
                                 f"(a sample is used at stamp - {name}, which must not be behind the "
                                 f"processing horizon)")

    def delay_of(self, kind: str) -> float:
        """[s] how long before its stamp a sample of ``kind`` was measured (0: at its stamp)."""
        return {"fix": self.fix_delay_s, "velocity": self.velocity_delay_s}.get(kind, 0.0)

    @classmethod
    def from_dict(cls, values: dict, ignore: tuple[str, ...] = ROS_OWNED) -> EstimatorParams:
        return super().from_dict(values, ignore)

    @classmethod
    def from_yaml(cls, path: str | Path) -> EstimatorParams:
        """Read a ROS 2 parameter file (``estimator: ros__parameters: {...}``, ``/**`` also
        accepted; node-specific entries override ``/**``). Raises ``ValueError`` on a bad file."""
        values = read_parameter_file(path, NODE_NAME)
        try:
            return cls.from_dict(values)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @staticmethod
    def default_yaml_path() -> Path:
        """The packaged default parameter file (identical to ``config/estimator.yaml``)."""
        return Path(str(resources.files("shepf_ros") / "data" / "estimator.yaml"))


SETTINGS = settings_of(EstimatorParams)


def read_parameter_file(path: str | Path, node: str, shared: Collection[str] | None = None,
                        required: bool = True) -> dict:
    """The ``{name: value}`` of ``node`` in a ROS 2 parameter file (``/**`` entries, overridden
    by ``node:`` / ``/node:`` ones). Raises ``ValueError`` with one line. ``shared``: take only
    these names from ``/**`` (it is every node's: other nodes' entries there are not errors);
    ``required`` false: a file with neither section gives ``{}``."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"cannot read parameter file {path}: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ValueError(f"parameter file {path} is not valid YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise ValueError(f"parameter file {path}: expected a mapping of node names")
    merged: dict = {}
    for key in ("/**", node, "/" + node):
        section = doc.get(key)
        if section is None:
            continue
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters", {}), dict):
            raise ValueError(f"parameter file {path}: '{key}' needs a 'ros__parameters' mapping")
        entries = section.get("ros__parameters") or {}
        merged.update({k: v for k, v in entries.items() if shared is None or key != "/**" or k in shared})
    if required and not merged and not any(k in doc for k in ("/**", node, "/" + node)):
        raise ValueError(f"parameter file {path}: no '{node}:' or '/**:' section")
    return merged


# --------------------------------------------------------------------------------------------
# The MAVLink bridge (``mavlink_bridge`` node) and the ``.tlog`` replay share these settings; the
# mapping they configure is :class:`shepf_ros.io.mavlink.mapper.MavlinkMapper`.
BRIDGE_NODE_NAME = "mavlink_bridge"
FIX_ALTITUDES = ("msl", "ellipsoid")
VELOCITY_SOURCES = ("gps", "ekf")
ALTITUDE_MESSAGES = ("auto", "altitude", "global_position", "vfr_hud_msl", "none")


@dataclass
class BridgeParams(Settings):
    """Every parameter of the MAVLink bridge; the ``.tlog`` replay uses the mapping ones."""

    url: str = setting("udpin:0.0.0.0:14550", "pymavlink connection string: udpin:/udpout:/tcp:, serial "
                                              "device, .tlog", non_empty=True)
    baud: int = setting(57600, "Serial baud rate (serial devices only)", unit="baud", low=1, high=10**7)
    system_id: int = setting(0, "MAVLink system id of the vehicle; 0 = the first vehicle heard",
                             low=0, high=255)
    uere_m: float = setting(1.0, "User range error: sigma = HDOP/VDOP x uere_m when h_acc/v_acc are absent",
                            unit="m", low=0.0, high=1000.0, open_low=True)
    fix_altitude: str = setting("msl", "Fix altitude: msl (GPS_RAW_INT.alt) or ellipsoid (alt_ellipsoid)",
                                choices=FIX_ALTITUDES)
    velocity_source: str = setting("gps", "Velocity: gps (GPS_RAW_INT vel/cog, the receiver's own, "
                                          "independent of the autopilot; vertical from the slope of the "
                                          "GPS altitude over gps_climb_window_s) or ekf "
                                          "(GLOBAL_POSITION_INT vx/vy/vz, the autopilot's estimate)",
                                   choices=VELOCITY_SOURCES)
    gps_climb_window_s: float = setting(2.0, "velocity_source gps: the vertical speed is the least-squares "
                                             "slope of the GPS altitudes of this window (>= 3 fixes over "
                                             "40 % of it); no velocity until then",
                                        unit="s", low=0.0, high=60.0, open_low=True)
    altitude_message: str = setting("auto", "Altitude topic (MSL) from: auto (ALTITUDE.altitude_amsl once "
                                            "the link sends it, else GLOBAL_POSITION_INT.alt), altitude, "
                                            "global_position (both the autopilot's fused altitude, not an "
                                            "independent baro), vfr_hud_msl (VFR_HUD.alt, only where it is "
                                            "known to be MSL; refused when it matches the home-relative "
                                            "altitude) or none", choices=ALTITUDE_MESSAGES)
    altitude_sigma_m: float = setting(0.0, "1-sigma reported with the altitude (0 = unknown); informational",
                                      unit="m", low=0.0, high=1000.0)
    heartbeat_timeout_s: float = setting(3.0, "The link is lost when no vehicle HEARTBEAT arrives for this "
                                              "long",
                                         unit="s", low=0.0, high=3600.0, open_low=True)
    reboot_threshold_s: float = setting(1.0, "Autopilot time going back by more than this is a reboot: "
                                             "re-sync",
                                        unit="s", low=0.0, high=3600.0, open_low=True)
    max_skew_s: float = setting(10.0, "Re-sync the time offset when mapped and host time differ by more",
                                unit="s", low=0.0, high=1e6, open_low=True)
    poll_period_s: float = setting(0.005, "Period of reading the MAVLink connection", unit="s",
                                   low=0.0, high=1.0, open_low=True)
    send_heartbeat: bool = setting(True, "Send a 1 Hz ground-station HEARTBEAT (lets udpout / serial links "
                                         "know us)")
    diagnostics_period_s: float = setting(1.0, "Period of /diagnostics (steady clock)", unit="s",
                                          low=0.0, high=3600.0, open_low=True)
    fix_frame_id: str = setting("gps", "frame_id of fix", non_empty=True)
    imu_frame_id: str = setting("base_link", "frame_id of imu (the FLU body)", non_empty=True)
    velocity_frame_id: str = setting("map", "frame_id of velocity (ENU axes)", non_empty=True)
    altitude_frame_id: str = setting("baro", "frame_id of altitude and pressure", non_empty=True)
    qos_depth: int = setting(20, "History depth of the best-effort publishers", low=1, high=10000)

    @classmethod
    def from_yaml(cls, path: str | Path) -> BridgeParams:
        """The bridge's settings in a ROS 2 parameter file: its ``mavlink_bridge:`` (or
        ``/mavlink_bridge:``) section, over the ``/**`` entries that are bridge settings (``/**``
        is every node's, so the estimator's entries there are not errors); the defaults when the
        file has neither. Raises ``ValueError`` (one line) on a bad file or value."""
        values = read_parameter_file(path, BRIDGE_NODE_NAME, shared=settings_of(cls), required=False)
        try:
            return cls.from_dict(values, ignore=ROS_OWNED)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None


BRIDGE_SETTINGS = settings_of(BridgeParams)
