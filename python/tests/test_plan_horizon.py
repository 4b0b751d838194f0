"""permap.plan with a horizon above 1 and the experiment's planner options: the planned sequence
with its paths, the same plan for the same seed, and bad options refused by name."""

import math
from pathlib import Path
from typing import Any, Dict

import pytest

import permap

OFFICE = Path(__file__).resolve().parents[2] / "examples" / "scenes" / "office.json"


def test_a_horizon_plan_is_a_sequence_of_reachable_views() -> None:
    scene = permap.Scene.load(OFFICE)
    plan = permap.plan(scene, [10.0, 6.0, 0.0], samples=64, seed=3, backend="cpu", horizon=3, planner="mcts", iterations=40)
    seq = plan["sequence"]
    assert len(seq) == 3 and plan["best"] == seq[0]
    assert plan["search"]["planner"] == "mcts" and plan["search"]["horizon"] == 3
    at = [10.0, 6.0]
    for view in seq:
        path = view["path"]
        # Every view's path starts where the one before ended and is within the budget.
        assert path[0] == pytest.approx(at) and path[-1] == pytest.approx(view["position"])
        length = sum(math.dist(a, b) for a, b in zip(path, path[1:]))
        assert view["path_length"] == pytest.approx(length) and length <= 2.0 + 1e-9
        at = view["position"]
    assert plan["views_evaluated"] >= 64 * 3
    again = permap.plan(scene, [10.0, 6.0, 0.0], samples=64, seed=3, backend="cpu", horizon=3, planner="mcts", iterations=40)
    assert again == plan
    greedy = permap.plan(scene, [10.0, 6.0, 0.0], samples=64, seed=3, backend="cpu", horizon=3, planner="greedy")
    assert greedy["best"]["position"] == permap.plan(scene, [10.0, 6.0, 0.0], samples=64, seed=3, backend="cpu")["best"]["position"]


def test_bad_horizon_options_are_refused_by_name() -> None:
    scene = permap.Scene.load(OFFICE)
    with pytest.raises(ValueError, match="horizon"):
        permap.plan(scene, [10.0, 6.0, 0.0], samples=16, backend="cpu", horizon=0)
    with pytest.raises(ValueError, match="planner"):
        permap.plan(scene, [10.0, 6.0, 0.0], samples=16, backend="cpu", horizon=2, planner="best-first")  # type: ignore[arg-type]


def test_the_experiment_takes_the_planner_options() -> None:
    args: Dict[str, Any] = dict(task="metric", world="maps", envs=1, steps=2, seed=0, candidates=16, backend="cpu",
                                plots=False, methods=["CompleteVisibility"])
    greedy = permap.experiment(**args)
    mcts = permap.experiment(horizon=3, planner="mcts", iterations=20, **args)
    assert "horizon 3" in mcts["config"]["planner"] and "horizon 1" in greedy["config"]["planner"]
    for s in (greedy, mcts):
        m = s["metric"]["CompleteVisibility"]
        assert 0.0 <= m["targets_seen"] <= 1.0 and m["path_length"] >= 0.0
    assert permap.experiment(horizon=3, planner="mcts", iterations=20, **args) == mcts
