"""shepf-replay on a real ROS 1 bag: robot_localization test1.bag (Husky ground vehicle).

No ground truth: the estimate must stay finite and follow the fixes. Bounds, from the bag's
fix noise (NavSatFix covariance 0.81 m^2, sigma 0.9 m north/east): the horizontal RMS distance
between the estimate and the fixes stays below 2 sigma (1.8 m; a filter that follows the
fixes sits inside their noise), no fix is farther than 6 m (6.7 sigma: no divergence), and the
estimated track length is within 15 % of the fixes' (~396 m, README), i.e. neither frozen nor
jittering. The bag has no velocity topic (derived from fixes) and a rotated IMU; rejections
are reported.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from shepf_ros.core import geodesy
from shepf_ros.io.bag import BagReader, stamp_to_ns
from shepf_ros.io.replay import cli

BAG = Path(__file__).parents[1] / "data" / "robot_localization_test1" / "test1.bag"
MODEL = Path(__file__).parents[2] / "shepf_ros" / "data" / "ground_vehicle.yaml"
# the module's tests read one replay (the fixture): on one xdist worker it is made once
pytestmark = pytest.mark.xdist_group("test1_replay")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("real") / "out"
    status = cli.main([str(BAG), "--model", str(MODEL), "--out", str(out), "--particles", "50",
                          "--no-progress"])
    return status, out


def _fixes():
    with BagReader(BAG) as r:
        return np.array([(stamp_to_ns(m.msg.header.stamp) * 1e-9, m.msg.latitude, m.msg.longitude,
                          m.msg.altitude) for m in r.messages(["/fix"])])


def test_real_bag_replay_follows_the_fixes(run):
    status, out = run
    assert status == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["method"] == "asr_upf" and s["model"] == "ground_vehicle"
    assert s["topics"] == {"fix": "/fix", "imu": "/imu/data"}
    assert any("derived from the fixes" in n for n in s["notes"])
    rows = list(csv.DictReader(open(out / "estimates.csv")))
    x = np.array([[float(r[k]) for k in ("t_s", "n_m", "e_m", "d_m", "psi_deg")] for r in rows])
    assert len(x) > 4000 and np.isfinite(x).all()
    fixes = _fixes()
    datum = geodesy.Datum(*s["datum"])
    n, e, _ = geodesy.geodetic_to_ned(fixes[:, 1], fixes[:, 2], fixes[:, 3], datum)
    keep = (fixes[:, 0] >= x[0, 0]) & (fixes[:, 0] <= x[-1, 0])
    assert keep.sum() > 950
    en = np.interp(fixes[keep, 0], x[:, 0], x[:, 1])
    ee = np.interp(fixes[keep, 0], x[:, 0], x[:, 2])
    dev = np.hypot(en - n[keep], ee - e[keep])
    assert np.sqrt(np.mean(dev**2)) < 1.8
    assert dev.max() < 6.0
    fix_len = np.hypot(np.diff(n), np.diff(e)).sum()
    est_len = np.hypot(np.diff(en), np.diff(ee)).sum()
    assert 350 < fix_len < 440 and abs(est_len / fix_len - 1.0) < 0.15
    assert s["truth"]["fix_follow_rms_m"] == pytest.approx(np.sqrt(np.mean(dev**2)), rel=0.05)


def test_real_bag_rejections_are_reported_and_inputs_copied(run):
    _, out = run
    s = json.loads((out / "summary.json").read_text())
    # The first fixes arrive before a velocity can be derived: refused and counted by reason.
    assert s["rejected"]["fix_waiting_for_velocity"] >= 1
    assert s["messages_read"] == {"imu": 11865, "fix": 989}
    used = s["messages_used"]  # the messages the pipeline accepted; the velocity derived from the fixes apart
    assert used == {"fix": 989, "imu": 11865} and 900 < s["velocity_from_fixes"] <= 989
    assert s["velocity_from_fixes_distrusted"] == 0  # no velocity topic: silent, never judged wrong
    with BagReader(out / "bag") as r:
        counts = {t: i.count for t, i in r.topics.items()}
    assert counts["/fix"] == 989 and counts["/imu/data"] == 11865
    assert counts["/husky_velocity_controller/odom"] == 3952  # ROS 1 Odometry re-serialised as CDR
    assert counts["/shepf/pose"] == s["estimates"]


def test_the_summary_says_why_the_velocity_came_from_the_fixes(run):
    """The robot bag has no velocity topic: every derived velocity is for a silence. With 7 of
    10 derived for a distrusted input (as on the Toulouse flight), the line gives both counts."""
    from shepf_ros.io.replay.outputs import format_summary

    _, out = run
    s = json.loads((out / "summary.json").read_text())
    n = s["velocity_from_fixes"]
    line, = [ln for ln in format_summary(s).splitlines() if ln.startswith("  velocity derived")]
    assert line.endswith(f"at {n} fixes ({n} with no velocity sample for 3 s)"), line
    line, = [ln for ln in format_summary(dict(s, velocity_from_fixes=10, velocity_from_fixes_distrusted=7)
                                         ).splitlines() if ln.startswith("  velocity derived")]
    assert line.endswith("at 10 fixes (3 with no velocity sample for 3 s; 7 with the velocity input "
                         "distrusted: it disagrees with the fixes)"), line
