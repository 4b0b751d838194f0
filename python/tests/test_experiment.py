"""The simulated experiment from Python: parts of an environment range, pickled and merged, equal
one run to the bit (in this process and over a Dask `distributed.LocalCluster`); bad splits are
refused."""
import json
import pathlib
import pickle
import sys
from typing import Any, Dict

import pytest

import permap

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "examples" / "python"))
import dask_sweep  # noqa: E402

ARGS: Dict[str, Any] = dict(task="all", envs=5, steps=4, seed=3, methods=["Basic", "Occlusions", "Complete"], candidates=40, backend="cpu", plots=False)


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    return permap.experiment(out=out, **ARGS), out


def test_parts_pickled_and_merged_equal_one_run(whole, tmp_path):
    summary, out = whole
    parts = [permap.experiment(env_range=r, **ARGS) for r in [(3, 5), (0, 1), range(1, 3)]]
    assert [p.env_range for p in parts] == [(3, 5), (0, 1), (1, 3)]
    assert parts[0].config == summary["config"]
    travelled = [pickle.loads(pickle.dumps(p)) for p in parts]
    assert [p.to_json() for p in travelled] == [p.to_json() for p in parts]
    merged = permap.merge(travelled, out=tmp_path)
    assert merged == summary
    for name in ["summary.json", "steps.csv", "means.csv"]:
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name
    assert json.loads((out / "summary.json").read_text()) == summary
    # Each method's final NEES is a mean over the environments: a part alone differs.
    alone = permap.merge([permap.experiment(env_range=(0, 2), **{**ARGS, "envs": 2})])
    assert alone["metric"] != summary["metric"]


def test_floor_plan_parts_pickled_and_merged_equal_one_run():
    args: Dict[str, Any] = dict(task="all", world="maps", envs=3, steps=3, seed=2, candidates=20, backend="cpu", plots=False)
    whole = permap.experiment(**args)
    assert whole["config"]["world_kind"] == "maps" and "floorplan" in whole["config"]
    parts = [pickle.loads(pickle.dumps(permap.experiment(env_range=r, **args))) for r in [(1, 3), (0, 1)]]
    assert 'world="maps"' in repr(parts[0])
    assert permap.merge(parts) == whole
    # The floor plans and the circles are different worlds: their runs differ.
    assert permap.experiment(**{**args, "world": "circles", "methods": ["Basic", "Complete"]})["metric"] != {
        k: v for k, v in whole["metric"].items() if k in ("Basic", "Complete", "nees_interval")}


def test_bad_splits_are_refused():
    a = permap.experiment(env_range=(0, 2), **ARGS)
    c = permap.experiment(env_range=(3, 5), **ARGS)
    with pytest.raises(ValueError, match=r"^environments 2\.\.3 are in no part$"):
        permap.merge([a, c])
    with pytest.raises(ValueError, match=r"environments 1\.\.2 are in more than one part"):
        permap.merge([a, permap.experiment(env_range=(1, 5), **ARGS)])
    with pytest.raises(ValueError, match="another configuration"):
        permap.merge([a, permap.experiment(env_range=(2, 5), **{**ARGS, "seed": 4})])
    with pytest.raises(ValueError, match="no experiment parts to merge"):
        permap.merge([])
    with pytest.raises(ValueError, match=r"environments 4\.\.6: expected a non-empty range within 0\.\.5"):
        permap.experiment(env_range=(4, 6), **ARGS)
    with pytest.raises(ValueError, match="env_range: expected"):
        permap.experiment(env_range="0:2", **ARGS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="out: a part writes no files"):
        permap.experiment(env_range=(0, 2), out="x", **ARGS)  # type: ignore[call-overload]
    with pytest.raises(ValueError, match="methods: unknown method"):
        permap.experiment(**{**ARGS, "methods": ["Basic", "Nope"]})
    with pytest.raises(ValueError, match="envs, steps and candidates must be at least 1"):
        permap.experiment(**{**ARGS, "envs": 0})
    with pytest.raises(ValueError, match="world: unknown world"):
        permap.experiment(**{**ARGS, "world": "moon"})
    with pytest.raises(ValueError, match="method Visibility uses the map's visibility factor"):
        permap.experiment(**{**ARGS, "methods": ["Visibility"]})


def test_the_dask_example_equals_the_serial_run(whole):
    distributed = pytest.importorskip("distributed")
    summary, _ = whole
    assert dask_sweep.split(5, 3) == [(0, 2), (2, 3), (3, 5)]
    assert dask_sweep.split(2, 4) == [(0, 1), (1, 2)]
    args = {k: v for k, v in ARGS.items() if k != "envs"}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            merged = dask_sweep.sweep(client, envs=5, parts=3, **args)
            workers = client.run(lambda: __import__("os").getpid())
    assert len(set(workers.values())) == 2
    assert merged == summary
