"""The planner table: every row builds and drives a short episode; the layers import one way."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from citsim.app.runner import run_episode
from citsim.predictors.registry import WEIGHTS_DIR
from envs.scenarios import builtin
from planners.registry import PLANNERS, PlannerError, planner_from_options, resolve_planner

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted(p.name for p in WEIGHTS_DIR.iterdir() if (p / "config.json").is_file())
# each layer may import only the layers before it
LAYERS = {"envs": ("envs",), "citsim": ("envs", "citsim"), "planners": ("envs", "citsim", "planners"),
          "citsim.app": ("envs", "citsim", "planners")}
APPLICATION = "citsim.app"
ENTRY_POINT = "citsim.__main__"  # `python -m citsim` is the application's


def usable(name: str) -> bool:
    return not PLANNERS[name].needs_weights or name in SHIPPED


@pytest.mark.parametrize("name", [n for n in PLANNERS if usable(n)])
def test_every_usable_row_drives_an_episode(name):
    record = run_episode(builtin("merge").with_overrides(duration_s=1.2), resolve_planner(name), 0)
    assert record["planner"] == name and record["termination"] == "time_limit"
    assert (record["latency_ms"]["p50"] is None) == (PLANNERS[name].predictor is None)


def test_every_shipped_checkpoint_is_a_planner():
    assert {"cit", "cit_v5", "pip", "cslstm"} <= set(SHIPPED)
    for name in SHIPPED:
        assert PLANNERS[name].needs_weights and resolve_planner(name).name == name


@pytest.mark.parametrize("name", [n for n in PLANNERS if not usable(n)])
def test_a_row_without_weights_is_refused_naming_what_is_missing(name):
    with pytest.raises(PlannerError, match=rf"planner '{name}'.*no shipped weights"):
        resolve_planner(name)


def test_a_checkpoint_folder_drives_the_shared_planner_under_its_label():
    spec = planner_from_options("cit", checkpoint=str(WEIGHTS_DIR / "cit"))
    assert spec.name == "cit@cit" and resolve_planner(f"mine={WEIGHTS_DIR / 'cit'}").name == "mine"
    with pytest.raises(PlannerError, match="holds a 'pip' model, not 'cit'"):
        planner_from_options("cit", checkpoint=str(WEIGHTS_DIR / "pip"))
    with pytest.raises(PlannerError, match="not a table name"):
        resolve_planner(f"cv={WEIGHTS_DIR / 'cit'}")


def test_the_learned_area_comes_from_the_checkpoint():
    from envs.area import PredictionArea

    predictor = resolve_planner("cit").predictor(None)
    assert predictor.area == PredictionArea(50.0, 50.0, lateral_m=12.5)  # what its config's data records


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


def layer_of(module: str) -> str | None:
    if module in (APPLICATION, ENTRY_POINT) or module.startswith(APPLICATION + "."):
        return APPLICATION
    top = module.split(".")[0]
    return top if top in LAYERS else None


@pytest.mark.parametrize("package", ["envs", "citsim", "planners"])
def test_layers_import_one_way(package):
    wrong = []
    for path in sorted((ROOT / package).rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        own = layer_of(module)
        for imported in imports_of(path):
            layer = layer_of(imported)
            if layer is not None and layer not in LAYERS[own] and layer != own:
                wrong.append(f"{module} imports {imported}")
    assert not wrong, wrong
