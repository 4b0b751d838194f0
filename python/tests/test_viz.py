"""permap.viz: rerun recordings of a scene, its map, ln Psi and the utility, a plan and an
experiment run, read back with rerun's own reader (rerun.chunk.RrdReader) and checked against the
package's results. Needs the viz extra (rerun-sdk); without it the tests skip, saying so, except
under PERMAP_REQUIRE_VIZ=1 (scripts/test.sh installs the extra and sets it), where they fail."""
import os
import subprocess
import sys
from typing import Any, Dict, List

import numpy as np
import pytest

import permap
from conftest import ROOT, scene_path

try:
    import rerun  # noqa: F401
    from rerun.chunk import RrdReader
except ImportError as e:  # pragma: no cover - depends on the environment
    if os.environ.get("PERMAP_REQUIRE_VIZ") == "1":
        raise
    pytest.skip(f"SKIP: rerun-sdk is not installed ({e}); pip install '.[viz]' to run the 3D view tests", allow_module_level=True)

import permap.viz as viz


def read_back(path):
    """Entity path -> column name -> every row's value (a list per row), over all chunks; and the
    number of rows logged on the ``step`` timeline per entity."""
    columns: Dict[str, Dict[str, List[Any]]] = {}
    steps: Dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        entity = columns.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            column = batch.column(name)
            # Timestamps (the log time) as integer nanoseconds: a nanosecond value does not fit
            # a datetime, and the tests do not read them.
            if str(column.type).startswith("timestamp"):
                column = column.cast("int64")
            entity.setdefault(name, []).extend(column.to_pylist())
        if "step" in chunk.timeline_names:
            steps[chunk.entity_path] = steps.get(chunk.entity_path, 0) + chunk.num_rows
    return columns, steps


def instances(columns, entity, column):
    """The instances of ``column`` over every row of ``entity``."""
    return [x for row in columns[entity][column] if row is not None for x in row]


def test_the_core_package_does_not_import_rerun():
    code = "import sys, permap, permap.viz; assert 'rerun' not in sys.modules, 'rerun imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT / "python" / "tests")
    pyproject = (ROOT / "pyproject.toml").read_text()
    dependencies = pyproject.split("dependencies = [", 1)[1].split("]", 1)[0]
    assert "rerun" not in dependencies and 'viz = ["rerun-sdk' in pyproject


def test_a_3d_octomap_scene_its_psi_utility_and_plan(tmp_path):
    scene = permap.Scene.load(scene_path("office3d.json"))
    ev = permap.Evaluator("cpu")
    pose = (3.0, 6.0, 1.2, 0.0, 0.0)
    plan = permap.plan(scene, pose, samples=60, evaluator=ev)
    out = tmp_path / "office3d.rrd"
    viz.record(scene, out, evaluator=ev, psi_resolution=24, utility_resolution=20, pose=pose, plan=plan, max_voxels=5000)
    columns, _ = read_back(out)
    for entity in ["bounds", "map/occupied", "targets", "targets/covariance", "lights", "previous_poses", "log_psi", "utility",
                   "plan/pose", "plan/best"]:
        assert f"/world/{entity}" in columns, f"{entity} missing from {sorted(columns)}"
    # The targets and their ellipsoids, from the scene.
    targets = scene.to_dict()["targets"]
    np.testing.assert_allclose(instances(columns, "/world/targets", "Points3D:positions"), [t["position"] for t in targets], rtol=1e-6)
    half = np.array(instances(columns, "/world/targets/covariance", "Ellipsoids3D:half_sizes"))
    want = [np.sort(np.sqrt(np.linalg.eigvalsh(np.array(t["covariance"])))) for t in targets]
    np.testing.assert_allclose(np.sort(half, axis=1), want, rtol=1e-5)
    # The map: occupied voxels, coarsened to at most 5000, all in the map's box.
    boxes = np.array(instances(columns, "/world/map/occupied", "Boxes3D:centers"))
    occ = scene.occupancy()
    assert occ is not None
    assert 0 < len(boxes) <= 5000
    lo = np.array(occ["origin"])
    hi = lo + np.array(occ["cells"].shape[::-1]) * occ["resolution"]
    assert np.all(boxes >= lo - 1e-6) and np.all(boxes <= hi + 1e-6)
    # ln Psi: the evaluator's grid, restricted to the free cells, value for value.
    grid = ev.log_psi_grid(scene, resolution=24, reduce="mean").ravel()
    logged = np.array(instances(columns, "/world/log_psi", "log_psi"))
    positions = instances(columns, "/world/log_psi", "Points3D:positions")
    assert len(logged) == len(positions) and 0 < len(logged) < len(grid)
    assert np.all(np.isin(logged, grid)) and np.unique(logged).size > 20
    # The utility: one value per free cell of the plane, at the targets' mean height.
    u_pos = np.array(instances(columns, "/world/utility", "Points3D:positions"))
    u = np.array(instances(columns, "/world/utility", "utility"))
    assert len(u) == len(u_pos) > 0 and np.allclose(u_pos[:, 2], np.mean([t["position"][2] for t in targets]))
    cands = np.column_stack([u_pos, np.zeros(len(u)), np.zeros(len(u))])
    # The recording keeps positions in f32, so these candidates lie up to a rounding away from the
    # evaluated ones: a few f32 ulps of the utility.
    at_zero = ev.utility(scene, cands)
    assert np.all(u >= at_zero - 1e-6 * np.maximum(1.0, np.abs(at_zero))), "the best heading is at least heading 0"
    # The plan: its best view where permap.plan put it.
    best = instances(columns, "/world/plan/best", "Arrows3D:origins")
    np.testing.assert_allclose(best, [plan["best"]["position"]], rtol=1e-6)


def test_an_experiment_run_on_the_step_timeline(tmp_path, experiment_log):
    measurements = permap.read_log(experiment_log())
    run = measurements[0]["run"]
    mine = [m for m in measurements if m["run"] == run]
    scene = permap.Scene.from_dict(mine[0]["scene"])
    out = tmp_path / "run.rrd"
    rec = viz.new_recording(out)
    viz.log_scene(rec, scene)
    assert viz.log_run(rec, measurements) == len(mine)
    rec.flush()
    rec.disconnect()
    columns, steps = read_back(out)
    assert steps["/world/run/views"] == len(mine) and steps["/world/run/path"] == len(mine)
    metric = [m for m in mine if m["task"] == "metric"]
    assert steps.get("/world/run/estimates", 0) == len(metric)
    origins = np.array(instances(columns, "/world/run/views", "Arrows3D:origins"))
    np.testing.assert_allclose(origins[:, :2], [m["view"]["position"] for m in mine], rtol=1e-6)
    # The 2D scene is drawn at z = 0.
    assert np.all(origins[:, 2] == 0)


def test_covariance_ellipsoid_axes():
    # A covariance rotated by 30 degrees about z: the half sizes are the square roots of its
    # eigenvalues and the rotation takes the x axis to the major axis.
    a = np.radians(30)
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    cov = r @ np.diag([4.0, 1.0, 0.25]) @ r.T
    half, q = viz.covariance_ellipsoid(cov, sigmas=2.0)
    assert sorted(half) == pytest.approx([1.0, 2.0, 4.0])
    x, y, z, w = q
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(rot @ np.diag(half**2 / 4) @ rot.T, cov, atol=1e-9)
    with pytest.raises(ValueError, match="shape"):
        viz.covariance_ellipsoid(np.eye(4))
