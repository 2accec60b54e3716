"""The scorer's mode count m, and ``experiments/mode_counts.py``, which measures it in closed loop."""

from pathlib import Path

import numpy as np

from citsim.predictors.base import NUM_MODES, Prediction
from planners.scoring import MODE_MIN_PROB, kept_modes, top_modes

ROOT = Path(__file__).resolve().parent.parent


def probabilities(rows: list[list[float]]) -> np.ndarray:
    prob = np.asarray(rows, np.float64)[None]
    return prob / prob.sum(-1, keepdims=True)


def test_m_is_the_most_modes_a_row_holds_rounded_up_to_a_bucket():
    one = [1, 0, 0, 0, 0, 0]
    assert kept_modes(probabilities([one, one])) == 1
    assert kept_modes(probabilities([one, [1, 0.5, 0, 0, 0, 0]])) == 3
    assert kept_modes(probabilities([one, [1, 1, 1, 1e-4, 0, 0]])) == 3
    assert kept_modes(probabilities([one, [1, 1, 1, 4 * MODE_MIN_PROB, 0, 0]])) == NUM_MODES
    assert kept_modes(np.zeros((9, 0, NUM_MODES))) == 1


def test_top_modes_keeps_m_modes_of_every_row():
    prob = probabilities([[1, 0, 0, 0, 0, 0], [0.1, 0.2, 1, 0, 0, 0]])
    mean = np.arange(prob.size * 50, dtype=np.float64).reshape(1, 2, NUM_MODES, 25, 2)
    kept, kept_mean, _ = top_modes(Prediction(np.arange(1, 3), mean, mean + 1, np.zeros(mean.shape[:-1]), prob))
    assert kept.shape == (1, 2, 3)
    np.testing.assert_array_equal(kept_mean[0, 1], mean[0, 1, [2, 1, 0]])


def test_the_measurement_counts_what_the_network_answered(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "experiments"))
    from mode_counts import closed_loop_counts, decoder_share

    share = decoder_share("cit", repeats=1)
    assert share["decoder_rows"] == 9 * 20 and 0 < share["time_share"] < 1 and 0 < share["flop_share"] < 1
    counts = closed_loop_counts("cit", ["lane_drop"], seeds=1)
    assert counts["network_cycles"] == counts["episodes"][0]["network_cycles"] > 0
    assert sum(counts["m"].values()) == counts["network_cycles"] and set(counts["m"]) <= {1, 3, NUM_MODES}
    assert 1 / NUM_MODES <= counts["kept_share"] <= 1
