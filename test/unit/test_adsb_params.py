"""The ADS-B tracker's settings: config/adsb_tracker.yaml holds exactly the defaults, bad
values are one sentence naming the parameter, and each aircraft's pipeline gets them."""
from pathlib import Path

import pytest

from shepf_ros.io.adsb.params import AdsbParams

CONFIG = Path(__file__).resolve().parents[2] / "config" / "adsb_tracker.yaml"


def test_config_file_holds_the_defaults():
    assert AdsbParams.from_yaml(CONFIG) == AdsbParams()


@pytest.mark.parametrize("values, name", [({"receiver": [91.0, 0.0, 0.0]}, "receiver"),
                                          ({"particles": 1}, "particles"), ({"silence_s": 0.0}, "silence_s"),
                                          ({"method": "kalman"}, "method")])
def test_bad_values_name_the_parameter(values, name):
    with pytest.raises(ValueError, match=f"'{name}'"):
        AdsbParams.from_dict(values)


def test_estimator_params_of_an_aircraft():
    p = AdsbParams(particles=42, rate_hz=2.0).estimator_params([48.0, 2.0, 100.0])
    assert p.particles == 42 and p.rate_hz == 2.0
    assert p.datum == [48.0, 2.0, 100.0] and p.model_file == "aircraft"
