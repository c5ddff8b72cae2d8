"""Offline replays leave out the estimates of a start its first fix refutes (io/replay/run.py
FilterPass): dead reckoning from a stale first position, which the next fix showed wrong.

Oracle: the pipeline's own estimates (``EstimationPipeline.iter_run``, what the live node
publishes), run apart on the same samples: the replay gives exactly those after the restart,
bit for bit, and none before it."""
import numpy as np
from test_pipeline_core import _straight_flight

from shepf_ros.core.geodesy import geodetic_to_ned
from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import FixSample
from shepf_ros.io.replay.run import FilterPass

PARAMS = EstimatorParams(method="sr_ukf", rate_hz=1.0)


def _both(samples, smooth=False):
    samples = sorted(samples, key=lambda s: s.stamp)  # as a recording gives them
    model = load_model("aircraft")
    pipeline = EstimationPipeline(PARAMS, model=model)
    live = list(pipeline.iter_run(samples))
    replay = FilterPass(PARAMS, model, smooth)
    given = list(replay.estimates(samples))
    return pipeline, live, replay, given


def _line_east(samples, datum) -> float:
    """East [m] of the true line (the last fix) in the track's frame (NED at the first fix)."""
    last = [s for s in samples if isinstance(s, FixSample)][-1]
    return float(geodetic_to_ned(last.lat_deg, last.lon_deg, last.alt_m, datum)[1])


def _rows(estimates):
    return np.array([[e.t, *e.x] for e in estimates])


def test_the_estimates_of_a_refuted_start_are_left_out_and_the_rest_are_the_pipelines():
    samples = _straight_flight(1400.0)  # the first fix 1.4 km east of the line: refuted at 10 s
    pipeline, live, replay, given = _both(samples)
    assert dict(pipeline.restarts) == {"start_refuted": 1}
    refuted = [e for e in live if e.t < 10.0]  # between the stale fix and the one that refuted it
    east = _line_east(samples, pipeline.datum)
    assert len(refuted) >= 9 and min(abs(e.x[1] - east) for e in refuted) > 1000.0  # 1.4 km off, live
    assert replay.withheld_t == [e.t for e in refuted]
    np.testing.assert_array_equal(_rows(given), _rows([e for e in live if e.t >= 10.0]))


def test_a_confirmed_start_gives_every_estimate_as_the_pipeline_does():
    samples = _straight_flight(0.0)
    pipeline, live, replay, given = _both(samples)
    assert not pipeline.restarts and replay.withheld_t == []
    np.testing.assert_array_equal(_rows(given), _rows(live))


def test_the_smoothed_track_starts_at_the_restart():
    samples = _straight_flight(1400.0)
    pipeline, live, replay, given = _both(samples, smooth=True)
    track = replay.smoothed()
    np.testing.assert_array_equal(track.t, [e.t for e in given])  # one smoothed step per estimate given
    east = _line_east(samples, pipeline.datum)
    assert track.t[0] >= 10.0 and np.all(np.abs(track.x[:, 1] - east) < 30.0)  # on the true line


def test_a_start_that_no_fix_comes_to_judge_is_given_at_the_end():
    """One fix and then only velocities: nothing refutes the start, so its estimates are given
    once the samples end, as the pipeline made them."""
    samples = [s for s in _straight_flight(0.0) if not (isinstance(s, FixSample) and s.stamp > 0.0)]
    pipeline, live, replay, given = _both(samples)
    assert len(live) >= 50 and replay.withheld_t == []
    np.testing.assert_array_equal(_rows(given), _rows(live))
