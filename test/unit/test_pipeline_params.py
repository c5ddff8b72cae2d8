"""estimation.params: defaults equal the packaged parameter file, ROS params-file reading, validation."""
import os
from pathlib import Path

import pytest

from shepf_ros.estimation.params import EstimatorParams

ROOT = Path(__file__).resolve().parents[2]


def test_packaged_file_equals_the_defaults():
    defaults = EstimatorParams()
    defaults.validate()
    assert EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()) == defaults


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
    for name in EstimatorParams.__dataclass_fields__:
        assert len(EstimatorParams.description(name)) > 15


def test_methods_match_the_core():
    from shepf_ros.core.estimators import METHODS
    from shepf_ros.estimation.params import METHODS as PARAM_METHODS

    assert PARAM_METHODS == METHODS
