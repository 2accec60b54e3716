"""A benchmark suite: which scenarios, planners, seeds and traffic modes, from flags or a TOML file."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from citsim.app.arguments import SEED_LIMIT
from citsim.app.bench.results import RESULTS_SCHEMA_VERSION, provenance, provenance_digest
from envs.replay import TRAFFIC_KINDS
from envs.scenarios import LOG_ROAD, Scenario, load_scenario
from envs.tomlfile import read_toml
from planners.config import load_planner_config
from planners.registry import PLANNER_NAMES, PlannerError, resolve_planner

EXECUTORS = ("local", "ray")
HELD_OUT_SEED = 100000  # benchmark seeds start here, far from the seeds data collection uses (from 0)
TRAFFIC_CHOICES = (*TRAFFIC_KINDS, "both")
# Keys a suite file may set (all optional except scenarios and planners).
SUITE_KEYS = ("name", "description", "scenarios", "planners", "config", "episodes", "seed", "traffic", "workers",
              "executor", "ray_address", "record_worst")


class SuiteError(ValueError):
    """A bad suite file or benchmark option."""


@dataclass(frozen=True)
class Suite:
    name: str
    scenarios: tuple[str, ...]  # built-in names, scenario TOML files or CommonRoad .xml files (folders expanded)
    planners: tuple[str, ...]  # items of planners.registry.resolve_planner: NAME, LABEL=MODULE:NAME or LABEL=DIR
    config: str | None = None  # planner config TOML shared by every planner (None: the defaults)
    episodes: int = 10
    seed: int = HELD_OUT_SEED
    traffic: tuple[str, ...] = ("reactive",)
    workers: int = 2
    executor: str = "local"
    ray_address: str | None = None
    record_worst: bool = True
    description: str = ""

    def validate(self, source: str) -> None:
        def bad(key: str, why: str) -> SuiteError:
            return SuiteError(f"{source}: {key} {why}")

        if not self.scenarios:
            raise bad("scenarios", "must name at least one scenario")
        if not self.planners:
            raise bad("planners", f"must name at least one planner; valid: {', '.join(PLANNER_NAMES)}")
        for item in self.planners:
            try:
                resolve_planner(item)  # a learned planner without weights fails here, naming what is missing
            except PlannerError as err:
                raise bad("planners", str(err)) from None
        labels = [self.label(item) for item in self.planners]
        if len(set(labels)) < len(labels):
            raise bad("planners", f"names a planner twice: {labels}")
        unknown = [t for t in self.traffic if t not in TRAFFIC_KINDS]
        if unknown or not self.traffic:
            raise bad("traffic", f"must be one of {', '.join(TRAFFIC_CHOICES)}, got {list(self.traffic)}")
        for key in ("episodes", "workers"):
            value = getattr(self, key)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise bad(key, f"must be a positive integer, got {value!r}")
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise bad("seed", f"must be a non-negative integer, got {self.seed!r}")
        if self.seed + self.episodes > SEED_LIMIT:
            raise bad("seed", f"{self.seed} with {self.episodes} episodes passes the last valid seed 2**32 - 1")
        if self.executor not in EXECUTORS:
            raise bad("executor", f"must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        try:
            load_planner_config(self.config)
        except ValueError as err:
            raise bad("config", str(err)) from None
        for scenario in self.scenarios:
            try:
                load_scenario(scenario)
            except ValueError as err:
                raise SuiteError(f"{source}: scenarios: {err}") from None

    @staticmethod
    def label(item: str) -> str:
        """The name results and reports give the planner ``item``."""
        return resolve_planner(item).name

    @property
    def seeds(self) -> range:
        return range(self.seed, self.seed + self.episodes)

    def jobs(self) -> list[dict]:
        """One job per scenario x traffic x seed x planner: every planner meets the same seeds.

        A recorded scene (a CommonRoad file) has one instance, whatever the seed: it runs at the first seed only.
        """
        jobs = []
        for spec in self.scenarios:
            scenario = load_scenario(spec)
            table = dataclasses.asdict(scenario)
            digest = scenario_digest(scenario)
            made_by = {item: provenance(item, self.config, digest) for item in self.planners}
            for traffic in self.traffic:
                for seed in (self.seeds[:1] if scenario.road == LOG_ROAD else self.seeds):
                    for item in self.planners:
                        planner = self.label(item)
                        jobs.append({"key": job_key(scenario.name, digest, planner, traffic, seed, made_by[item]),
                                     "scenario": table, "scenario_digest": digest, "planner": planner,
                                     "planner_item": item, "planner_config": self.config, "traffic": traffic,
                                     "seed": seed, "schema_version": RESULTS_SCHEMA_VERSION,
                                     "provenance": made_by[item]})
        return jobs


LOG_FIELDS = ("log_file", "log_digest")  # a recorded scene's; left out of other scenarios' digests


def scenario_digest(scenario: Scenario) -> str:
    """A short hash of every field, so results of an edited scenario file are not mistaken for the old ones.

    A recorded scene's fields (its file and the file's digest) count only in its own digest, so the built-in
    scenarios keep the digests they had before recorded scenes existed.
    """
    table = {k: v for k, v in dataclasses.asdict(scenario).items() if k not in LOG_FIELDS or scenario.road == LOG_ROAD}
    return hashlib.sha256(json.dumps(table, sort_keys=True).encode()).hexdigest()[:10]


def job_key(scenario: str, digest: str, planner: str, traffic: str, seed: int, made_by: dict) -> str:
    """``v1/merge@<scenario digest>/reactive/cit/100000/p<provenance digest>``: schema and provenance included."""
    return f"v{RESULTS_SCHEMA_VERSION}/{scenario}@{digest}/{traffic}/{planner}/{seed}/p{provenance_digest(made_by)}"


def parse_traffic(value: str | list, source: str) -> tuple[str, ...]:
    """"reactive", "replay", "both", a comma list, or a TOML list of those."""
    items = value.split(",") if isinstance(value, str) else value
    if not isinstance(items, list) or not all(isinstance(i, str) for i in items):
        raise SuiteError(f"{source}: traffic must be one of {', '.join(TRAFFIC_CHOICES)} or a list of them")
    out: list[str] = []
    for item in (i.strip() for i in items):
        for kind in (TRAFFIC_KINDS if item == "both" else (item,)):
            if kind not in TRAFFIC_KINDS:
                raise SuiteError(f"{source}: unknown traffic {kind!r}; valid: {', '.join(TRAFFIC_CHOICES)}")
            if kind not in out:
                out.append(kind)
    return tuple(out)


def parse_names(value: str | list, key: str, source: str) -> tuple[str, ...]:
    items = value.split(",") if isinstance(value, str) else value
    if not isinstance(items, list) or not all(isinstance(i, str) and i.strip() for i in items):
        raise SuiteError(f"{source}: {key} must be a comma-separated string or a list of names, got {value!r}")
    return tuple(i.strip() for i in items)


def expand_folders(scenarios: tuple[str, ...], source: str) -> tuple[str, ...]:
    """Scenario names with each folder replaced by the CommonRoad .xml files in it (sorted by name)."""
    out: list[str] = []
    for spec in scenarios:
        if not Path(spec).is_dir():
            out.append(spec)
            continue
        files = sorted(str(p) for p in Path(spec).glob("*.xml"))
        if not files:
            raise SuiteError(f"{source}: scenarios: {spec}: a folder without CommonRoad .xml files")
        out.extend(files)
    return tuple(out)


def load_suite(path: Path) -> Suite:
    """A suite from a TOML file; scenario files in it are relative to the suite file's folder."""
    path = Path(path)
    table = read_toml(path, SuiteError, "suite file")
    unknown = sorted(set(table) - set(SUITE_KEYS))
    if unknown:
        raise SuiteError(f"{path}: unknown key(s) {unknown}; valid keys: {', '.join(SUITE_KEYS)}")
    for key in ("scenarios", "planners"):
        if key not in table:
            raise SuiteError(f"{path}: missing key {key!r}")
    values = dict(table)
    values.setdefault("name", path.stem)
    values["scenarios"] = expand_folders(tuple(_relative_to(s, path.parent) for s in parse_names(
        table["scenarios"], "scenarios", str(path))), str(path))
    values["planners"] = parse_names(table["planners"], "planners", str(path))
    if "traffic" in table:
        values["traffic"] = parse_traffic(table["traffic"], str(path))
    suite = Suite(**values)
    suite.validate(str(path))
    return suite


def _relative_to(spec: str, folder: Path) -> str:
    """A scenario file (or folder of them) named relative to the suite's folder, when it is there; built-in names
    unchanged."""
    candidate = folder / spec
    if spec.endswith((".toml", ".xml")) and candidate.is_file() or candidate.is_dir():
        return str(candidate)
    return spec


def suite_to_json(suite: Suite) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(suite).items()}
