"""experiments/predictors.py's difference tables: CiT minus each baseline with paired bootstrap intervals."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import experiments.predictors as predictors
from citsim.training.synthetic import synthetic_samples
from envs.dataset import DatasetWriter, sample_fields


def evaluation(model: str, rmse_per_episode: list[float], nll_per_target: float, scenario: str = "merge") -> dict:
    """An eval result with one target per episode, whose error is the same at every horizon."""
    n = len(rmse_per_episode)
    return {"model": model, "plan": "rough", "scenario": scenario, "held_out": False,
            "per_episode": {"source": [0] * n, "episode_seed": list(range(3000, 3000 + n)), "targets": [1] * n,
                            "sq_error_m2": [[e ** 2] * 5 for e in rmse_per_episode],
                            "nll_sum": [[nll_per_target] * 5] * n}}


def test_difference_tables_call_a_difference_whose_interval_holds_zero_a_tie():
    results = [evaluation("cv", [3.0, 4.0, 5.0, 4.0], 3.0), evaluation("cslstm", [2.0, 2.5, 4.0, 2.5], 2.0),
               evaluation("pip", [1.0, 3.2, 2.8, 3.0], 2.0), evaluation("cit", [2.0, 3.0, 3.0, 3.0], 1.0),
               {**evaluation("cit", [9.0] * 4, 0.0), "plan": "full"}]
    per_horizon, average = predictors.difference_tables(results).split("\n\n")
    rows = {line.split(" | ")[1]: line for line in per_horizon.splitlines()[2:]}
    assert set(rows) == {"cit - cv", "cit - cslstm"}
    # better in every episode: the interval lies below 0
    assert " tie" not in rows["cit - cv"] and rows["cit - cv"].count(" [-") == 5
    assert "tie" in rows["cit - cslstm"]  # better in two episodes, worse in one
    pip = average.splitlines()[2]
    assert pip.startswith("| merge | cit - pip | ") and pip.count("tie") == 1  # RMSE ties, NLL does not
    assert "| -1.00 [-1.00, -1.00] |" in pip  # NLL 1 against 2 in every episode


def test_model_table_pools_lane_changes_over_scenarios_and_averages_their_rmse():
    def result(model, scenario, rmse, confusion):
        return {"model": model, "plan": "rough", "scenario": scenario, "rmse_m": [rmse] * 5, "nll": [1.0] * 5,
                "lateral_confusion": confusion}
    branched = {"cf_sensitivity_error_reactive_m": 1.5, "cf_true_difference_reactive_m": 3.0}
    results = [{**result("cit", "merge", 2.0, [[90, 0, 0], [1, 3, 0], [0, 0, 0]]), **branched},
               result("cit", "highway", 4.0, [[80, 5, 0], [0, 0, 0], [2, 0, 2]]),
               {**result("cit", "merge", 9.0, [[0, 0, 0]] * 3), "plan": "full"}]
    row = predictors.model_table(results).splitlines()[2]
    assert row.startswith("| cit | 2.00 / 1.00 | 4.00 / 1.00 | 3.00 | 0.62 (5 of 8) | 1.50 (3.00) |")
    assert row.endswith("| 0.50 (0.50) |")  # the sensitivity relative to the true difference, where there are branches


@pytest.mark.slow
def test_eval_and_table_steps_run_end_to_end(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(predictors, "DATA", tmp_path / "data")
    monkeypatch.setattr(predictors, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(predictors, "SCENARIOS", {"merge": ("merge", 0.0, 0, {"train": 1, "val": 0, "test": 1})})
    monkeypatch.setattr(predictors, "SHIPPED", ("cit", "pip", "cslstm"))
    (tmp_path / "data").mkdir()
    for split, seed in (("train", 1000), ("test", 3000)):
        d = synthetic_samples(6, seed=seed, max_agents=6)
        d["episode_seed"][:] = seed + np.arange(6) // 2
        with DatasetWriter(predictors.data_file(split, "merge"), sample_fields(6)) as w:
            w.append(d)
    for step in ("eval", "table"):
        monkeypatch.setattr(sys, "argv", ["predictors.py", step, "--split", "test", "--shipped", "--plans", "rough"])
        assert predictors.main() == 0
    table = capsys.readouterr().out
    for row in ("| merge | cit - cv | ", "| merge | cit - cslstm | ", "| merge | cit - pip | "):
        assert row in table
    results = json.loads((tmp_path / "results" / "predictors_test_shipped.json").read_text())
    assert [r["per_episode"]["episode_seed"] for r in results] == [[3000, 3001, 3002]] * 4
    assert "cit - pip" in (tmp_path / "results" / "predictors_test_shipped.md").read_text()


def test_selection_only_sets_are_collected_apart_and_kept_out_of_early_stopping(monkeypatch):
    calls = []
    monkeypatch.setattr(predictors, "collect_file", lambda out, scenario, episodes, seed, *rest: calls.append(
        (out.name, episodes, seed)))
    predictors.collect(["val", "train"])
    assert ("val_highway_slow_20.citsim", 20, 2100) in calls and ("val_highway_slow.citsim", 2, 2000) in calls
    assert ("train_more_highway_slow.citsim", 30, 1600) in calls
    assert "highway_slow_20" in predictors.scenarios("val")
    early_stopping = [p.rsplit("/", 1)[-1] for p in predictors.files("val")]
    assert "val_highway_slow.citsim" in early_stopping and "val_highway_slow_20.citsim" not in early_stopping
    assert predictors.training_files("cit")[-1].endswith("train_more_highway_slow.citsim")
    assert not any("train_more" in p for p in predictors.training_files("pip"))
