"""Tests of shepf_ros.core.model_file: the shipped base-turn model and validation messages.

Expected values of the shipped file come from DESIGN.md section 3 (the paper's Table 1), not
from the loader.
"""
import copy

import numpy as np
import pytest
import yaml

from shepf_ros.core.model_file import ModelFileError, default_model_path, load_model, parse_model


def base_doc():
    return yaml.safe_load(default_model_path().read_text())


def test_shipped_base_turn_model_loads_with_the_papers_values():
    m = load_model()
    assert m.mode_names == ("HH_CH", "TN_CH", "HH_DT", "TN_DT")
    assert m.mode_names[m.initial_mode] == "HH_DT"
    np.testing.assert_array_equal(m.turning, [False, True, False, True])
    np.testing.assert_array_equal(m.descending, [False, False, True, True])
    assert m.projection in ("tangent_plane", "great_circle")
    assert m.datum.h_m == 3567.5
    guards = {(m.mode_names[g.src], m.mode_names[g.dst]): g for g in m.guards}
    assert set(guards) == {("HH_DT", "TN_DT"), ("TN_DT", "HH_DT"), ("HH_DT", "HH_CH")}
    L2 = [[0, 0, 1, 0], [0, 0, 0, -1]]
    g = guards[("HH_DT", "TN_DT")]
    np.testing.assert_array_equal(g.L, L2)
    np.testing.assert_allclose(g.mu, [-2239.767, -108.127])
    np.testing.assert_allclose(g.Sigma, np.diag([3.046**2, 1.862**2]), rtol=1e-6)
    g = guards[("TN_DT", "HH_DT")]
    np.testing.assert_array_equal(g.L, L2)
    np.testing.assert_allclose(g.mu, [-2084.072, -274.845])
    np.testing.assert_allclose(g.Sigma, np.diag([2.536**2, 1.387**2]), rtol=1e-6)
    g = guards[("HH_DT", "HH_CH")]
    np.testing.assert_array_equal(g.L, [[0, 0, 1, 0]])
    np.testing.assert_allclose(g.mu, [-1783.758])
    np.testing.assert_allclose(g.Sigma, [[1.653**2]], rtol=1e-6)
    for g in m.guards:
        assert (g.a, g.b) == (0.0, 1.0)
    np.testing.assert_array_equal(g.angle_rows, [False])
    np.testing.assert_array_equal(guards[("HH_DT", "TN_DT")].angle_rows, [False, True])
    # Q0 / R0 of the paper's section 3.2; R0 gains the barometric row (defaults to the up entry)
    np.testing.assert_allclose(m.Q0, [1.0, 1.0, 1.0, 0.005])
    np.testing.assert_allclose(m.R0, [0.005, 0.005, 1.0, 1.0])
    assert m.forgetting_factor == 0.9
    np.testing.assert_allclose(m.imm_rates.sum(axis=1), 0.0, atol=1e-15)
    assert (m.imm_rates[0] == 0).all()  # m1 absorbing


def test_load_model_with_explicit_path_equals_default(tmp_path):
    p = tmp_path / "copy.yaml"
    p.write_text(default_model_path().read_text())
    a, b = load_model(p), load_model()
    assert a.mode_names == b.mode_names
    np.testing.assert_array_equal(a.guards[0].mu, b.guards[0].mu)


def edited(edit):
    doc = copy.deepcopy(base_doc())
    edit(doc)
    return doc


def set_path(doc, path, value):
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


INVALID = {
    "unknown_mode_in_transition": (lambda d: set_path(d, ["transitions", 0, "to"], "TN_XX"),
                                   ["transitions[0].to", "TN_XX"]),
    "unknown_initial_mode": (lambda d: d.update(initial_mode="HOLD"), ["initial_mode", "HOLD"]),
    "unknown_mode_in_imm_rates": (lambda d: d["imm_rates"].update(LOITER={"HH_DT": 0.1}),
                                  ["imm_rates", "LOITER"]),
    "wrong_L_columns": (lambda d: set_path(d, ["transitions", 1, "L"], [[0, 0, 1], [0, 0, 0]]),
                        ["transitions[1].L"]),
    "mu_rows_do_not_match_L": (lambda d: set_path(d, ["transitions", 0, "mu"], [-2239.767]),
                               ["transitions[0].mu", "shape"]),
    "Sigma_wrong_shape": (lambda d: set_path(d, ["transitions", 2, "Sigma"], [[1.0, 0.0], [0.0, 1.0]]),
                          ["transitions[2].Sigma", "shape"]),
    "Sigma_not_positive_definite": (
        lambda d: set_path(d, ["transitions", 0, "Sigma"], [[1.0, 2.0], [2.0, 1.0]]),
        ["transitions[0].Sigma", "positive definite"]),
    "Sigma_not_symmetric": (lambda d: set_path(d, ["transitions", 0, "Sigma"], [[1.0, 0.5], [0.0, 1.0]]),
                            ["transitions[0].Sigma"]),
    "a_plus_b_above_one": (lambda d: set_path(d, ["transitions", 0, "b"], 1.5), ["transitions[0]", "a + b"]),
    "constant_parts_cannot_sum_to_one": (
        lambda d: (set_path(d, ["transitions", 0, "a"], 0.6), set_path(d, ["transitions", 0, "b"], 0.0),
                   set_path(d, ["transitions", 2, "a"], 0.6), set_path(d, ["transitions", 2, "b"], 0.0)),
        ["HH_DT", "sum to one"]),
    "bad_projection": (lambda d: d.update(projection="mercator"), ["projection", "mercator"]),
    "missing_Q0": (lambda d: d["noise"].pop("Q0"), ["noise.Q0", "missing"]),
    "missing_R0": (lambda d: d["noise"].pop("R0"), ["noise.R0", "missing"]),
    "negative_R0": (lambda d: set_path(d, ["noise", "R0"], [0.005, -1.0, 1.0]), ["noise.R0", "> 0"]),
    "Q0_wrong_length": (lambda d: set_path(d, ["noise", "Q0"], [1.0, 1.0, 1.0]), ["noise.Q0", "shape"]),
    "unknown_noise_field": (lambda d: d["noise"].update(Q_0=[1, 1, 1, 1]), ["noise", "Q_0"]),
    "unknown_filter_field": (lambda d: d["filter"].update(aplha=0.5), ["filter", "aplha"]),
    "unknown_transition_field": (lambda d: d["transitions"][0].update(sigma=[[1.0]]),
                                 ["transitions[0]", "sigma"]),
    "unknown_mode_field": (lambda d: d["modes"][0].update(speed=3), ["modes[0]", "speed"]),
    "unknown_top_level_field": (lambda d: d.update(filtr={"alpha": 0.5}), ["filtr"]),
    "bad_lateral": (lambda d: d["modes"][1].update(lateral="orbit"), ["modes[1].lateral", "orbit"]),
    "duplicate_mode": (lambda d: d["modes"][1].update(name="HH_CH"), ["modes", "duplicate"]),
    "bad_resampling": (lambda d: d["filter"].update(resampling="best"), ["filter.resampling", "best"]),
    "forgetting_factor_one": (lambda d: d["filter"].update(forgetting_factor=1.0),
                              ["filter.forgetting_factor"]),
    "negative_dt_nominal": (lambda d: d.update(dt_nominal=-0.1), ["dt_nominal"]),
    "guard_to_itself": (lambda d: set_path(d, ["transitions", 0, "to"], "HH_DT"), ["transitions[0]", "same"]),
    "nan_in_mu": (lambda d: set_path(d, ["transitions", 0, "mu"], [float("nan"), 1.0]),
                  ["transitions[0].mu"]),
    "datum_missing_height": (lambda d: d["datum"].pop("h_m"), ["datum", "h_m"]),
    "no_modes": (lambda d: d.update(modes=[]), ["modes"]),
}


@pytest.mark.parametrize("case", sorted(INVALID))
def test_validation_error_names_the_field(case):
    edit, fragments = INVALID[case]
    with pytest.raises(ModelFileError) as info:
        parse_model(edited(edit))
    msg = str(info.value)
    assert "\n" not in msg, "errors are one line"
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in the error message {msg!r}"


def test_model_file_error_is_a_value_error():
    assert issubclass(ModelFileError, ValueError)


def test_top_level_not_a_mapping():
    with pytest.raises(ModelFileError, match="mapping"):
        parse_model([1, 2, 3])


def test_load_missing_path(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ModelFileError) as info:
        load_model(missing)
    assert str(missing) in str(info.value) and "cannot read" in str(info.value)


def test_load_bad_yaml(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("modes: [ {name: A, lateral: heading_hold\nnoise: {")
    with pytest.raises(ModelFileError) as info:
        load_model(p)
    assert str(p) in str(info.value) and "YAML" in str(info.value)


def test_load_reports_path_and_field(tmp_path):
    doc = base_doc()
    doc["projection"] = "lambert"
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(ModelFileError) as info:
        load_model(p)
    assert str(p) in str(info.value) and "projection" in str(info.value)


def test_minimal_two_mode_model_with_defaults():
    m = parse_model({
        "modes": [{"name": "A", "lateral": "heading_hold", "vertical": "constant_height"},
                  {"name": "B", "lateral": "turning", "vertical": "descent"}],
        "imm_rates": {"A": {"B": 0.2}, "B": {"A": 0.1}},
        "noise": {"Q0": [1, 1, 1, 0.01], "R0": [4, 4, 9], "R0_baro": 25},
    })
    assert m.initial_mode == 0 and m.datum is None and m.projection == "tangent_plane"
    np.testing.assert_allclose(m.imm_rates, [[-0.2, 0.2], [0.1, -0.1]])
    np.testing.assert_allclose(m.R0, [4, 4, 9, 25])
    assert m.guards == ()
