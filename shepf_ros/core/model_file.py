"""Hybrid model files (YAML): states, modes, transitions, projection, noise, and the filter
settings the model was made with (``filter``: read into a ``filter_config.FilterSettings``, the
model's ``filter_defaults``, never into the model's own fields).

A new procedure is a new file, not new code. Format (``data/base_turn.yaml`` is an example)::

    name: base_turn
    datum: {lat_deg: 29.3, lon_deg: 90.9, h_m: 3567.5}   # optional
    projection: tangent_plane            # or great_circle (the paper's spherical map)
    dt_nominal: 0.1                      # s, the step the guard probabilities refer to
    states: {turn_rate: false, velocity_bias: true, baro_bias: true}   # optional states
    track_measurement: true              # the velocity sample also measures psi
    modes:                               # order = index order of every output
      - {name: HH_CH, lateral: heading_hold, vertical: constant_height}
    initial_mode: HH_DT
    terminal_modes: [HH_CH]              # modes allowed to be absorbing (a procedure's end)
    unused_modes: [TN_CH]                # modes allowed to be unreachable (estimated, never entered)
    transitions:                         # state-dependent guards between modes (transitions.py)
      - {from: HH_DT, to: TN_DT, L: [[0,0,1,0],[0,0,0,-1]], mu: [...], Sigma: [[..]], a: 0, b: 1}
    # or, for modes that are products of a lateral and a vertical sub-mode, guards per axis
    # (the mode's transition probability is the product of the two):
    lateral_transitions:  [{from: heading_hold, to: turning, L: [...], mu: [...], Sigma: [...]}]
    vertical_transitions: [{from: constant_height, to: climb, L: [...], mu: [...], Sigma: [...]}]
    imm_rates: {HH_DT: {TN_DT: 0.01}}    # optional, 1/s, for the constant-rate IMM
    noise:
      P0: {position: [25, 25, 25], psi: 0.01, turn_rate: 3e-3, velocity_bias: [0.0025, 0.0025, 0.0025],
           baro_bias: 1.0e4}
      velocity_var: [0.01, 0.01, 0.01]   # velocity input noise per sample, local N, E, D [m^2/s^2]
      acceleration_var: 0.0025           # IMU acceleration noise per sample [m^2/s^4] (turn-rate row)
      R0: [9.0, 9.0, 25.0]               # GNSS north, east, up [m^2] for fixes reporting none
      R0_baro: 4.0                       # barometric altitude [m^2]
      process:                           # model-error spectral densities, per second
        {horizontal: 1e-4, vertical: 1e-4, level: 1e-4, heading_hold: 1e-6, turning: 1e-5,
         turn_rate: 1e-6, lateral_acceleration: 0.0, velocity_bias: 1e-8, baro_bias: 1e-3}
      r_max: [1.0e4, 1.0e4, 1.0e4, 1.0e4]  # ceilings of the adaptive R: north, east, up, baro
      level_vertical_speed_var: 0.01     # optional [m^2/s^2]: vertical speed of level flight (altitude
                                         # hold); with it the velocity's vertical component is mode
                                         # evidence (core/vertical_speed.py)
      vertical_speed_max: 20.0           # [m/s]: climb / descent speeds, uniform within +-this
      reported_scale_min: 1.0            # the adaptive R's floor, as a fraction of a variance the
                                         # measurement reports (1: never below what it says)
    filter: {alpha: 1.0, beta: 2.0, kappa: 0.0, forgetting_factor: 0.99, prior_strength: 2.0,
             velocity_noise_window: 100, mode_epsilon: 1.0e-6, resampling: optimal}

Guard rows act on the features ``(n, e, down, psi [deg], turn_rate [deg/s], climb_rate [m/s])``
(a row may give only the first four): ``down`` is the geodetic depth below the datum
``h0 - h`` (so a procedure's height guards mean the same 40 km out), ``turn_rate`` is the
turn-rate state (or, without one, the inputs'), ``climb_rate`` the bias-corrected vertical
input. A row with a nonzero psi coefficient has its ``L f - mu`` wrapped to (-180, 180] deg.
Several guards between the same pair add up (they must describe disjoint events, e.g. a turn
to the left and one to the right).

The loader checks the mode graph: every mode can be reached from the initial mode (unless
listed in ``unused_modes``) and every mode can be left (unless listed in ``terminal_modes``).
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from .filter_config import RESAMPLING, FilterSettings
from .geodesy import PROJECTIONS, Datum
from .hybrid_model import FEATURES, Guard, HybridModel, ModeSpec, ProcessNoise, transition_graph
from .mode_kind import LATERAL, VERTICAL, ModeKind
from .model_fields import ModelFileError, array, boolean, mapping, no_unknown, number, positive, variances
from .state import StateLayout

PROCESS_KEYS = ("horizontal", "vertical", "level", "heading_hold", "turning", "turn_rate",
                "lateral_acceleration", "velocity_bias", "baro_bias", "timing", "timing_correlation",
                "acceleration")


def data_path(name: str) -> Path:
    """A packaged data file (found with importlib.resources, not the ROS share dir)."""
    return Path(str(resources.files("shepf_ros") / "data" / name))


def default_model_path() -> Path:
    """The packaged base-turn model file."""
    return data_path("base_turn.yaml")


def load_model(path: str | Path | None = None) -> HybridModel:
    """Load and validate a model file; ``None`` loads the packaged base-turn model; a bare name
    such as ``"aircraft"`` or ``"base_turn_paper"`` loads that packaged model."""
    if path is None:
        path = default_model_path()
    elif isinstance(path, str) and "/" not in path and not path.endswith((".yaml", ".yml")):
        path = data_path(path + ".yaml")
    path = Path(path)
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
    no_unknown(doc, {"name", "datum", "projection", "dt_nominal", "states", "track_measurement", "modes",
                     "initial_mode", "terminal_modes", "unused_modes", "transitions", "lateral_transitions",
                     "vertical_transitions", "imm_rates", "noise", "filter"}, "top level")
    if doc.get("transitions") and (doc.get("lateral_transitions") or doc.get("vertical_transitions")):
        raise ModelFileError("transitions: give either mode transitions or lateral/vertical ones, not both")
    modes = _modes(doc.get("modes"))
    index = {m.name: i for i, m in enumerate(modes)}
    initial = _mode_index(doc.get("initial_mode", modes[0].name), index, "initial_mode")
    projection = doc.get("projection", "tangent_plane")
    if projection not in PROJECTIONS:
        raise ModelFileError(f"projection: {projection!r} is not one of {PROJECTIONS}")
    states = mapping(doc.get("states"), "states")
    no_unknown(states, {"velocity_bias", "baro_bias", "turn_rate"}, "states")
    layout = StateLayout.build(boolean(states.get("velocity_bias", False), "states.velocity_bias"),
                               boolean(states.get("baro_bias", False), "states.baro_bias"),
                               boolean(states.get("turn_rate", False), "states.turn_rate"))
    noise = mapping(doc.get("noise"), "noise")
    no_unknown(noise, {"P0", "velocity_var", "acceleration_var", "R0", "R0_baro", "process", "r_max",
                       "level_vertical_speed_var", "vertical_speed_max", "reported_scale_min"}, "noise")
    R0 = variances(noise.get("R0"), 3, "noise.R0")
    model = HybridModel(
        name=str(doc.get("name", "unnamed")),
        modes=modes,
        initial_mode=initial,
        datum=_datum(doc.get("datum")),
        projection=projection,
        dt_nominal=positive(doc.get("dt_nominal", 0.1), "dt_nominal"),
        layout=layout,
        track_measurement=boolean(doc.get("track_measurement", True), "track_measurement"),
        guards=tuple(_guard(g, index, f"transitions[{k}]")
                     for k, g in enumerate(doc.get("transitions") or [])),
        lateral_guards=_axis_guards(doc.get("lateral_transitions"), LATERAL, "lateral_transitions"),
        vertical_guards=_axis_guards(doc.get("vertical_transitions"), VERTICAL, "vertical_transitions"),
        imm_rates=_imm_rates(doc.get("imm_rates"), index),
        P0=_initial_variances(noise.get("P0"), layout),
        velocity_var=variances(noise.get("velocity_var", [0.01] * 3), 3, "noise.velocity_var", zero_ok=True),
        acceleration_var=positive(noise.get("acceleration_var", 0.0025), "noise.acceleration_var"),
        R0=np.append(R0, R0[2] if noise.get("R0_baro") is None
                     else positive(noise["R0_baro"], "noise.R0_baro")),
        r_max=_r_max(noise.get("r_max")),
        process=_process(noise.get("process")),
        terminal_modes=tuple(_mode_index(n, index, "terminal_modes")
                             for n in doc.get("terminal_modes") or []),
        unused_modes=tuple(_mode_index(n, index, "unused_modes") for n in doc.get("unused_modes") or []),
        level_vertical_speed_var=None if noise.get("level_vertical_speed_var") is None
        else positive(noise["level_vertical_speed_var"], "noise.level_vertical_speed_var"),
        vertical_speed_max=positive(noise.get("vertical_speed_max", 20.0), "noise.vertical_speed_max"),
        reported_scale_min=_fraction(noise.get("reported_scale_min", 1.0), "noise.reported_scale_min"),
        filter_defaults=_filter_settings(doc.get("filter"), layout.dim),
    )
    _check_rows(model)
    _check_graph(model)
    return model


def _filter_settings(value, n: int) -> FilterSettings:
    """The ``filter`` section: the filter's settings the model was made with, for n states."""
    filt = mapping(value, "filter")
    no_unknown(filt, {"alpha", "beta", "kappa", "forgetting_factor", "prior_strength",
                      "velocity_noise_window", "mode_epsilon", "resampling"}, "filter")
    resampling = filt.get("resampling", "optimal")
    if resampling not in RESAMPLING:
        raise ModelFileError(f"filter.resampling: {resampling!r} is not one of {RESAMPLING}")
    b = number(filt.get("forgetting_factor", 0.99), "filter.forgetting_factor")
    if not 0 < b <= 1:
        raise ModelFileError(f"filter.forgetting_factor: must be in (0, 1], got {b}")
    settings = FilterSettings(
        alpha=positive(filt.get("alpha", 1.0), "filter.alpha"),
        beta=number(filt.get("beta", 2.0), "filter.beta"),
        kappa=number(filt.get("kappa", 0.0), "filter.kappa"),
        forgetting_factor=b,
        prior_strength=positive(filt.get("prior_strength", 2.0), "filter.prior_strength"),
        velocity_noise_window=positive(filt.get("velocity_noise_window", 100.0),
                                       "filter.velocity_noise_window"),
        mode_epsilon=positive(filt.get("mode_epsilon", 1e-6), "filter.mode_epsilon"),
        resampling=resampling,
    )
    if not settings.alpha**2 * (n + settings.kappa) > 0:
        raise ModelFileError(f"filter.alpha, filter.kappa: n + lambda = alpha^2 (n + kappa) must be > 0 "
                             f"for the {n} states (alpha={settings.alpha}, kappa={settings.kappa})")
    return settings


def _initial_variances(value, layout: StateLayout) -> np.ndarray:
    """P0 mapping {position: (3,), psi, turn_rate, velocity_bias: (3,), baro_bias} -> (n,) layout order."""
    p0 = mapping(value, "noise.P0")
    no_unknown(p0, {"position", "psi", "turn_rate", "velocity_bias", "baro_bias"}, "noise.P0")
    out: list[np.ndarray] = [variances(p0.get("position", [100.0] * 3), 3, "noise.P0.position"),
                             np.array([positive(p0.get("psi", 0.01), "noise.P0.psi")])]
    if layout.has("omega"):
        out.append(np.array([positive(p0.get("turn_rate", 3e-3), "noise.P0.turn_rate")]))
    if layout.has("bv_n"):
        out.append(variances(p0.get("velocity_bias", [0.01] * 3), 3, "noise.P0.velocity_bias"))
    if layout.has("b_baro"):
        out.append(np.array([positive(p0.get("baro_bias", 1.0e4), "noise.P0.baro_bias")]))
    return np.concatenate(out).astype(float)


def _process(value) -> ProcessNoise:
    d = mapping(value, "noise.process")
    no_unknown(d, set(PROCESS_KEYS), "noise.process")
    return ProcessNoise(**{k: positive(v, f"noise.process.{k}", zero_ok=True) for k, v in d.items()})


def _fraction(value, field: str) -> float:
    f = positive(value, field)
    if f > 1.0:
        raise ModelFileError(f"{field}: must be in (0, 1], got {f}")
    return f


def _r_max(value) -> np.ndarray:
    if value is None:
        return np.full(4, np.inf)
    a = array(value, (4,), "noise.r_max")
    if (a <= 0).any():
        raise ModelFileError(f"noise.r_max: ceilings must be > 0, got {a.tolist()}")
    return a


def _modes(value) -> tuple[ModeSpec, ...]:
    if not isinstance(value, list) or not value:
        raise ModelFileError("modes: must be a non-empty list")
    modes = []
    for k, m in enumerate(value):
        if not isinstance(m, dict) or "name" not in m:
            raise ModelFileError(f"modes[{k}]: must be a mapping with a name")
        no_unknown(m, {"name", "lateral", "vertical"}, f"modes[{k}]")
        lat, ver = m.get("lateral"), m.get("vertical")
        if lat not in LATERAL:
            raise ModelFileError(f"modes[{k}].lateral: {lat!r} is not one of {LATERAL}")
        if ver not in VERTICAL:
            raise ModelFileError(f"modes[{k}].vertical: {ver!r} is not one of {VERTICAL}")
        modes.append(ModeSpec(str(m["name"]), ModeKind.of(lat, ver)))
    names = [m.name for m in modes]
    if len(set(names)) != len(names):
        raise ModelFileError(f"modes: duplicate names in {names}")
    return tuple(modes)


def _mode_index(name, index: dict, field: str) -> int:
    if name not in index:
        raise ModelFileError(f"{field}: unknown mode {name!r} (modes: {', '.join(index)})")
    return index[name]


def _guard(g, index: dict, where: str) -> Guard:
    if not isinstance(g, dict):
        raise ModelFileError(f"{where}: must be a mapping")
    no_unknown(g, {"from", "to", "L", "mu", "Sigma", "a", "b"}, where)
    src = _mode_index(g.get("from"), index, f"{where}.from")
    dst = _mode_index(g.get("to"), index, f"{where}.to")
    if src == dst:
        raise ModelFileError(f"{where}: from and to are the same mode")
    try:
        L = np.atleast_2d(np.array(g.get("L"), dtype=float))
    except (TypeError, ValueError):
        L = None
    if L is None or L.ndim != 2 or L.shape[1] not in (4, len(FEATURES)):
        raise ModelFileError(f"{where}.L: must be a list of rows of length 4 or {len(FEATURES)} "
                             f"(features {', '.join(FEATURES)}), got {g.get('L')!r}")
    L = np.pad(L, ((0, 0), (0, len(FEATURES) - L.shape[1])))
    r = L.shape[0]
    mu = array(np.atleast_1d(np.array(g.get("mu"), dtype=float)), (r,), f"{where}.mu")
    Sigma = array(np.atleast_2d(np.array(g.get("Sigma"), dtype=float)), (r, r), f"{where}.Sigma")
    if not np.allclose(Sigma, Sigma.T) or np.linalg.eigvalsh(Sigma).min() <= 0:
        raise ModelFileError(f"{where}.Sigma: must be symmetric positive definite")
    a, b = number(g.get("a", 0.0), f"{where}.a"), number(g.get("b", 1.0), f"{where}.b")
    if not (0 <= a <= 1 and 0 <= a + b <= 1 and 0 <= b):
        raise ModelFileError(f"{where}: a and a + b must lie in [0, 1] (a={a}, b={b})")
    return Guard(src, dst, L, mu, Sigma, a, b)


def _axis_guards(value, kinds: tuple, field: str) -> tuple[Guard, ...]:
    index = {n: i for i, n in enumerate(kinds)}
    return tuple(_guard(g, index, f"{field}[{k}]") for k, g in enumerate(value or []))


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
            rate = number(rate, f"imm_rates.{src}.{dst}")
            if i == j or not rate >= 0:
                raise ModelFileError(f"imm_rates.{src}.{dst}: must be a rate >= 0 to another mode")
            G[i, j] = rate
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


def _check_graph(model: HybridModel) -> None:
    """Every mode reachable (unless unused) and every mode can be left (unless terminal)."""
    edge = transition_graph(model)
    if len(model.modes) == 1:
        return
    seen = {model.initial_mode}
    todo = [model.initial_mode]
    while todo:
        i = todo.pop()
        for j in np.flatnonzero(edge[i]):
            if int(j) not in seen:
                seen.add(int(j))
                todo.append(int(j))
    names = model.mode_names
    for i in range(len(model.modes)):
        if i not in seen and i not in model.unused_modes:
            raise ModelFileError(f"modes: {names[i]} can never be reached from {names[model.initial_mode]} "
                                 "(add a transition into it, or list it in unused_modes)")
        if i in seen and not edge[i].any() and i not in model.terminal_modes:
            raise ModelFileError(f"modes: {names[i]} can never be left (add a transition out of it, or list "
                                 "it in terminal_modes)")


def _check_rows(model: HybridModel) -> None:
    """Guards whose constant parts a sum beyond one from a mode could never give a probability row."""
    out = np.zeros(len(model.modes))
    for g in model.guards:
        out[g.src] += g.a
    for i, total in enumerate(out):
        if total > 1:
            raise ModelFileError(
                f"transitions from {model.modes[i].name}: the constant parts a sum to {total} > 1, "
                "so the probabilities cannot sum to one")
