"""Maneuver labels as CS-LSTM and PiP define them, for simulated and recorded tracks alike.

Lateral: a lane change within 4 s before or after the current frame, by
lane number (numbers grow towards the right-hand lanes). Longitudinal:
"brake" when the mean speed over the next 5 s is below 0.8 times the mean
speed over the last 3 s.
"""

from __future__ import annotations

import numpy as np

from envs.dataset import LATERAL_MANEUVERS, LONGITUDINAL_MANEUVERS

LANE_CHANGE_WINDOW_S = 4.0
BRAKE_RATIO = 0.8
PAST_S = 3.0
FUTURE_S = 5.0

KEEP, LEFT, RIGHT = (LATERAL_MANEUVERS.index(m) for m in ("keep", "left", "right"))
NORMAL, BRAKE = (LONGITUDINAL_MANEUVERS.index(m) for m in ("normal", "brake"))


def _value_at(track: np.ndarray, valid: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """track[a, frame[a]], with frame clamped into each row's valid span."""
    rows = np.arange(track.shape[0])
    first = np.where(valid.any(1), np.argmax(valid, axis=1), 0)
    last = np.where(valid.any(1), track.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1), 0)
    clamped = np.clip(frame, first, last)
    return track[rows, clamped]


def maneuver_labels(lane: np.ndarray, speed: np.ndarray, valid: np.ndarray, t: int, hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Lateral and longitudinal maneuver indices (A,) at frame ``t`` of tracks (A, T) sampled at ``hz``.

    ``valid`` marks the frames where each track exists; windows are cut to
    them (as CS-LSTM does at the ends of a track).
    """
    window = int(round(LANE_CHANGE_WINDOW_S * hz))
    n = lane.shape[0]
    now = lane[:, t]
    after = _value_at(lane, valid, np.full(n, t + window))
    before = _value_at(lane, valid, np.full(n, t - window))
    lateral = np.full(n, KEEP, np.int8)
    lateral[(after < now) | (now < before)] = LEFT
    lateral[(after > now) | (now > before)] = RIGHT

    past = int(round(PAST_S * hz))
    future = int(round(FUTURE_S * hz))
    frames = np.arange(lane.shape[1])
    past_sel = (frames >= t - past) & (frames <= t)
    future_sel = (frames > t) & (frames <= t + future)
    past_w = valid & past_sel
    future_w = valid & future_sel
    past_mean = (speed * past_w).sum(1) / np.maximum(past_w.sum(1), 1)
    future_mean = (speed * future_w).sum(1) / np.maximum(future_w.sum(1), 1)
    longitudinal = np.where(future_w.any(1) & (future_mean < BRAKE_RATIO * past_mean), BRAKE, NORMAL).astype(np.int8)
    return lateral, longitudinal
