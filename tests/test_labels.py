import numpy as np

from envs.labels import BRAKE, KEEP, LEFT, NORMAL, RIGHT, maneuver_labels

HZ = 5


def test_lane_change_labels_within_four_seconds():
    frames = 60
    lane = np.ones((3, frames), np.int8)
    lane[0, 35:] = 2  # changes right 3 s after frame 20
    lane[1, 5:] = 0  # changed left 3 s before frame 20
    lane[2, 50:] = 2  # changes right 6 s after: outside the window
    speed = np.full((3, frames), 25.0)
    valid = np.ones((3, frames), bool)
    lateral, _ = maneuver_labels(lane, speed, valid, t=20, hz=HZ)
    assert lateral.tolist() == [RIGHT, LEFT, KEEP]


def test_braking_label():
    frames = 60
    t = 20
    speed = np.full((2, frames), 25.0)
    speed[0, t + 1:] = 15.0  # future mean 15 < 0.8 * 25
    speed[1, t + 1:] = 21.0  # 21 > 20: not braking
    lane = np.zeros((2, frames), np.int8)
    _, longitudinal = maneuver_labels(lane, speed, np.ones((2, frames), bool), t=t, hz=HZ)
    assert longitudinal.tolist() == [BRAKE, NORMAL]


def test_windows_are_cut_to_valid_frames():
    lane = np.zeros((1, 40), np.int8)
    lane[0, 30:] = 1  # a change that happens only in invalid frames
    valid = np.ones((1, 40), bool)
    valid[0, 25:] = False
    lateral, _ = maneuver_labels(lane, np.full((1, 40), 20.0), valid, t=20, hz=HZ)
    assert lateral[0] == KEEP
