"""Parameters of the estimator node and of the offline replay, with validation.

One dataclass, :class:`EstimatorParams`, holds every ROS parameter of the ``estimator`` node;
its defaults equal ``config/estimator.yaml`` (packaged as ``shepf_ros/data/estimator.yaml``).
The node declares one ROS parameter per field (the field's ``description`` metadata becomes the
parameter description); the replay reads the same file with :meth:`EstimatorParams.from_yaml`.
No ROS import here.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path

import yaml

METHODS = ("asr_upf", "sr_ukf", "asr_ukf", "imm_ukf")  # must equal shepf_ros.core.estimators.METHODS
RESAMPLING = ("", "optimal", "systematic", "multinomial", "stratified", "residual")
FRAMES = ("enu", "ned")
ALTITUDE_SOURCES = ("altitude", "pressure", "none")
NODE_NAME = "estimator"
# Parameters that rclpy itself owns; accepted in a parameter file and ignored here.
ROS_OWNED = ("use_sim_time",)


def _p(default, description: str):
    """A dataclass field carrying its ROS parameter description."""
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata={"description": description})
    return field(default=default, metadata={"description": description})


@dataclass
class EstimatorParams:
    """Every parameter of the estimator node (units in each description)."""

    datum: list = _p([], "NED origin [lat_deg, lon_deg, alt_m] (alt MSL, as the altitude inputs); "
                         "empty = the model file's datum, else the first valid fix. Setting it at "
                         "run time re-anchors the frame and restarts the filter.")
    model_file: str = _p("", "Hybrid model YAML (modes, guards, noise); empty = the installed base_turn.yaml")
    method: str = _p("asr_upf", "Estimator: asr_upf | sr_ukf | asr_ukf | imm_ukf")
    particles: int = _p(300, "Budget of mode histories (particles) of asr_upf, >= 2")
    forgetting_factor: float = _p(0.0, "Forgetting factor of the adaptive measurement noise, in (0, 1]; "
                                       "0 = the model file's")
    resampling: str = _p("", "Selection of the particles: optimal | systematic | multinomial | stratified | "
                             "residual; empty = the model file's")
    seed: int = _p(0, "Random seed of the particle filter (same seed + same messages = same output)")
    rate_hz: float = _p(10.0, "Tick rate [Hz] and the stamp-time grid of time-update-only steps")
    latency_s: float = _p(0.5, "A tick at time now processes samples stamped up to now - latency_s [s] "
                               "(GNSS fixes arrive 0.1-0.3 s after their stamp); later arrivals are dropped")
    input_timeout_s: float = _p(30.0, "Velocity older than this [s] is stale: the filter restarts at the "
                                      "next valid fix (until then it predicts with the last velocity and "
                                      "the mode model, through a reception gap); a fix silent this long "
                                      "is reported in diagnostics")
    track_loss_fixes: int = _p(5, "Consecutive fixes refused by the outlier gate after which the track "
                                  "counts as lost and the filter restarts from the next fix; 0 = never")
    max_datum_distance_km: float = _p(500.0, "A model file's datum further than this [km] from the first "
                                             "fix is an error (the model is for another place)")
    future_tolerance_s: float = _p(1.0, "Samples stamped more than this [s] after the clock are rejected")
    max_measurement_rate_hz: float = _p(25.0, "Fixes (or altitudes) closer than 1/rate [s] to the previous "
                                              "one are dropped (bounds the work of a message burst)")
    buffer_limit: int = _p(10000, "Maximum number of buffered samples; more are rejected")
    frame_id: str = _p("map_ned", "frame_id of pose and odometry: the NED frame at the datum")
    child_frame_id: str = _p("base_link", "child_frame_id of odometry: track-aligned frame "
                                          "(x along the track azimuth, z down)")
    velocity_frame: str = _p("enu", "Axes of the velocity TwistStamped: enu (REP 103, MAVROS) | ned")
    imu_frame: str = _p("enu", "Conventions of the Imu message: enu (ENU world, FLU body, REP 103) | "
                               "ned (NED world, FRD body)")
    use_imu: bool = _p(True, "Use the Imu acceleration; false (or no Imu) = differences of velocity")
    altitude_source: str = _p("altitude", "What feeds the height besides the fix: altitude "
                                          "(PointStamped z, MSL) | pressure (FluidPressure, ISA) | none")
    qnh_pa: float = _p(101325.0, "QNH [Pa] for the ISA pressure altitude")
    rejection_probability: float = _p(0.001, "A measurement whose innovation is less likely than this "
                                             "(chi-square of its rows) is not fused; 0 = fuse everything")
    velocity_sigma_mps: float = _p(0.5, "1-sigma [m/s] of the velocity input, reported in the odometry "
                                        "twist covariance")
    qos_depth: int = _p(20, "History depth of the best-effort sensor subscriptions")
    diagnostics_period_s: float = _p(1.0, "Period [s] of /diagnostics (steady clock)")
    reset_keeps_datum: bool = _p(True, "~/reset keeps the datum in use (false: back to the configured "
                                       "datum, or the next fix)")

    # ----------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, values: dict) -> EstimatorParams:
        """Build from a ``{name: value}`` dict; unknown names raise ``ValueError``. Validated."""
        known = {f.name for f in fields(cls)}
        kwargs = {}
        for name, value in values.items():
            if name in ROS_OWNED:
                continue
            if name not in known:
                raise ValueError(f"unknown parameter '{name}'")
            kwargs[name] = value
        params = cls(**kwargs)
        params.validate()
        return params

    @classmethod
    def from_yaml(cls, path: str | Path) -> EstimatorParams:
        """Read a ROS 2 parameter file (``estimator: ros__parameters: {...}``, ``/**`` also
        accepted; node-specific entries override ``/**``). Raises ``ValueError`` on a bad file."""
        try:
            doc = yaml.safe_load(Path(path).read_text())
        except OSError as exc:
            raise ValueError(f"cannot read parameter file {path}: {exc.strerror}") from exc
        except yaml.YAMLError as exc:
            raise ValueError(f"parameter file {path} is not valid YAML: {exc}") from exc
        if not isinstance(doc, dict):
            raise ValueError(f"parameter file {path}: expected a mapping of node names")
        merged: dict = {}
        for key in ("/**", NODE_NAME, "/" + NODE_NAME):
            section = doc.get(key)
            if section is None:
                continue
            if not isinstance(section, dict) or not isinstance(section.get("ros__parameters", {}), dict):
                raise ValueError(f"parameter file {path}: '{key}' needs a 'ros__parameters' mapping")
            merged.update(section.get("ros__parameters") or {})
        if not merged and not any(k in doc for k in ("/**", NODE_NAME, "/" + NODE_NAME)):
            raise ValueError(f"parameter file {path}: no '{NODE_NAME}:' or '/**:' section")
        try:
            return cls.from_dict(merged)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @staticmethod
    def default_yaml_path() -> Path:
        """The packaged default parameter file (identical to ``config/estimator.yaml``)."""
        return Path(str(resources.files("shepf_ros") / "data" / "estimator.yaml"))

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def description(name: str) -> str:
        for f in fields(EstimatorParams):
            if f.name == name:
                return f.metadata["description"]
        raise KeyError(name)

    # ----------------------------------------------------------------------------------------
    def validate(self) -> None:
        """Coerce numeric types and raise ``ValueError`` naming the first bad parameter."""
        self.datum = _datum(self.datum)
        for name in ("model_file", "method", "resampling", "frame_id", "child_frame_id",
                     "velocity_frame", "imu_frame", "altitude_source"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"parameter '{name}' must be a string, got {getattr(self, name)!r}")
        _choice(self, "method", METHODS)
        _choice(self, "resampling", RESAMPLING)
        _choice(self, "velocity_frame", FRAMES)
        _choice(self, "imu_frame", FRAMES)
        _choice(self, "altitude_source", ALTITUDE_SOURCES)
        for name in ("use_imu", "reset_keeps_datum"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"parameter '{name}' must be true or false, got {getattr(self, name)!r}")
        _integer(self, "particles", 2, 100000)
        _integer(self, "seed", 0, 2**63 - 1)
        _integer(self, "buffer_limit", 10, 10**7)
        _integer(self, "qos_depth", 1, 10000)
        _integer(self, "track_loss_fixes", 0, 10**6)
        _real(self, "forgetting_factor", 0.0, 1.0)
        _real(self, "rejection_probability", 0.0, 1.0, open_high=True)
        _real(self, "rate_hz", 0.0, 1000.0, open_low=True)
        _real(self, "latency_s", 0.0, 60.0)
        _real(self, "input_timeout_s", 0.0, 3600.0, open_low=True)
        _real(self, "max_datum_distance_km", 0.0, 20040.0, open_low=True)
        _real(self, "future_tolerance_s", 0.0, 3600.0, open_low=True)
        _real(self, "max_measurement_rate_hz", 0.0, 1e6, open_low=True)
        _real(self, "qnh_pa", 80000.0, 110000.0)
        _real(self, "velocity_sigma_mps", 0.0, 1e6, open_low=True)
        _real(self, "diagnostics_period_s", 0.0, 3600.0, open_low=True)
        for name in ("frame_id", "child_frame_id"):
            if not getattr(self, name).strip():
                raise ValueError(f"parameter '{name}' must not be empty")
        if self.model_file and not Path(self.model_file).is_file():
            raise ValueError(f"parameter 'model_file': no such file {self.model_file!r}")


def _datum(value) -> list:
    if value is None:
        return []
    try:
        values = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ValueError(f"parameter 'datum' must be [lat_deg, lon_deg, alt_m] or empty, got {value!r}") \
            from None
    if not values:
        return []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"parameter 'datum' must be 3 finite numbers [lat_deg, lon_deg, alt_m], "
                         f"got {value!r}")
    if abs(values[0]) > 90.0 or abs(values[1]) > 180.0:
        raise ValueError(f"parameter 'datum' needs |lat| <= 90 and |lon| <= 180 deg, got {value!r}")
    return values


def _choice(params, name: str, choices: tuple) -> None:
    if getattr(params, name) not in choices:
        raise ValueError(f"parameter '{name}' must be one of {', '.join(choices)}; "
                         f"got {getattr(params, name)!r}")


def _integer(params, name: str, low: int, high: int) -> None:
    value = getattr(params, name)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"parameter '{name}' must be an integer, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"parameter '{name}' must be in [{low}, {high}], got {value}")


def _real(params, name: str, low: float, high: float,
          open_low: bool = False, open_high: bool = False) -> None:
    value = getattr(params, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"parameter '{name}' must be a finite number, got {value!r}")
    value = float(value)
    bad_low = value <= low if open_low else value < low
    bad_high = value >= high if open_high else value > high
    if bad_low or bad_high:
        lo, hi = ("(" if open_low else "["), (")" if open_high else "]")
        raise ValueError(f"parameter '{name}' must be in {lo}{low:g}, {high:g}{hi}, got {value:g}")
    setattr(params, name, value)
