"""Regenerate the prediction data, train the predictors, evaluate them (validation to select, test to report).

    .venv/bin/python experiments/predictors.py collect
    .venv/bin/python experiments/predictors.py train --models cit pip cslstm
    .venv/bin/python experiments/predictors.py eval --split val --models cit cit_paper_grid ...
    .venv/bin/python experiments/predictors.py eval --split test --models cit pip cslstm   # once per reported model
    .venv/bin/python experiments/predictors.py eval --split test --shipped                 # citsim/weights/*
    .venv/bin/python experiments/predictors.py table --split test                          # the README's tables
    .venv/bin/python experiments/predictors.py table --split val --tag variants --by-model # the variants' comparison
    .venv/bin/python experiments/predictors.py ship --models cit pip cslstm cit_v5         # runs -> citsim/weights

Steps (each skips outputs that exist; training resumes unfinished runs):

1. ``collect``: ``citsim collect`` the train / validation / test sets (seeds 1000+, 2000+, 3000+;
   counterfactual branches every 2 s, 3 on the merges, 1 elsewhere, where they cost most of the
   simulation; half of the branches follow one of the planner's own candidates, the others a random
   plan) into data/: the built-in merge, highway, exit and merge_interactive, and the training
   variants of ``experiments/scenarios/variants`` (3.5-3.75 m lanes, heterogeneous drivers, 0.1 m
   position noise on histories; eager lane changers for lane-change labels; slow stop-and-go traffic at
   2-20 m/s). The held-out regime (congested stop-and-go traffic at 0.5-15 m/s, denser, on 3.6 m lanes)
   is collected for the test split only: no model trains or selects on it, it measures transfer. The
   slow traffic has a second, larger validation set (``SELECTION_ONLY``: 20 episodes, seeds 2100+) that
   selection reads and early stopping does not.
   With the training split come on-policy files (``ON_POLICY``: the interactive scenarios with a
   planner driving every ego), which only the models of ``ON_POLICY_MODELS`` train on, and the extra
   episodes of ``MORE_DATA`` (more of a training regime, seeds of their own) for the models named there.
2. ``train``: ``citsim train`` each model's experiments/configs/NAME.toml into runs/predictors/NAME on
   the training files, early-stopping on the validation files.
3. ``eval``: ``citsim eval`` every model on each scenario's file of one split, with the full and the
   rough (coarse-candidate) plan, crashed samples excluded; lateral_ce_prior from the training files.
   Selection uses ``--split val`` only; the test split is read once per reported model. Results go
   to experiments/results/predictors_{split}[_shipped][_TAG].json and .md.
4. ``table``: the README's compact tables (rough plans) from those results, and CiT's differences to
   cv and CS-LSTM (RMSE per horizon) and to PiP (average RMSE and NLL) per scenario with paired
   bootstrap 95 % intervals over the episodes (``docs/open_loop_metrics.md``); "tie" where one holds 0.
5. ``ship``: copy trained runs into citsim/weights/NAME with their test figures (``eval.json``, from
   ``eval --split test``) and the record of the data they were trained, selected and tested on
   (``data.json``: each file's collection metadata).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from citsim.open_loop_metrics import HORIZONS_S, difference_cell, markdown_table, paired_bootstrap  # noqa: E402
from citsim.training.config import load_config  # noqa: E402
from envs.dataset import DatasetReader  # noqa: E402

CITSIM = [sys.executable, "-m", "citsim"]
DATA = ROOT / "data"
RUNS = ROOT / "runs" / "predictors"
RESULTS = ROOT / "experiments" / "results"
WEIGHTS = ROOT / "citsim" / "weights"
VARIANTS = ROOT / "experiments" / "scenarios" / "variants"
SPLITS = {"train": 1000, "val": 2000, "test": 3000}  # first episode seed
NOISE_M = 0.1  # history position noise of the variant sets
CANDIDATE_SHARE = 0.5  # share of the counterfactual branches that follow one of the planner's candidates
# scenario -> (scenario argument, history noise in m, counterfactual branches, episodes per split);
# a split of 0 episodes is not collected. Sized for this shared 2-core machine; the test sets hold at least
# 10 episodes each, as the paired bootstrap resamples episodes.
SCENARIOS = {
    "merge": ("merge", 0.0, 3, {"train": 24, "val": 4, "test": 20}),
    "highway": ("highway", 0.0, 1, {"train": 6, "val": 2, "test": 12}),
    "exit": ("exit", 0.0, 1, {"train": 6, "val": 2, "test": 12}),
    "merge_interactive": ("merge_interactive", 0.0, 3, {"train": 30, "val": 2, "test": 10}),
    "lane_drop": ("lane_drop", 0.0, 3, {"train": 25, "val": 2, "test": 10}),
    "exit_interactive": ("exit_interactive", 0.0, 3, {"train": 60, "val": 2, "test": 10}),
    "merge_narrow": (str(VARIANTS / "merge_narrow.toml"), NOISE_M, 3, {"train": 8, "val": 2, "test": 0}),
    "highway_narrow": (str(VARIANTS / "highway_narrow.toml"), NOISE_M, 1, {"train": 4, "val": 0, "test": 0}),
    "highway_weaving": (str(VARIANTS / "highway_weaving.toml"), NOISE_M, 0, {"train": 24, "val": 4, "test": 12}),
    "highway_slow": (str(VARIANTS / "highway_slow.toml"), NOISE_M, 1, {"train": 10, "val": 2, "test": 0}),
    "highway_congested": (str(VARIANTS / "highway_congested.toml"), NOISE_M, 0, {"train": 0, "val": 0, "test": 12}),
    "highway_slow_20": (str(VARIANTS / "highway_slow.toml"), NOISE_M, 1, {"train": 0, "val": 20, "test": 0}),
}
HELD_OUT = ("highway_congested",)
# Selection-only sets: evaluated with their split, not used for early stopping (the models were trained without
# them), first seed offset from the split's so that they share no episode with the split's own set of the regime.
SELECTION_ONLY = {"highway_slow_20": 100}
# On-policy training files: the interactive scenarios with every ego driven by a planner (no reference
# episodes), so that branches start where that planner waits, leans and merges; seeds of their own.
# ON_POLICY_MODELS: the models that train on them, and the planner whose files each adds.
ON_POLICY = {"merge_interactive": 20, "lane_drop": 15, "exit_interactive": 30}
ON_POLICY_SEED = 1500
ON_POLICY_MODELS = {"cit_onpolicy": "cv", "cit_onpolicy_cit": "cit"}
# MORE_DATA: models that train on more episodes of a training regime: model -> {scenario: (episodes, first seed)}
SLOW_MORE = {"highway_slow": (30, 1600)}
MORE_DATA = {"cit": SLOW_MORE, "cit_slowdata": SLOW_MORE, "cit_flow_slowdata": SLOW_MORE}
SHIPPED = ("cit", "cit_v5", "pip", "cslstm")
# the goals: cit against each of these at every horizon (RMSE), and on average (RMSE, NLL)
PER_HORIZON_BASELINES = ("cv", "cslstm")
AVERAGE_BASELINES = ("pip",)


def data_file(split: str, scenario: str) -> Path:
    return DATA / f"{split}_{scenario}.citsim"


def scenarios(split: str) -> list[str]:
    return [name for name, (*_, episodes) in SCENARIOS.items() if episodes[split]]


def files(split: str) -> list[str]:
    """The split's files that models train and early-stop on (the held-out and selection-only sets excluded)."""
    return [str(data_file(split, s)) for s in scenarios(split) if s not in HELD_OUT and s not in SELECTION_ONLY]


def on_policy_file(scenario: str, planner: str) -> Path:
    return DATA / f"train_onpolicy_{planner}_{scenario}.citsim"


def more_data_file(scenario: str) -> Path:
    return DATA / f"train_more_{scenario}.citsim"


def training_files(model: str) -> list[str]:
    """The files ``model`` trains on: the training split's, the on-policy files for ON_POLICY_MODELS and the
    extra episodes for MORE_DATA."""
    planner = ON_POLICY_MODELS.get(model)
    extra = [str(on_policy_file(s, planner)) for s in ON_POLICY] if planner else []
    return files("train") + extra + [str(more_data_file(s)) for s in MORE_DATA.get(model, {})]


def collect(splits) -> None:
    for split in splits:
        for name in scenarios(split):
            scenario, noise, counterfactual, episodes = SCENARIOS[name]
            collect_file(data_file(split, name), scenario, episodes[split], SPLITS[split] + SELECTION_ONLY.get(name, 0),
                         counterfactual, noise)
    if "train" in splits:
        for planner in sorted(set(ON_POLICY_MODELS.values())):
            for name, episodes in ON_POLICY.items():
                scenario, noise, counterfactual, _ = SCENARIOS[name]
                collect_file(on_policy_file(name, planner), scenario, episodes, ON_POLICY_SEED, counterfactual,
                             noise, ["--ego-planner", planner, "--reference-share", "0"])
        for name, (episodes, seed) in sorted({k: v for more in MORE_DATA.values() for k, v in more.items()}.items()):
            scenario, noise, counterfactual, _ = SCENARIOS[name]
            collect_file(more_data_file(name), scenario, episodes, seed, counterfactual, noise)


def collect_file(out: Path, scenario: str, episodes: int, seed: int, counterfactual: int, noise: float,
                 extra: list[str] = ()) -> None:
    """``citsim collect`` one file, unless it exists."""
    if out.exists():
        return
    subprocess.run(CITSIM + ["collect", "--scenario", scenario, "--episodes", str(episodes), "--seed", str(seed),
                             "--counterfactual", str(counterfactual), "--candidate-share", str(CANDIDATE_SHARE),
                             "--history-noise-m", str(noise), "--workers", "1", "--out", str(out), "--json", *extra],
                   check=True, stdout=subprocess.DEVNULL)


def config_path(model: str) -> Path:
    return ROOT / "experiments" / "configs" / f"{model}.toml"


def train(model: str) -> None:
    subprocess.run(CITSIM + ["train", "--config", str(config_path(model)),
                             "--data", *training_files(model), "--val", *files("val"), "--out", str(RUNS / model)],
                   check=True)


def evaluate(model: str, checkpoint: Path | None, data: list[str], rough: bool) -> dict:
    """``citsim eval`` of one model (a run, shipped weights or "cv") on ``data``."""
    name = "cv" if checkpoint is None else json.loads((checkpoint / "config.json").read_text())["model"]
    cmd = CITSIM + ["eval", "--model", name, "--data", *data, "--prior-data", *files("train"), "--json"]
    if checkpoint is not None:
        cmd += ["--checkpoint", str(checkpoint)]
    if rough:
        cmd.append("--rough-plan")
    result = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    result["model"] = model
    return result


def checkpoint(model: str, shipped: bool) -> Path | None:
    if model == "cv":
        return None
    if shipped:
        return WEIGHTS / model
    load_config(config_path(model))  # a named run needs its config
    return RUNS / model


SHIPPED_FILES = ("model.safetensors", "config.json", "train_log.jsonl")


def ship(model: str, tag: str) -> None:
    """citsim/weights/MODEL from runs/predictors/MODEL, its test-split figures and its data's record."""
    stem = results_stem("test", False, tag)
    tested = [r for r in json.loads((RESULTS / f"{stem}.json").read_text()) if r["model"] == model]
    if not tested:
        raise SystemExit(f"ship: {model} has no results in {stem}.json; run `eval --split test --models {model}` first")
    out = WEIGHTS / model
    out.mkdir(parents=True, exist_ok=True)
    for name in SHIPPED_FILES:
        shutil.copyfile(RUNS / model / name, out / name)
    (out / "eval.json").write_text(json.dumps(tested, indent=2) + "\n")
    used = {split: training_files(model) if split == "train" else [str(data_file(split, s)) for s in scenarios(split)]
            for split in SPLITS}
    record = {split: [{"file": Path(f).name, "metadata": DatasetReader(f).metadata} for f in paths]
              for split, paths in used.items()}
    (out / "data.json").write_text(json.dumps(record, indent=2) + "\n")


def results_stem(split: str, shipped: bool, tag: str) -> str:
    return f"predictors_{split}" + ("_shipped" if shipped else "") + (f"_{tag}" if tag else "")


def _cell(value, fmt: str = "{:.2f}") -> str:
    return "-" if value is None else fmt.format(value)


def model_table(results: list[dict], plan: str = "rough") -> str:
    """One row per model: average RMSE / NLL per scenario, their mean, pooled lane-change recall, merge sensitivity."""
    rows = [r for r in results if r["plan"] == plan]
    scenario_names = list(dict.fromkeys(r["scenario"] for r in rows))
    by_key = {(r["scenario"], r["model"]): r for r in rows}
    lines = ["| model | " + " | ".join(f"{s} RMSE / NLL avg" for s in scenario_names)
             + " | mean RMSE avg | lane-change recall, pooled | merge sensitivity, reactive (true diff.) "
             "| sensitivity / true diff., mean over the scenarios with branches |",
             "|" + " --- |" * (len(scenario_names) + 5)]
    for model in dict.fromkeys(r["model"] for r in rows):
        cells = [by_key[(s, model)] for s in scenario_names]
        confusion = np.sum([np.asarray(r["lateral_confusion"]) for r in cells], axis=0)
        hits, changes = confusion[1, 1] + confusion[2, 2], confusion[1:].sum()
        merge = by_key.get(("merge", model), {})
        sens = (f"{_cell(merge.get('cf_sensitivity_error_reactive_m'))} "
                f"({_cell(merge.get('cf_true_difference_reactive_m'))})")
        ratios = [r["cf_sensitivity_error_reactive_m"] / r["cf_true_difference_reactive_m"] for r in cells
                  if r.get("cf_sensitivity_error_reactive_m") is not None]
        lines.append(f"| {model} | " + " | ".join(f"{sum(r['rmse_m']) / 5:.2f} / {sum(r['nll']) / 5:.2f}" for r in cells)
                     + f" | {np.mean([sum(r['rmse_m']) / 5 for r in cells]):.2f} | "
                     f"{hits / changes:.2f} ({int(hits)} of {int(changes)}) | {sens} "
                     f"| {_cell(np.mean(ratios) if ratios else None)} ({', '.join(f'{x:.2f}' for x in ratios)}) |")
    return "\n".join(lines)


def readme_table(results: list[dict], plan: str = "rough") -> str:
    """Per scenario and model: RMSE per horizon and on average, NLL on average, the lateral head, plan sensitivity."""
    head = ("| scenario | model | RMSE 1 s | 2 s | 3 s | 4 s | 5 s | RMSE avg | NLL avg | lane-change recall "
            "| lateral CE / prior | sensitivity, reactive (true diff.) |")
    lines = [head, "|" + " --- |" * 12]
    for r in (r for r in results if r["plan"] == plan):
        ce = f"{_cell(r['lateral_ce'])} / {_cell(r.get('lateral_ce_prior'))}"
        sens = (f"{_cell(r.get('cf_sensitivity_error_reactive_m'))} ({_cell(r.get('cf_true_difference_reactive_m'))})"
                if "cf_sensitivity_error_reactive_m" in r else "-")
        lines.append(f"| {r['scenario']} | {r['model']} | " + " | ".join(f"{v:.2f}" for v in r["rmse_m"])
                     + f" | {sum(r['rmse_m']) / 5:.2f} | {sum(r['nll']) / 5:.2f} | {_cell(r['lane_change_recall'])} "
                     f"| {ce} | {sens} |")
    return "\n".join(lines)


def difference_tables(results: list[dict], plan: str = "rough", model: str = "cit") -> str:
    """``model`` minus each baseline per scenario: "diff [95 % CI]" paired over episodes, "tie" where it holds 0.

    First RMSE at every horizon against PER_HORIZON_BASELINES, then average RMSE and NLL against
    AVERAGE_BASELINES (``citsim.open_loop_metrics.paired_bootstrap``); pairs not evaluated are left out.
    """
    by_scenario: dict[str, dict[str, dict]] = {}
    for r in results:
        if r["plan"] == plan:
            by_scenario.setdefault(r["scenario"], {})[r["model"]] = r
    per_horizon = ["| scenario | difference | " + " | ".join(f"RMSE {h:g} s" for h in HORIZONS_S) + " |",
                   "|" + " --- |" * (2 + len(HORIZONS_S))]
    average = ["| scenario | difference | RMSE avg | NLL avg |", "|" + " --- |" * 4]
    for scenario, models in by_scenario.items():
        if model not in models:
            continue
        name = scenario + (" (held out)" if models[model]["held_out"] else "")
        for base in (b for b in PER_HORIZON_BASELINES if b in models):
            d = paired_bootstrap(models[model], models[base])["rmse_m"]
            per_horizon.append(f"| {name} | {model} - {base} | "
                               + " | ".join(difference_cell(d, i) for i in range(len(HORIZONS_S))) + " |")
        for base in (b for b in AVERAGE_BASELINES if b in models):
            d = paired_bootstrap(models[model], models[base])
            average.append(f"| {name} | {model} - {base} | {difference_cell(d['rmse_avg_m'])} "
                           f"| {difference_cell(d['nll_avg'])} |")
    return "\n".join(per_horizon) + "\n\n" + "\n".join(average)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("step", choices=("collect", "train", "eval", "table", "ship"))
    parser.add_argument("--models", nargs="+", default=["cit", "pip", "cslstm"])
    parser.add_argument("--splits", nargs="+", choices=tuple(SPLITS), default=("test", "val", "train"),
                        help="collect: which splits (default: all; two processes may collect different splits)")
    parser.add_argument("--split", choices=("val", "test"), default="val",
                        help="eval: the split (default: val; select on val, report test once per model)")
    parser.add_argument("--shipped", action="store_true", help=f"eval: the shipped weights {', '.join(SHIPPED)}")
    parser.add_argument("--plans", choices=("both", "rough", "full"), default="both")
    parser.add_argument("--by-model", action="store_true",
                        help="table: one row per model over the split's scenarios (the variants' comparison)")
    parser.add_argument("--add", action="store_true",
                        help="eval: add these models to the split's existing results instead of starting them over "
                             "(a model read once on test is not read again for another one's sake)")
    parser.add_argument("--tag", default="", help="eval/table/ship: suffix of the results files (several evaluations of one split)")
    args = parser.parse_args()
    if args.step == "collect":
        collect(args.splits)
        return 0
    if args.step == "train":
        for model in args.models:
            train(model)
        return 0
    if args.step == "ship":
        for model in args.models:
            ship(model, args.tag)
        return 0
    stem = results_stem(args.split, args.shipped, args.tag)
    if args.step == "table":
        results = json.loads((RESULTS / f"{stem}.json").read_text())
        if args.by_model:
            print(model_table(results))
            return 0
        print(readme_table(results) + "\n", flush=True)
        if not all("per_episode" in r for r in results):
            sys.exit(f"{RESULTS / stem}.json: no per-episode sums (evaluated before they existed); run the eval "
                     f"step again for the difference tables")
        print(difference_tables(results))
        return 0
    models = ["cv", *(SHIPPED if args.shipped else args.models)]
    modes = {"both": (False, True), "rough": (True,), "full": (False,)}[args.plans]
    results, order = [], list(models)
    if args.add:  # keep the other models' rows of the split's results; these models' rows are replaced
        if not (RESULTS / f"{stem}.json").is_file():
            sys.exit(f"eval --add: {RESULTS / stem}.json does not exist yet; run the eval without --add first")
        models = models[1:]
        previous = json.loads((RESULTS / f"{stem}.json").read_text())
        order = [*dict.fromkeys(r["model"] for r in previous), *models]  # a re-read model keeps its place
        results = [r for r in previous if r["model"] not in models]
    for scenario in scenarios(args.split):
        for model in models:
            for rough in modes:
                r = evaluate(model, checkpoint(model, args.shipped), [str(data_file(args.split, scenario))], rough)
                results.append({**r, "scenario": scenario, "held_out": scenario in HELD_OUT})
                print(f"{args.split} {scenario} {model} {r['plan']}: RMSE 5 s {r['rmse_m'][-1]:.2f}", file=sys.stderr)
    model_order = {m: i for i, m in enumerate(dict.fromkeys(order))}
    results.sort(key=lambda r: (scenarios(args.split).index(r["scenario"]), model_order[r["model"]], r["plan"]))
    write_results(args.split, stem, results)
    return 0


def write_results(split: str, stem: str, results: list[dict]) -> None:
    """experiments/results/STEM.json (the rows) and STEM.md (per-scenario tables and CiT's differences)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{stem}.json").write_text(json.dumps(results, indent=2) + "\n")
    tables = [f"## {s}{' (held out of training)' if s in HELD_OUT else ''}\n\n"
              + markdown_table([r for r in results if r["scenario"] == s]) for s in scenarios(split)]
    tables.append("## Differences (rough plans), paired bootstrap 95 % intervals over episodes\n\n"
                  + difference_tables(results))
    (RESULTS / f"{stem}.md").write_text(f"{split} split, one file per scenario\n\n" + "\n\n".join(tables) + "\n")


if __name__ == "__main__":
    sys.exit(main())
