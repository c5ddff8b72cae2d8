"""estimation.params and estimation.settings: the settings schema, the packaged parameter file,
params-file reading, validation."""
import argparse
import os
from pathlib import Path

import pytest

from shepf_ros.estimation.params import SETTINGS, EstimatorParams, read_parameter_file

ROOT = Path(__file__).resolve().parents[2]


def test_packaged_file_equals_the_defaults():
    """The packaged file lists every setting (datum, whose default is empty, as a comment) with
    the schema's default, in the schema's type (rcl reads 10 as an integer, 10.0 as a double)."""
    defaults = EstimatorParams()
    defaults.validate()
    assert EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()) == defaults
    values = read_parameter_file(EstimatorParams.default_yaml_path(), "estimator")
    assert list(values) == [name for name in SETTINGS if name != "datum"]
    for name, value in values.items():
        assert type(value) is SETTINGS[name].kind and value == SETTINGS[name].default, name
    text = EstimatorParams.default_yaml_path().read_text()
    assert "    # datum: [" in text


def test_validation_checks_and_never_changes_the_values():
    p = EstimatorParams()
    p.rate_hz, p.datum, p.particles = 5, (29, 90, 3000), 40  # set after construction: not coerced
    before = dict(vars(p))
    p.validate()  # ints are numbers, a tuple of ints is a datum
    assert vars(p) == before and p.rate_hz == 5 and isinstance(p.rate_hz, int) and p.datum == (29, 90, 3000)
    p.particles = 1
    with pytest.raises(ValueError, match="'particles' must be in \\[2, 100000\\], got 1"):
        p.validate()
    assert p.particles == 1


def test_construction_coerces():
    p = EstimatorParams(rate_hz=5, datum=(29, 90, 3000), latency_s=1)
    assert (p.rate_hz, p.latency_s, p.datum) == (5.0, 1.0, [29.0, 90.0, 3000.0])
    assert isinstance(p.rate_hz, float) and all(isinstance(v, float) for v in p.datum)
    assert EstimatorParams(datum=None).datum == []
    assert EstimatorParams(particles=True).particles is True  # not coerced: validation refuses it
    with pytest.raises(ValueError, match="'particles' must be an integer"):
        EstimatorParams(particles=True).validate()


def test_schema_texts():
    s = SETTINGS["rate_hz"]
    assert s.describe().endswith("[Hz]") and s.range_text() == "(0, 1000]"
    assert "default 10.0" in s.help() and "in (0, 1000]" in s.help()
    assert SETTINGS["particles"].range_text() == "[2, 100000]"
    assert "one of asr_upf, sr_ukf" in SETTINGS["method"].help()
    assert not SETTINGS["datum"].read_only and all(s.read_only for n, s in SETTINGS.items() if n != "datum")
    parse = SETTINGS["particles"].cli_type()
    assert parse("40") == 40
    with pytest.raises(argparse.ArgumentTypeError, match="must be in \\[2, 100000\\], got 1"):
        parse("1")
    assert SETTINGS["rate_hz"].cli_type()("5") == 5.0


def test_config_file_is_a_relative_link_to_the_packaged_one():
    link = ROOT / "config" / "estimator.yaml"
    assert link.is_symlink() and os.readlink(link) == "../shepf_ros/data/estimator.yaml"
    assert link.resolve() == EstimatorParams.default_yaml_path().resolve()


def test_wildcard_section_and_node_section_override(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    particles: 40\n    rate_hz: 5\n    use_sim_time: true\n"
                    "estimator:\n  ros__parameters:\n    particles: 60\n    datum: [29, 90, 3000]\n")
    p = EstimatorParams.from_yaml(path)
    assert (p.particles, p.rate_hz, p.datum) == (60, 5.0, [29.0, 90.0, 3000.0])
    assert isinstance(p.rate_hz, float)


@pytest.mark.parametrize("text, message", [
    ("estimator:\n  ros__parameters:\n    partcles: 10\n", "unknown parameter 'partcles'"),
    ("estimator:\n  ros__parameters:\n    particles: ten\n", "'particles' must be an integer"),
    ("estimator:\n  ros__parameters:\n    rate_hz: true\n", "'rate_hz' must be a finite number"),
    ("estimator:\n  ros__parameters:\n    latency_s: -1.0\n", "'latency_s' must be in"),
    ("estimator:\n  ros__parameters:\n    forgetting_factor: 1.5\n", "'forgetting_factor' must be in [0, 1]"),
    ("estimator:\n  ros__parameters:\n    rate_hz: 0.0\n", "'rate_hz' must be in (0, 1000]"),
    ("estimator:\n  ros__parameters:\n    resampling: best\n", "'resampling' must be one of"),
    ("estimator:\n  ros__parameters:\n    frame_id: ' '\n", "'frame_id' must not be empty"),
    ("estimator:\n  ros__parameters:\n    datum: [29.0, 90.0]\n", "'datum' must be 3 finite numbers"),
    ("estimator:\n  ros__parameters:\n    datum: abc\n", "'datum' must be a list of finite numbers"),
    ("estimator:\n  ros__parameters:\n    seed: -1\n", "'seed' must be in [0, "),
    ("estimator:\n  ros__parameters:\n    altitude_source: gps\n", "'altitude_source' must be one of"),
    ("estimator:\n  ros__parameters:\n    datum: [29.0, 190.0, 0.0]\n", "'datum' needs"),
    ("estimator:\n  ros__parameters:\n    use_imu: 1\n", "'use_imu' must be true or false"),
    ("other_node:\n  ros__parameters:\n    particles: 10\n", "no 'estimator:' or '/**:' section"),
    ("estimator: [1, 2\n", "not valid YAML"),
])
def test_bad_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        EstimatorParams.from_yaml(path)
    assert message in str(err.value)


def test_missing_file():
    with pytest.raises(ValueError, match="cannot read parameter file"):
        EstimatorParams.from_yaml("/nonexistent/params.yaml")


def test_every_parameter_has_a_description():
    assert list(SETTINGS) == list(EstimatorParams.__dataclass_fields__)
    for name in SETTINGS:
        assert len(EstimatorParams.description(name)) > 15


def test_methods_match_the_core():
    from shepf_ros.core.estimators import METHODS
    from shepf_ros.estimation.params import METHODS as PARAM_METHODS

    assert PARAM_METHODS == METHODS


def test_the_far_datum_limit_is_one_setting_and_its_distance_the_great_circle():
    from shepf_ros.core.geodesy import Datum
    from shepf_ros.estimation.model_and_datum import far_datum_problem

    far_km = EstimatorParams().max_datum_distance_km
    assert far_km == 500.0
    datum = Datum(47.0, 8.0, 400.0)  # 1 deg of latitude is 111.2 km on the mean sphere
    assert far_datum_problem(datum, 47.0 + 4.49, 8.0, far_km) is None  # 499 km
    problem = far_datum_problem(datum, 47.0 + 4.51, 8.0, far_km)  # 501 km
    assert problem is not None and "501 km" in problem and "another place" in problem
