"""The package's results equal the CLI's files to the bit on the same backend: `permap eval`
(ln Psi and Psi), `map --log --values` (grids, 2D and 3D), `plan` (best.json and --utilities) and
`experiment` (summary.json, steps.csv, means.csv). The CLI and the package run the same Rust
evaluator, so this checks the conversions in between (CSV/JSON/npy against NumPy)."""
import csv
import json
from typing import Any, Dict

import numpy as np
import pytest

import permap
from conftest import evaluator, scene_path


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def random_candidates(scene, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = (np.array(b) for b in scene.bounds)
    pos = rng.uniform(lo, hi, (n, scene.dims))
    if scene.dims == 2:
        return np.column_stack([pos, rng.uniform(0, 2 * np.pi, n)])
    return np.column_stack([pos, rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.5, 0.5, n)])


def write_candidates(path, cands, dims):
    header = "x,y,heading" if dims == 2 else "x,y,z,yaw,pitch"
    with open(path, "w") as f:
        f.write(header + "\n")
        for row in cands:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


@pytest.mark.parametrize("backend", ["cpu", "reference", "gpu"])
@pytest.mark.parametrize("name", ["multi.json", "room3d.json"])
def test_eval_equals_the_cli_file(tmp_path, cli, backend, name):
    ev = evaluator(backend)
    scene = permap.Scene.load(scene_path(name))
    cands = random_candidates(scene, 1500, seed=5)
    write_candidates(tmp_path / "c.csv", cands, scene.dims)
    cli("eval", "--scene", scene_path(name), "--candidates", tmp_path / "c.csv", "--out", tmp_path / "psi.csv", "--backend", backend)
    rows = read_rows(tmp_path / "psi.csv")
    t = scene.n_targets
    assert len(rows) == len(cands) * t
    log_psi = ev.log_psi(scene, cands)
    psi = ev.psi(scene, cands)
    assert log_psi.shape == psi.shape == (len(cands), t)
    want_log = np.array([float(r["log_psi"]) for r in rows]).reshape(len(cands), t)
    want_psi = np.array([float(r["psi"]) for r in rows]).reshape(len(cands), t)
    assert [int(r["candidate"]) for r in rows[: 2 * t]] == [0] * t + [1] * t
    np.testing.assert_array_equal(log_psi, want_log)
    np.testing.assert_array_equal(psi, want_psi)
    # The occluders and lights make Psi vary: the comparison is not of constants.
    assert np.unique(log_psi).size > 100


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
@pytest.mark.parametrize(
    "name,resolution,args,kwargs",
    [
        ("teaser.json", 120, [], {}),
        ("multi.json", 90, [], {}),
        ("multi.json", 90, ["--reduce", "max"], {"reduce": "max"}),
        ("multi.json", 90, ["--target", "2"], {"target": 2}),
        ("room3d.json", 40, [], {}),
    ],
)
def test_log_psi_grid_equals_map_values(tmp_path, cli, backend, name, resolution, args, kwargs):
    ev = evaluator(backend)
    scene = permap.Scene.load(scene_path(name))
    npy = tmp_path / "v.npy"
    cli("map", "--scene", scene_path(name), "--out", tmp_path / "m.png", "--values", npy, "--log",
        "--resolution", resolution, "--backend", backend, *args)
    want = np.load(npy)
    got = ev.log_psi_grid(scene, resolution=resolution, **kwargs)
    assert got.dtype == np.float64 and got.shape == want.shape
    assert got.ndim == scene.dims
    np.testing.assert_array_equal(got, want)
    assert np.unique(got).size > 50


def test_default_grid_resolution_is_the_cli_default(tmp_path, cli):
    scene = permap.Scene.load(scene_path("teaser.json"))
    cli("map", "--scene", scene_path("teaser.json"), "--out", tmp_path / "m.png", "--values", tmp_path / "v.npy", "--log", "--backend", "cpu")
    np.testing.assert_array_equal(permap.Evaluator("cpu").log_psi_grid(scene), np.load(tmp_path / "v.npy"))


@pytest.mark.parametrize(
    "name,pose,task,samples,seed",
    [
        ("teaser.json", (3.8, 3.7, 0.8), "metric", 100, 0),
        ("multi.json", (5.0, 5.0, 0.0), "semantic", 3000, 7),
        ("room3d.json", (4.0, 3.0, 1.5, 0.0, 0.0), "metric", 500, 2),
        ("office.json", (10.0, 6.0, 0.0), "metric", 300, 3),
    ],
)
@pytest.mark.parametrize("backend", ["cpu", "reference"])
def test_plan_equals_best_json_and_utilities_csv(tmp_path, cli, name, pose, task, samples, seed, backend):
    scene = permap.Scene.load(scene_path(name))
    pose_text = ",".join(repr(float(v)) for v in pose)
    out = cli("plan", "--scene", scene_path(name), "--pose", pose_text, "--samples", samples, "--seed", seed,
              "--task", task, "--backend", backend, "--out", tmp_path / "best.json")
    want = json.loads((tmp_path / "best.json").read_text())
    got = permap.plan(scene, pose, samples=samples, radius=2.0, seed=seed, task=task, backend=backend)
    assert got == want
    ev = permap.Evaluator(backend)
    # The backend line the CLI prints is the evaluator's description.
    assert f"backend: {ev.describe()}\n" in out
    assert permap.plan(scene, np.array(pose), samples=samples, seed=seed, task=task, evaluator=ev) == want

    cli("plan", "--scene", scene_path(name), "--pose", pose_text, "--samples", samples, "--seed", seed,
        "--task", task, "--backend", backend, "--utilities", tmp_path / "u.csv")
    rows = read_rows(tmp_path / "u.csv")
    cands = permap.sample_candidates(scene, pose, samples, radius=2.0, seed=seed)
    assert cands.shape == (samples, 3 if scene.dims == 2 else 5)
    u = ev.utility(scene, cands, task=task)
    np.testing.assert_array_equal(u, np.array([float(r["utility"]) for r in rows]))
    index, utility = ev.best(scene, cands, task=task)
    assert index == want["best"]["index"] == int(np.argmax(u))
    # utility() is f32 on every path (as --utilities writes it); best() of the reference is f64.
    assert np.float32(utility) == np.float32(u[index])


@pytest.mark.parametrize(
    "world,methods",
    [("circles", ["Basic", "Complete"]), ("maps", ["Basic", "Visibility", "CompleteVisibility"]), ("maps", None)],
)
def test_experiment_equals_the_cli_files(tmp_path, cli, world, methods):
    common: Dict[str, Any] = dict(task="all", envs=3, steps=3, seed=4, candidates=30, backend="cpu")
    method_args = ["--methods", ",".join(methods)] if methods else []
    cli("experiment", "--task", "all", "--world", world, "--envs", 3, "--steps", 3, "--seed", 4, "--candidates", 30,
        *method_args, "--backend", "cpu", "--no-plots", "--out", tmp_path / "cli")
    summary = permap.experiment(world=world, methods=methods, out=tmp_path / "py", plots=False, **common)
    assert summary == json.loads((tmp_path / "cli" / "summary.json").read_text())
    for name in ["summary.json", "steps.csv", "means.csv"]:
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    assert set(summary) == {"metric", "semantic", "config"}
    assert summary["config"]["world_kind"] == world
    ran = methods or ["Basic", "Visibility", "Complete", "CompleteVisibility"]
    assert summary["config"]["methods"] == ran and set(summary["metric"]) == {*ran, "nees_interval"}
    assert summary["metric"]["Complete" if "Complete" in ran else "Visibility"]["final_nees"] is not None
