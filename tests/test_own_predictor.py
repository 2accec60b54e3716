"""Bring your own predictor: experiments/own_predictor.py runs in citsim run, bench and eval from outside the repo."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from citsim.app.cli import main
from citsim.predictors.base import check_prediction
from envs.scenarios import builtin
from envs.world import World

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = "experiments.own_predictor:ConstantAcceleration"
BROKEN = '''
import numpy as np
from citsim.predictors.base import ConstantVelocity


class NanPredictor(ConstantVelocity):
    name = "nan_predictor"

    def predict(self, scene, plans, targets=None, *, min_mode_prob=0.0):
        p = super().predict(scene, plans, targets, min_mode_prob=min_mode_prob)
        return type(p)(p.targets, np.full_like(p.mean, np.nan), p.sigma, p.rho, p.mode_prob)


def not_a_predictor():
    return object()
'''


def citsim(*args: str, cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([sys.executable, "-m", "citsim", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def short_scenario(folder: Path) -> Path:
    path = folder / "merge_short.toml"
    path.write_text('base = "merge"\nduration_s = 4.0\n')
    return path


@pytest.fixture
def repo_on_path(monkeypatch):
    """The example is importable as a user's module would be: its folder's parent on the path."""
    monkeypatch.syspath_prepend(str(ROOT))


def test_the_example_keeps_its_acceleration_and_never_reverses(repo_on_path):
    from experiments.own_predictor import ConstantAcceleration

    scene = World(builtin("merge"), 0).scene()
    predictor = ConstantAcceleration()
    plans = np.zeros((3, 5, 2))
    targets = np.arange(1, scene.num_agents)
    prediction = predictor.predict(scene, plans, targets)
    check_prediction(prediction, 3, targets)
    path = predictor.paths(scene, targets)
    heading = np.sign(scene.current[targets, 2])[:, None]
    assert np.all(np.diff(path[..., 0], axis=1) * heading >= -1e-6)  # moves forward or stands


def test_own_predictor_drives_citsim_run_from_outside_the_repo(tmp_path):
    scenario = short_scenario(tmp_path)
    done = citsim("run", "--scenario", str(scenario), "--predictor", EXAMPLE, "--no-record", "--out", "out",
                  cwd=tmp_path, pythonpath=ROOT)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["planner"] == EXAMPLE and summary["episodes"][0]["termination"] == "time_limit"
    labelled = citsim("run", "--scenario", str(scenario), "--predictor", EXAMPLE, "--label", "ca", "--no-record",
                      "--out", "labelled", cwd=tmp_path, pythonpath=ROOT)
    assert labelled.returncode == 0, labelled.stderr
    assert json.loads((tmp_path / "labelled" / "summary.json").read_text())["planner"] == "ca"


def test_own_predictor_runs_in_bench_beside_a_table_planner(tmp_path):
    scenario = short_scenario(tmp_path)
    done = citsim("bench", "--scenarios", str(scenario), "--planners", f"cv,ca={EXAMPLE}", "--episodes", "1",
                  "--workers", "1", "--no-recordings", "--out", "bench", cwd=tmp_path, pythonpath=ROOT)
    assert done.returncode == 0, done.stderr
    rows = [json.loads(line) for line in (tmp_path / "bench" / "results.jsonl").read_text().splitlines()]
    assert sorted(r["planner"] for r in rows) == ["ca", "cv"]


@pytest.fixture
def broken_module(tmp_path, monkeypatch):
    (tmp_path / "broken.py").write_text(BROKEN)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop("broken", None)


def test_a_predictor_that_breaks_the_contract_fails_its_episode_with_a_message(broken_module):
    scenario = short_scenario(broken_module)
    assert main(["run", "--scenario", str(scenario), "--predictor", "broken:NanPredictor", "--no-record",
                 "--out", "out"]) == 0
    episode = json.loads((broken_module / "out" / "summary.json").read_text())["episodes"][0]
    assert episode["termination"] == "predictor_error" and not episode["success"]
    assert "nan_predictor" in episode["error"] and "mean contains NaN" in episode["error"]
    main(["bench", "--scenarios", str(scenario), "--planners", "nan=broken:NanPredictor", "--episodes", "1",
          "--workers", "1", "--no-recordings", "--out", "bench"])
    row = json.loads((broken_module / "bench" / "results.jsonl").read_text())
    assert row["termination"] == "predictor_error" and row["score"] == 0.0  # a result row, never dropped


def test_something_that_is_not_a_predictor_is_refused_by_name(broken_module, capsys):
    assert main(["run", "--predictor", "broken:not_a_predictor", "--no-record", "--out", "out"]) == 2
    assert "not a subclass of citsim.predictors.base.Predictor" in capsys.readouterr().err
    assert main(["run", "--predictor", "nowhere:Thing", "--no-record", "--out", "out"]) == 2
    assert "cannot import module 'nowhere'" in capsys.readouterr().err


def test_own_predictor_is_evaluated_open_loop(tmp_path, capsys, repo_on_path):
    from citsim.training.synthetic import synthetic_samples
    from envs.dataset import DatasetWriter, sample_fields

    data = tmp_path / "data.citsim"
    with DatasetWriter(data, sample_fields(8)) as writer:
        writer.append(synthetic_samples(8, seed=0))
    assert main(["eval", "--predictor", EXAMPLE, "--data", str(data), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["model"] == EXAMPLE and len(result["rmse_m"]) == 5 and np.isfinite(result["rmse_m"]).all()
