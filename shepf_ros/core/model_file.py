"""Hybrid model files (YAML): modes, transitions, projection, noise and filter settings.

A new procedure is a new file, not new code. Format (see ``data/base_turn.yaml``)::

    name: base_turn
    datum: {lat_deg: 29.3, lon_deg: 90.9, h_m: 3567.5}   # optional
    projection: tangent_plane            # or great_circle
    dt_nominal: 0.1                       # s, the step the per-step Q refers to
    modes:                                # order = index order of every output
      - {name: HH_CH, lateral: heading_hold, vertical: constant_height}
    initial_mode: HH_DT
    transitions:                          # state-dependent guards (DESIGN.md section 3)
      - {from: HH_DT, to: TN_DT, L: [[0,0,1,0],[0,0,0,-1]], mu: [...], Sigma: [[..]], a: 0, b: 1}
    imm_rates: {HH_DT: {TN_DT: 0.01}}    # optional, 1/s, for the constant-rate IMM
    noise:
      P0: [...]      # initial variance: m^2 (n, e, d), rad^2 (psi)
      Q0: [...]      # process noise variance per dt_nominal step, same units
      R0: [...]      # GNSS measurement noise variance, m^2 (north, east, up)
      R0_baro: ...   # barometric altitude noise variance, m^2 (default: R0's up entry)
      q_min: [...]   # floors of the adaptive Q and R diagonals
      r_min: [...]   # (north, east, up), also used for the barometric row
      r_max: [...]   # ceilings of the adaptive R: north, east, GNSS up, baro up (optional)
    filter: {alpha: 1.0, beta: 2.0, kappa: 0.0, forgetting_factor: 0.9,
             resample_threshold: 0.5, resampling: systematic, mode_epsilon: 1.0e-6,
             importance_prior: predictive,   # or transition (eq. 12 as printed)
             adapt_after: 10,                # measurement updates before Q and R adapt
             spread_fraction: 0.5,           # share of a particle's covariance moved into the cloud
             adapt_q: false}                 # adapt Q as well as R (hybrid.py docstring)

Guard units: rows of ``L`` act on ``(n, e, d [m], psi [deg])``; an angle row (nonzero psi
coefficient) has its ``L x - mu`` wrapped to (-180, 180] deg.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from .geodesy import Datum
from .types import MEAS_DIM, STATE_DIM

LATERAL = ("heading_hold", "turning")
VERTICAL = ("constant_height", "descent")
PROJECTIONS = ("tangent_plane", "great_circle")
RESAMPLING = ("systematic", "multinomial", "stratified", "residual")
IMPORTANCE_PRIORS = ("predictive", "transition")


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the offending field."""


@dataclass(frozen=True)
class ModeSpec:
    name: str
    lateral: str  # "heading_hold" | "turning"
    vertical: str  # "constant_height" | "descent"


@dataclass(frozen=True)
class Guard:
    """State-dependent transition ``src -> dst``: fires when ``L x - mu >= 0``.

    L: (r, 4), mu: (r,), Sigma: (r, r) positive definite, angle_rows: (r,) bool.
    """

    src: int
    dst: int
    L: np.ndarray
    mu: np.ndarray
    Sigma: np.ndarray
    a: float
    b: float

    @property
    def angle_rows(self) -> np.ndarray:
        return self.L[:, 3] != 0


@dataclass(frozen=True)
class HybridModel:
    """Everything the estimators need to know about a procedure, validated."""

    name: str
    modes: tuple[ModeSpec, ...]
    initial_mode: int
    datum: Datum | None
    projection: str
    dt_nominal: float
    guards: tuple[Guard, ...]
    imm_rates: np.ndarray | None  # (M, M) generator [1/s], rows sum to 0
    P0: np.ndarray  # (4,)
    Q0: np.ndarray  # (4,)
    R0: np.ndarray  # (4,) north, east, GNSS up, baro up [m^2]
    q_min: np.ndarray  # (4,)
    r_min: np.ndarray  # (4,) same rows as R0
    r_max: np.ndarray  # (4,) same rows as R0, may be inf
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    forgetting_factor: float = 0.9
    resample_threshold: float = 0.5
    resampling: str = "systematic"
    mode_epsilon: float = 1e-6
    importance_prior: str = "predictive"
    adapt_after: int = 10
    spread_fraction: float = 0.5
    adapt_q: bool = False

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.modes)

    @property
    def turning(self) -> np.ndarray:  # (M,) bool
        return np.array([m.lateral == "turning" for m in self.modes])

    @property
    def descending(self) -> np.ndarray:  # (M,) bool
        return np.array([m.vertical == "descent" for m in self.modes])


def default_model_path() -> Path:
    """The packaged base-turn model file (found with importlib.resources, not the ROS share dir)."""
    return Path(str(resources.files("shepf_ros") / "data" / "base_turn.yaml"))


def load_model(path: str | Path | None = None) -> HybridModel:
    """Load and validate a model file; ``None`` loads the packaged base-turn model."""
    path = Path(path) if path is not None else default_model_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise ModelFileError(f"model file {path}: cannot read ({exc.strerror})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ModelFileError(f"model file {path}: not valid YAML ({exc})") from None
    try:
        return parse_model(doc)
    except ModelFileError as exc:
        raise ModelFileError(f"model file {path}: {exc}") from None


def parse_model(doc: dict) -> HybridModel:
    """Validate a model document (the parsed YAML mapping) and build the model."""
    if not isinstance(doc, dict):
        raise ModelFileError("top level must be a mapping")
    _no_unknown(doc, {"name", "datum", "projection", "dt_nominal", "modes", "initial_mode",
                      "transitions", "imm_rates", "noise", "filter"}, "top level")
    modes = _modes(doc.get("modes"))
    index = {m.name: i for i, m in enumerate(modes)}
    initial = doc.get("initial_mode", modes[0].name)
    if initial not in index:
        raise ModelFileError(f"initial_mode: unknown mode {initial!r} (modes: {', '.join(index)})")
    projection = doc.get("projection", "tangent_plane")
    if projection not in PROJECTIONS:
        raise ModelFileError(f"projection: {projection!r} is not one of {PROJECTIONS}")
    dt_nominal = _positive(doc.get("dt_nominal", 0.1), "dt_nominal")
    noise = doc.get("noise") or {}
    if not isinstance(noise, dict):
        raise ModelFileError("noise: must be a mapping")
    filt = doc.get("filter") or {}
    if not isinstance(filt, dict):
        raise ModelFileError("filter: must be a mapping")
    _no_unknown(noise, {"P0", "Q0", "R0", "R0_baro", "q_min", "r_min", "r_max"}, "noise")
    _no_unknown(filt, {"alpha", "beta", "kappa", "forgetting_factor", "resample_threshold",
                       "resampling", "mode_epsilon", "importance_prior", "adapt_after",
                       "spread_fraction", "adapt_q"}, "filter")
    adapt_q = filt.get("adapt_q", False)
    if not isinstance(adapt_q, bool):
        raise ModelFileError(f"filter.adapt_q: must be true or false, got {adapt_q!r}")
    spread_fraction = float(filt.get("spread_fraction", 0.5))
    if not 0 < spread_fraction < 1:
        raise ModelFileError(f"filter.spread_fraction: must be in (0, 1), got {spread_fraction}")
    adapt_after = filt.get("adapt_after", 10)
    if not isinstance(adapt_after, int) or isinstance(adapt_after, bool) or adapt_after < 0:
        raise ModelFileError(f"filter.adapt_after: must be an integer >= 0, got {adapt_after!r}")
    importance_prior = filt.get("importance_prior", "predictive")
    if importance_prior not in IMPORTANCE_PRIORS:
        raise ModelFileError(f"filter.importance_prior: {importance_prior!r} is not one of "
                             f"{IMPORTANCE_PRIORS}")
    resampling = filt.get("resampling", "systematic")
    if resampling not in RESAMPLING:
        raise ModelFileError(f"filter.resampling: {resampling!r} is not one of {RESAMPLING}")
    b = float(filt.get("forgetting_factor", 0.9))
    if not 0 < b < 1:
        raise ModelFileError(f"filter.forgetting_factor: must be in (0, 1), got {b}")
    thr = float(filt.get("resample_threshold", 0.5))
    if not 0 <= thr <= 1:
        raise ModelFileError(f"filter.resample_threshold: must be in [0, 1], got {thr}")
    model = HybridModel(
        name=str(doc.get("name", "unnamed")),
        modes=modes,
        initial_mode=index[initial],
        datum=_datum(doc.get("datum")),
        projection=projection,
        dt_nominal=dt_nominal,
        guards=tuple(_guard(g, index, k) for k, g in enumerate(doc.get("transitions") or [])),
        imm_rates=_imm_rates(doc.get("imm_rates"), index),
        P0=_variances(noise.get("P0", [100.0, 100.0, 100.0, 0.01]), STATE_DIM, "noise.P0"),
        Q0=_variances(noise.get("Q0"), STATE_DIM, "noise.Q0"),
        R0=_with_baro(_variances(noise.get("R0"), MEAS_DIM, "noise.R0"), noise.get("R0_baro"),
                      "noise.R0_baro"),
        q_min=_variances(noise.get("q_min", [1e-6] * STATE_DIM), STATE_DIM, "noise.q_min"),
        r_min=_with_baro(_variances(noise.get("r_min", [1e-4] * MEAS_DIM), MEAS_DIM, "noise.r_min"),
                         None, "noise.r_min"),
        r_max=_r_max(noise.get("r_max")),
        alpha=_positive(filt.get("alpha", 1.0), "filter.alpha"),
        beta=float(filt.get("beta", 2.0)),
        kappa=float(filt.get("kappa", 0.0)),
        forgetting_factor=b,
        resample_threshold=thr,
        resampling=resampling,
        mode_epsilon=_positive(filt.get("mode_epsilon", 1e-6), "filter.mode_epsilon"),
        importance_prior=importance_prior,
        adapt_after=adapt_after,
        spread_fraction=spread_fraction,
        adapt_q=adapt_q,
    )
    if (model.r_max < model.r_min).any():
        raise ModelFileError(f"noise.r_max {model.r_max.tolist()} is below noise.r_min "
                             f"{model.r_min.tolist()}")
    _check_rows(model)
    return model


def _no_unknown(d: dict, allowed: set, where: str) -> None:
    extra = set(d) - allowed
    if extra:
        raise ModelFileError(f"{where}: unknown field(s) {sorted(extra)} (allowed: {sorted(allowed)})")


def _positive(value, field: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelFileError(f"{field}: must be a number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ModelFileError(f"{field}: must be a finite number > 0, got {value!r}")
    return v


def _array(value, shape: tuple, field: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelFileError(f"{field}: must be numeric, got {value!r}") from None
    if a.shape != shape:
        raise ModelFileError(f"{field}: wrong shape {a.shape}, expected {shape}")
    if not np.isfinite(a).all():
        raise ModelFileError(f"{field}: contains NaN or infinity")
    return a


def _variances(value, n: int, field: str) -> np.ndarray:
    if value is None:
        raise ModelFileError(f"{field}: missing ({n} variances)")
    a = _array(value, (n,), field)
    if (a <= 0).any():
        raise ModelFileError(f"{field}: variances must be > 0, got {a.tolist()}")
    return a


def _r_max(value) -> np.ndarray:
    if value is None:
        return np.full(4, np.inf)
    a = _array(value, (4,), "noise.r_max")
    if (a <= 0).any():
        raise ModelFileError(f"noise.r_max: ceilings must be > 0, got {a.tolist()}")
    return a


def _with_baro(R3: np.ndarray, baro, field: str) -> np.ndarray:
    """(3,) GNSS variances + the barometric one -> (4,)."""
    baro = R3[2] if baro is None else _positive(baro, field)
    return np.append(R3, baro)


def _modes(value) -> tuple[ModeSpec, ...]:
    if not isinstance(value, list) or not value:
        raise ModelFileError("modes: must be a non-empty list")
    modes = []
    for k, m in enumerate(value):
        if not isinstance(m, dict) or "name" not in m:
            raise ModelFileError(f"modes[{k}]: must be a mapping with a name")
        _no_unknown(m, {"name", "lateral", "vertical"}, f"modes[{k}]")
        lat, ver = m.get("lateral"), m.get("vertical")
        if lat not in LATERAL:
            raise ModelFileError(f"modes[{k}].lateral: {lat!r} is not one of {LATERAL}")
        if ver not in VERTICAL:
            raise ModelFileError(f"modes[{k}].vertical: {ver!r} is not one of {VERTICAL}")
        modes.append(ModeSpec(str(m["name"]), lat, ver))
    names = [m.name for m in modes]
    if len(set(names)) != len(names):
        raise ModelFileError(f"modes: duplicate names in {names}")
    return tuple(modes)


def _mode_index(name, index: dict, field: str) -> int:
    if name not in index:
        raise ModelFileError(f"{field}: unknown mode {name!r} (modes: {', '.join(index)})")
    return index[name]


def _guard(g, index: dict, k: int) -> Guard:
    where = f"transitions[{k}]"
    if not isinstance(g, dict):
        raise ModelFileError(f"{where}: must be a mapping")
    _no_unknown(g, {"from", "to", "L", "mu", "Sigma", "a", "b"}, where)
    src = _mode_index(g.get("from"), index, f"{where}.from")
    dst = _mode_index(g.get("to"), index, f"{where}.to")
    if src == dst:
        raise ModelFileError(f"{where}: from and to are the same mode")
    L = np.atleast_2d(np.array(g.get("L"), dtype=float)) if g.get("L") is not None else None
    if L is None or L.ndim != 2 or L.shape[1] != STATE_DIM:
        raise ModelFileError(f"{where}.L: must be a list of rows of length {STATE_DIM}, got {g.get('L')!r}")
    r = L.shape[0]
    mu = _array(np.atleast_1d(np.array(g.get("mu"), dtype=float)), (r,), f"{where}.mu")
    Sigma = _array(np.atleast_2d(np.array(g.get("Sigma"), dtype=float)), (r, r), f"{where}.Sigma")
    if not np.allclose(Sigma, Sigma.T) or np.linalg.eigvalsh(Sigma).min() <= 0:
        raise ModelFileError(f"{where}.Sigma: must be symmetric positive definite")
    a, b = float(g.get("a", 0.0)), float(g.get("b", 1.0))
    if not (0 <= a <= 1 and 0 <= a + b <= 1 and 0 <= b):
        raise ModelFileError(f"{where}: a and a + b must lie in [0, 1] (a={a}, b={b})")
    return Guard(src, dst, L, mu, Sigma, a, b)


def _imm_rates(value, index: dict) -> np.ndarray | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ModelFileError("imm_rates: must be a mapping {from: {to: rate_per_s}}")
    G = np.zeros((len(index), len(index)))
    for src, row in value.items():
        i = _mode_index(src, index, "imm_rates")
        if not isinstance(row, dict):
            raise ModelFileError(f"imm_rates.{src}: must be a mapping {{to: rate_per_s}}")
        for dst, rate in row.items():
            j = _mode_index(dst, index, f"imm_rates.{src}")
            if i == j or not (np.isfinite(float(rate)) and float(rate) >= 0):
                raise ModelFileError(f"imm_rates.{src}.{dst}: must be a rate >= 0 to another mode")
            G[i, j] = float(rate)
    G[np.diag_indices_from(G)] = -G.sum(axis=1)
    return G


def _datum(value) -> Datum | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ModelFileError("datum: must be a mapping {lat_deg, lon_deg, h_m}")
    try:
        return Datum(float(value["lat_deg"]), float(value["lon_deg"]), float(value["h_m"]))
    except KeyError as exc:
        raise ModelFileError(f"datum: missing {exc.args[0]}") from None
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"datum: {exc}") from None


def _check_rows(model: HybridModel) -> None:
    """Guards whose a + b sum beyond one from a mode could never give a probability row."""
    out = np.zeros(len(model.modes))
    for g in model.guards:
        out[g.src] += g.a
    for i, total in enumerate(out):
        if total > 1:
            raise ModelFileError(
                f"transitions from {model.modes[i].name}: the constant parts a sum to {total} > 1, "
                "so the probabilities cannot sum to one")
