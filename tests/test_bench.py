"""citsim bench: suites, the results file, resuming, failures (idm episodes, so no planner weights needed)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from citsim.app.bench import execute
from citsim.app.bench.benchmark import comparable, run_suite
from citsim.app.bench.results import (REJECTED_NAME, RESULTS_NAME, RESULTS_SCHEMA_VERSION, ResultsError, ResultsFile,
                                       encode)
from citsim.app.bench.suite import Suite, SuiteError, load_suite
from citsim.app.cli import main as cli

SUITES = Path(__file__).resolve().parents[1] / "experiments" / "suites"


def tiny(**changes) -> Suite:
    values = dict(name="tiny", scenarios=("merge",), planners=("idm",), episodes=2, seed=3, workers=1,
                  record_worst=False)
    return Suite(**{**values, **changes})


def lines(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / RESULTS_NAME).read_text().splitlines()]


def test_every_planner_meets_the_same_seeds():
    jobs = tiny(scenarios=("merge", "exit"), planners=("cv", "idm", "oracle"), traffic=("reactive", "replay")).jobs()
    assert len(jobs) == 2 * 2 * 2 * 3 and len({j["key"] for j in jobs}) == len(jobs)
    seeds = {}
    for job in jobs:
        seeds.setdefault(job["planner"], set()).add((job["scenario"]["name"], job["traffic"], job["seed"]))
    assert seeds["cv"] == seeds["idm"] == seeds["oracle"]


def test_shipped_suites_load():
    quick, full = (load_suite(SUITES / f"{name}.toml") for name in ("quick", "full"))
    assert set(full.planners) == {"cit", "pip", "cslstm", "cv", "idm", "oracle"}
    assert set(quick.planners) == set(full.planners) - {"oracle"}
    for suite in (quick, full):
        assert set(suite.traffic) == {"reactive", "replay"} and set(suite.scenarios) == {"merge", "highway", "exit"}
    assert set(quick.jobs()[i]["key"] for i in range(4)) < set(j["key"] for j in full.jobs())  # same seeds


@pytest.mark.parametrize("text, message", [
    ('scenarios = ["merge"]\nplanners = ["idm"]\nepisode = 3\n', "unknown key"),
    ('scenarios = ["merge"]\nplanners = ["idm", "mpc"]\n', "valid: cit, .*pip, cslstm, cv, idm, oracle"),
    ('scenarios = ["merge"]\nplanners = ["idm"]\ntraffic = "logged"\n', "valid: reactive, replay, both"),
    ('scenarios = ["mergee"]\nplanners = ["idm"]\n', "built-ins: merge, highway, exit"),
    ('planners = ["idm"]\n', "missing key 'scenarios'"),
    ('scenarios = ["merge"]\nplanners = ["idm"]\nepisodes = 0\n', "episodes must be a positive integer"),
])
def test_bad_suite_files_are_named(tmp_path, text, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SuiteError, match=message) as err:
        load_suite(path)
    assert str(path) in str(err.value)


def test_results_file_sets_torn_corrupt_and_duplicate_lines_aside(tmp_path):
    good = {"key": "a", "planner": "idm", "scenario": "merge", "scenario_digest": "d", "traffic": "reactive",
            "seed": 0, "score": 0.5, "schema_version": RESULTS_SCHEMA_VERSION, "provenance": {}}
    text = encode(good) + "{not json\n" + encode({"key": "b"}) + encode(good) + encode({**good, "key": "c"})[:20]
    (tmp_path / RESULTS_NAME).write_text(text)
    with ResultsFile(tmp_path) as results:
        found = results.open()
        assert list(found.rows) == ["a"]
        assert [r.line for r in found.rejected] == [2, 3, 4, 5]
        assert "incomplete last line" in found.rejected[-1].reason and "duplicate" in found.rejected[2].reason
        results.append({**good, "key": "d"})
    assert [r["key"] for r in lines(tmp_path)] == ["a", "d"]
    assert len((tmp_path / REJECTED_NAME).read_text().splitlines()) == 4


def test_one_writer_per_results_folder(tmp_path):
    with ResultsFile(tmp_path) as first:
        first.open()
        with pytest.raises(ResultsError, match="another citsim bench"):
            ResultsFile(tmp_path).open()


def test_rerun_resumes_and_reruns_a_torn_last_line(tmp_path):
    first = run_suite(tiny(), tmp_path, progress=False)
    assert first.ran == 2 and [r["seed"] for r in first.rows] == [3, 4]
    again = run_suite(tiny(), tmp_path, progress=False)
    assert (again.ran, again.resumed) == (0, 2)
    path = tmp_path / RESULTS_NAME
    data = path.read_bytes()
    path.write_bytes(data[: data.rindex(b"\n", 0, len(data) - 1) + 40])  # kill -9 in the middle of the last line
    resumed = run_suite(tiny(episodes=3), tmp_path, progress=False)
    assert (resumed.ran, resumed.resumed, resumed.rejected) == (2, 1, 1)
    keys = [r["key"] for r in lines(tmp_path)]
    assert len(keys) == len(set(keys)) == 3
    assert [comparable(r) for r in resumed.rows[:2]] == [comparable(r) for r in first.rows]


def test_a_failing_episode_is_reported_not_written(tmp_path, monkeypatch):
    def boom(job):
        if job["seed"] == 4:
            raise RuntimeError("planner exploded")
        return real(job)

    real = execute.run_job
    monkeypatch.setattr(execute, "run_job", boom)
    run = run_suite(tiny(), tmp_path, progress=False)
    assert run.ran == 1 and [k for k, _ in run.failures] == [tiny().jobs()[1]["key"]]
    assert "planner exploded" in run.failures[0][1]
    assert [r["seed"] for r in lines(tmp_path)] == [3]


def test_cli_rejects_unknown_planners_with_the_valid_names(capsys):
    assert cli(["bench", "--planners", "idm,mpc", "--out", "unused"]) == 2
    assert "pip, cslstm, cv, idm, oracle, oracle_marginal, LABEL=MODULE:NAME" in capsys.readouterr().err


def test_cli_runs_a_tiny_suite_and_prints_json(tmp_path, capsys):
    code = cli(["bench", "--scenarios", "merge", "--planners", "idm", "--episodes", "1", "--workers", "1",
                "--traffic", "replay", "--out", str(tmp_path), "--no-recordings", "--json"])
    assert code == 0
    document = json.loads(capsys.readouterr().out)
    (group,) = document["groups"]
    assert (group["scenario"], group["traffic"], group["planner"], group["episodes"]) == ("merge", "replay", "idm", 1)
    assert group["metrics"]["score"]["mean"] == lines(tmp_path)[0]["score"]
    assert (tmp_path / "report.html").is_file() and (tmp_path / "report.md").is_file()


def test_the_worst_episode_is_recorded_and_reproduced(tmp_path):
    assert cli(["bench", "--scenarios", "merge", "--planners", "idm", "--episodes", "2", "--workers", "1",
                "--out", str(tmp_path)]) == 0
    index = json.loads((tmp_path / "recordings" / "index.json").read_text())
    worst = min(lines(tmp_path), key=lambda r: r["score"])
    assert index["idm"]["key"] == worst["key"] and index["idm"]["reproduced"] is True
    recording = tmp_path / "recordings" / index["idm"]["file"]
    rerun = Path(sys.executable).with_name("rerun")
    if rerun.exists():
        subprocess.run([str(rerun), "rrd", "verify", str(recording)], check=True, stdin=subprocess.DEVNULL,
                       capture_output=True, timeout=60)
    else:
        assert recording.stat().st_size > 0
    assert f'href="recordings/{index["idm"]["file"]}"' in (tmp_path / "report.html").read_text()


def test_ray_missing_gives_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ValueError, match=r"pip install 'citsim\[ray\]'"):
        next(execute.run_jobs(tiny().jobs(), executor="ray"))


def test_a_row_with_nan_is_a_failed_episode_not_a_nan_in_the_report(tmp_path, monkeypatch):
    def nan_score(job):
        row = real(job)
        return {**row, "score": float("nan")} if job["seed"] == 4 else row

    real = execute.run_job
    monkeypatch.setattr(execute, "run_job", nan_score)
    run = run_suite(tiny(), tmp_path, progress=False)
    assert run.ran == 1 and "NaN or infinite values in ['score']" in run.failures[0][1]
    assert [r["seed"] for r in lines(tmp_path)] == [3]


def test_rows_of_other_code_are_kept_but_not_mixed(tmp_path, monkeypatch, capsys):
    from citsim.app.bench import results

    run_suite(tiny(), tmp_path, progress=False)
    monkeypatch.setattr(results, "code_version", lambda: "0.0.0+other")
    again = run_suite(tiny(), tmp_path, log=sys.stderr, progress=False)
    assert (again.ran, again.resumed) == (2, 0)
    assert "2 rows in" in capsys.readouterr().err
    assert len(lines(tmp_path)) == 4 and {r["provenance"]["code_version"] for r in again.rows} == {"0.0.0+other"}


def test_job_keys_carry_the_schema_version():
    assert all(job["key"].startswith(f"v{RESULTS_SCHEMA_VERSION}/") for job in tiny().jobs())


def test_same_episodes_names_a_changed_outcome_and_ignores_the_machine(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "experiments"))
    from same_episodes import main

    row = {"key": "v2/merge@d/reactive/cv/1/p0", "scenario": "merge", "scenario_digest": "d", "traffic": "reactive",
           "planner": "cv", "seed": 1, "score": 0.5, "schema_version": RESULTS_SCHEMA_VERSION, "wall_s": 1.0,
           "provenance": {"code_version": "a"}}
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / RESULTS_NAME).write_text(json.dumps(row) + "\n")
    (b / RESULTS_NAME).write_text(json.dumps(row | {"wall_s": 2.0, "provenance": {"code_version": "b"}}) + "\n")
    assert main([str(a), str(b)]) == 0
    (b / RESULTS_NAME).write_text(json.dumps(row | {"score": 0.25}) + "\n")
    assert main([str(a), str(b)]) == 1
    (b / RESULTS_NAME).write_text("not json\n")
    with pytest.raises(SystemExit, match=f"{RESULTS_NAME}: line 1: not valid JSON"):
        main([str(a), str(b)])
