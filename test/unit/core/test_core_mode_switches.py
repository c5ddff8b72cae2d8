"""Mode recognition at the guards of the packaged base-turn model on a simulated flight.

Oracle: the simulator's true switch times (its flight passes exactly through the Table-1
switch heights and azimuths it draws). The hybrid SR-UKF must make the true mode the most
probable one shortly after each switch.
"""
from __future__ import annotations

import numpy as np
from core_helpers import flight, run_estimator

from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.model_file import load_model


def _first_time_mode_wins(model, t_from, t_to, mode_name, t_true):
    est = make_estimator(model, "sr_ukf")
    q = model.mode_names.index(mode_name)
    out = run_estimator(est, flight(0.5, 0), t_start=t_from, t_end=t_to)
    won = [e.t for e in out if e.t >= t_true - 5.0 and e.mode_probabilities[q] > 0.5]
    return won[0] - t_true if won else np.inf


def test_turn_is_recognised_within_3s_of_wpt1():
    model = load_model()
    ts = flight(0.5, 0).switch_times[0]
    delay = _first_time_mode_wins(model, ts - 15.0, ts + 5.0, "TN_DT", ts)
    assert -1.0 <= delay <= 3.0, f"TN_DT recognised {delay:.1f} s after WPT1"


def test_level_off_is_recognised_within_10s():
    fl = flight(0.5, 0)
    t_wpt2, t_level = fl.switch_times[1], fl.switch_times[2]
    delay = _first_time_mode_wins(load_model(), t_wpt2 + 5.0, t_level + 12.0, "HH_CH", t_level)
    assert delay <= 10.0, f"HH_CH recognised {delay:.1f} s after the level-off"
