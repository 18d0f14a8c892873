"""Semantic sanity of Stage I on four registry robots of different shapes (Anny template -> robot).

Small N (512) and a short schedule (100 steps at lr 3e-3) keep it at about 15-30 s a robot on the
loaded 2-core machine, hence ``slow``. Bounds (looser than the 95 % of the full-size report because
of the small N):

* ``semantic`` (quality report): at least 90 % of the left / right hand points on the joints beyond
  that arm's elbow, of each foot's points beyond that leg's knee, of the head points on the head
  chain (or the chest link when the robot has no head joint);
* coverage >= 0.85 and height-normalised Chamfer <= 0.013: the untrained template (canonical
  alignment and closest-point snapping only) has coverage 0.63 / 0.80 and Chamfer 0.021 / 0.016 on
  G1 / GR1T2 (and passes the semantic check already), so these bounds are what fails when training
  does not work;
* no link with more than 2 % of the surface area without points;
* feet beyond the ankle (``semantic_distal``) >= 0.75: the default proportional alignment gives
  0.78-0.94 here, the plain pelvis centring 0.61-0.75 (0.61 / 0.69 on Talos), which fails.
"""

import numpy as np
import pytest

from umr_pin.correspondence import TrainSettings, build_correspondence
from umr_pin.correspondence.build import robot_pelvis
from umr_pin.errors import InputError

SETTINGS = TrainSettings(num_points=512, steps=100, lr=3e-3)
MIN_SHARE = 0.90
MIN_COVERAGE = 0.85
MAX_CHAMFER = 0.013
MIN_DISTAL_FOOT = 0.75


@pytest.fixture(scope="module")
def anny():
    from umr_pin.sources.anny_body import AnnyBody

    try:
        return AnnyBody.load()
    except InputError as exc:
        pytest.skip(str(exc))


@pytest.mark.slow
@pytest.mark.parametrize("robot_id", ["g1", "talos", "icub", "gr1t2"])
def test_semantic_sanity(robot_id, anny, tmp_path):
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.segments import INDEX

    robot = RobotModel.load(robot_id)
    c = build_correspondence(robot, anny, SETTINGS, cache_dir=tmp_path, progress=False)
    q = c.quality
    assert set(q["semantic"]) == {"leftHand", "rightHand", "leftFoot", "rightFoot", "head"}
    for seg, share in q["semantic"].items():
        assert share is not None and share >= MIN_SHARE, (robot_id, seg, q["semantic"])
    assert q["coverage"] >= MIN_COVERAGE, (robot_id, q["coverage"])
    assert q["chamfer"] <= MAX_CHAMFER, (robot_id, q["chamfer"])
    assert q["uncovered_links"] == [], (robot_id, q["uncovered_links"])
    for foot in ("leftFoot", "rightFoot"):
        assert q["semantic_distal"][foot] >= MIN_DISTAL_FOOT, (robot_id, q["semantic_distal"])
    # Left stays left: human points of the left side land left (+y) of the robot's pelvis at the T-pose.
    mid = robot_pelvis(robot)[1][1]
    left = np.isin(c.segments, [i for s, i in INDEX.items() if s.startswith("left")])
    right = np.isin(c.segments, [i for s, i in INDEX.items() if s.startswith("right")])
    assert np.mean(c.robot_points[left, 1] > mid) > 0.95 and np.mean(c.robot_points[right, 1] < mid) > 0.95
