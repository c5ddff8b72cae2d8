"""Model files (core.model_file): the packaged models and errors that name the offending field.

Oracle: the documented format (model_file's docstring, data/*.yaml comments).
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from shepf_ros.core.filter_config import FilterSettings
from shepf_ros.core.mode_kind import ModeKind
from shepf_ros.core.model_file import ModelFileError, data_path, load_model, parse_model

FULL_LAYOUT = ("n", "e", "d", "psi", "omega", "bv_n", "bv_e", "bv_d", "b_baro")
MODES = ("HH_CH", "TN_CH", "HH_DT", "TN_DT")


def test_packaged_base_turn_model():
    m = load_model()
    assert m.name == "base_turn" and load_model("base_turn").name == "base_turn"
    assert m.layout.names == FULL_LAYOUT and m.layout.angles == (3,)
    assert m.projection == "tangent_plane" and m.track_measurement
    assert m.mode_names == MODES and m.mode_names[m.initial_mode] == "HH_DT"
    assert m.terminal_modes == (0,)
    K = ModeKind
    np.testing.assert_array_equal(m.kinds, [K.HEADING_HOLD_CONSTANT_HEIGHT, K.TURNING_CONSTANT_HEIGHT,
                                            K.HEADING_HOLD_DESCENT, K.TURNING_DESCENT])
    # P0 in layout order: position, psi, turn rate, velocity bias, baro bias
    np.testing.assert_array_equal(m.P0, [25, 25, 25, 0.01, 3e-3, 0.01, 0.01, 0.01, 1e4])
    np.testing.assert_array_equal(m.R0, [9.0, 9.0, 25.0, 4.0])
    assert [(m.mode_names[g.src], m.mode_names[g.dst]) for g in m.guards] == [
        ("HH_DT", "TN_DT"), ("TN_DT", "HH_DT"), ("HH_DT", "HH_CH")]
    g = m.guards[0]
    assert g.L.shape == (2, 6) and g.angle_rows.tolist() == [False, True]  # rows padded to 6 features
    np.testing.assert_allclose(m.imm_rates.sum(axis=1), 0.0)
    assert m.filter_defaults == FilterSettings()  # the packaged file asks for the defaults


def test_packaged_paper_preset():
    m = load_model("base_turn_paper")
    assert m.layout.names == ("n", "e", "d", "psi") and m.layout.dim == 4
    assert m.projection == "great_circle" and not m.track_measurement
    assert m.mode_names == MODES
    np.testing.assert_array_equal(m.P0, [25, 25, 25, 0.001])
    np.testing.assert_array_equal(m.R0, [0.005, 0.005, 1.0, 1.0])
    np.testing.assert_array_equal(m.velocity_var, 0.0)
    assert m.process.horizontal == 10.0 and m.process.heading_hold == 0.05  # Q0 / 0.1 s
    assert m.filter_defaults == FilterSettings(forgetting_factor=0.9)  # the paper's b
    assert m.level_vertical_speed_var is None  # as printed: no vertical-speed evidence


@pytest.fixture
def doc():
    return yaml.safe_load(data_path("base_turn.yaml").read_text())


def _fails(doc, *fragments):
    with pytest.raises(ModelFileError) as exc:
        parse_model(doc)
    for f in fragments:
        assert f in str(exc.value), f"{f!r} not named in: {exc.value}"


def test_the_unchanged_document_parses(doc):
    assert parse_model(copy.deepcopy(doc)).layout.names == FULL_LAYOUT


@pytest.mark.parametrize("where, key, fragments", [
    ((), "velocity", ("top level", "velocity")),
    (("noise",), "Q0", ("noise", "Q0")),
    (("filter",), "gamma", ("filter", "gamma")),
    (("states",), "wind", ("states", "wind")),
    (("noise", "P0"), "heading", ("noise.P0", "heading")),
    (("noise", "process"), "lateral", ("noise.process", "lateral")),
])
def test_unknown_keys_are_named(doc, where, key, fragments):
    d = doc
    for w in where:
        d = d[w]
    d[key] = 1.0
    _fails(doc, *fragments)


def test_bad_P0_mapping_is_named(doc):
    doc["noise"]["P0"] = [25.0, 25.0, 25.0, 0.01]  # the old list form
    _fails(doc, "noise.P0", "mapping")


def test_bad_P0_entries_are_named(doc):
    doc["noise"]["P0"]["velocity_bias"] = [0.01, 0.01]
    _fails(doc, "noise.P0.velocity_bias")
    doc["noise"]["P0"]["velocity_bias"] = [0.01] * 3
    doc["noise"]["P0"]["psi"] = -1.0
    _fails(doc, "noise.P0.psi")


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_bad_states_flag_is_named(doc, value):
    doc["states"]["velocity_bias"] = value
    _fails(doc, "states.velocity_bias", "true or false")


def test_bad_resampling_is_named(doc):
    doc["filter"]["resampling"] = "roulette"
    _fails(doc, "filter.resampling", "roulette")


@pytest.mark.parametrize("L", [[[0, 0, 1]], [[0, 0, 1, 0, 0]], [[0, 0, 1, 0, 0, 0, 0]]])
def test_guard_L_with_wrong_width_is_named(doc, L):
    doc["transitions"][2]["L"] = L
    _fails(doc, "transitions[2].L")


def test_other_field_errors_are_named(doc):
    cases = [
        (("projection",), "mercator", "projection"),
        (("filter", "forgetting_factor"), 1.5, "filter.forgetting_factor"),
        (("noise", "R0"), [9.0, 9.0], "noise.R0"),
        (("noise", "r_max"), [1, 1, 1, -1], "noise.r_max"),
        (("initial_mode",), "XX", "initial_mode"),
        (("noise", "level_vertical_speed_var"), -0.01, "noise.level_vertical_speed_var"),
        (("noise", "vertical_speed_max"), 0.0, "noise.vertical_speed_max"),
        (("noise", "reported_scale_min"), 1.5, "noise.reported_scale_min"),
        (("noise", "reported_scale_min"), 0.0, "noise.reported_scale_min"),
        (("noise", "process", "timing"), -0.1, "noise.process.timing"),
    ]
    for path, value, fragment in cases:
        d = copy.deepcopy(doc)
        node = d
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] = value
        _fails(d, fragment)
    d = copy.deepcopy(doc)
    d["transitions"][0]["Sigma"] = [[1.0, 2.0], [2.0, 1.0]]  # not positive definite
    _fails(d, "transitions[0].Sigma")


def test_load_model_names_the_file(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("modes: []\n")
    with pytest.raises(ModelFileError) as exc:
        load_model(p)
    assert str(p) in str(exc.value) and "modes" in str(exc.value)


@pytest.mark.parametrize("path, value, fragment", [
    (("imm_rates", "HH_DT", "TN_DT"), "fast", "imm_rates.HH_DT.TN_DT"),
    (("transitions", 0, "a"), "x", "transitions[0].a"),
    (("transitions", 1, "b"), None, "transitions[1].b"),
    (("filter", "beta"), "x", "filter.beta"),
    (("filter", "beta"), float("nan"), "filter.beta"),
    (("filter", "kappa"), None, "filter.kappa"),
    (("filter", "forgetting_factor"), "x", "filter.forgetting_factor"),
])
def test_non_numeric_values_are_named(doc, path, value, fragment):
    """A value that is not a finite number is a ModelFileError naming its field (not a bare
    ValueError / TypeError from float(), which load_model would not even attribute to the file)."""
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    _fails(doc, fragment)


def test_sigma_point_spread_that_cannot_work_is_named(doc):
    """kappa <= -n gives n + lambda <= 0: no sigma points exist. The model file must say so at
    load time, naming the filter field, rather than the first filter step failing."""
    doc["filter"]["kappa"] = -10.0  # the base-turn layout has n = 9 states
    _fails(doc, "filter", "kappa")


def test_filter_section_lands_in_the_filter_settings_and_reaches_the_estimator(doc):
    """Every ``filter`` field of the file is read into the model's ``filter_defaults`` (a
    FilterSettings), none onto the model itself; ``make_estimator`` puts them, with its
    overrides, into the FilterConfig the steps get. ``noise.reported_scale_min`` is the model's."""
    from dataclasses import fields

    from shepf_ros.core.estimators import make_estimator
    from shepf_ros.core.hybrid_model import HybridModel

    asked = {"alpha": 0.9, "beta": 1.5, "kappa": 0.5, "forgetting_factor": 0.95, "prior_strength": 3.0,
             "velocity_noise_window": 50.0, "mode_epsilon": 1e-5, "resampling": "stratified"}
    assert set(asked) == {f.name for f in fields(FilterSettings)}  # the test covers every setting
    doc["filter"] = dict(asked)
    doc["noise"]["reported_scale_min"] = 0.25
    m = parse_model(doc)
    assert m.filter_defaults == FilterSettings(**asked)
    assert not set(asked) & {f.name for f in fields(HybridModel)}
    assert m.reported_scale_min == 0.25
    est = make_estimator(m, "asr_upf", particles=10, forgetting_factor=0.8)
    assert est.cfg.settings == FilterSettings(**{**asked, "forgetting_factor": 0.8})
    assert est.cfg.particles == 10 and make_estimator(m, "asr_ukf").cfg.particles is None
