"""Arrays as a NumPy user passes them (dtypes, views, lists, shapes), the errors for bad ones and
bad scenes (naming the argument, the shape or the field, as the CLI does), and the results'
types."""
import pickle
import subprocess

import numpy as np
import pytest

import permap
from conftest import scene_path



@pytest.fixture(scope="module")
def scene():
    return permap.Scene.load(scene_path("multi.json"))


@pytest.fixture(scope="module")
def room():
    return permap.Scene.load(scene_path("room3d.json"))


@pytest.fixture(scope="module")
def ev():
    return permap.Evaluator("cpu")


@pytest.fixture(scope="module")
def cands(scene):
    rng = np.random.default_rng(1)
    return np.column_stack([rng.uniform(0, 10, (400, 2)), rng.uniform(0, 6, 400)])


def test_results_are_new_float64_arrays(ev, scene, cands):
    for out, shape in [(ev.log_psi(scene, cands), (400, scene.n_targets)), (ev.psi(scene, cands), (400, scene.n_targets)),
                       (ev.utility(scene, cands), (400,))]:
        assert out.dtype == np.float64 and out.shape == shape
        assert out.flags.c_contiguous and out.flags.writeable
        assert not np.shares_memory(out, cands)
    np.testing.assert_allclose(ev.psi(scene, cands), np.exp(ev.log_psi(scene, cands)), rtol=1e-15)
    index, utility = ev.best(scene, cands)
    assert isinstance(index, int) and isinstance(utility, float)


@pytest.mark.parametrize("dtype", [np.float32, np.float16, np.int64, np.int32, np.uint8, ">f8", "<f4"])
def test_any_real_dtype_is_converted(ev, scene, cands, dtype):
    c = (cands * 10 if np.dtype(dtype).kind in "iu" else cands).astype(dtype)
    if np.dtype(dtype).kind in "iu":
        c = np.clip(c, 0, 99)
        s = permap.Scene.from_dict({**scene.to_dict(), "bounds": {"min": [0, 0], "max": [100, 100]}})
    else:
        s = scene
    as_f64 = c.astype(np.float64)
    np.testing.assert_array_equal(ev.log_psi(s, c), ev.log_psi(s, as_f64))
    np.testing.assert_array_equal(ev.utility(s, c), ev.utility(s, as_f64))


def test_views_and_lists(ev, scene, cands):
    want = ev.log_psi(scene, cands)
    wide = np.zeros((cands.shape[0], 6))
    wide[:, ::2] = cands
    strided = wide[:, ::2]
    assert not strided.flags.c_contiguous
    np.testing.assert_array_equal(ev.log_psi(scene, strided), want)
    np.testing.assert_array_equal(ev.log_psi(scene, np.asfortranarray(cands)), want)
    np.testing.assert_array_equal(ev.log_psi(scene, cands[::-1]), want[::-1])
    np.testing.assert_array_equal(ev.log_psi(scene, cands[10:20]), want[10:20])
    np.testing.assert_array_equal(ev.log_psi(scene, cands.tolist()), want)
    np.testing.assert_array_equal(ev.log_psi(scene, [tuple(r) for r in cands[:5]]), want[:5])
    # The input is not modified.
    before = cands.copy()
    ev.utility(scene, cands)
    np.testing.assert_array_equal(cands, before)


def test_3d_candidates_have_five_columns(ev, room):
    rng = np.random.default_rng(2)
    c = np.column_stack([rng.uniform(0.5, 5, (50, 3)), rng.uniform(0, 6, 50), rng.uniform(-0.4, 0.4, 50)])
    assert ev.log_psi(room, c).shape == (50, room.n_targets)
    assert ev.utility(room, c).shape == (50,)
    with pytest.raises(ValueError, match=r"candidates: has shape \(50, 3\); expected shape \(N, 5\) for a 3D scene \(x, y, z, yaw, pitch per row\)"):
        ev.log_psi(room, c[:, :3])


@pytest.mark.parametrize(
    "bad,message",
    [
        (np.zeros((4, 5)), r"candidates: has shape \(4, 5\); expected shape \(N, 3\) for a 2D scene \(x, y, heading per row\)"),
        (np.zeros(3), r"candidates: has shape \(3,\); expected shape \(N, 3\)"),
        (np.zeros((2, 3, 3)), r"candidates: has shape \(2, 3, 3\); expected"),
        (np.zeros((0, 3)), r"candidates: is empty \(shape \(0, 3\)\); expected shape \(N, 3\) .* with N >= 1"),
        ([], r"candidates: .*expected shape \(N, 3\)"),
        (np.array([[1.0, 2.0, 0.0], [1.0, 2.0, np.nan]]), r"candidates: row 1, column 2 \(heading\) is NaN; expected finite numbers"),
        (np.array([[1.0, np.inf, 0.0]]), r"candidates: row 0, column 1 \(y\) is inf; expected finite numbers"),
        (np.zeros((2, 3), dtype=complex), r"candidates: has dtype complex128; expected real numbers"),
        (np.zeros((2, 3), dtype=bool), r"candidates: has dtype bool; expected real numbers"),
        ([["a", "b", "c"]], r"candidates: has dtype <U1; expected real numbers"),
        ([[1.0, 2.0], [1.0, 2.0, 3.0]], r"candidates: cannot be read as an array of numbers"),
    ],
)
def test_bad_candidates_name_the_argument_and_the_shape(ev, scene, bad, message):
    for call in (ev.log_psi, ev.psi, ev.utility, ev.best):
        with pytest.raises(ValueError, match=message):
            call(scene, bad)


def test_bad_names_and_requests(ev, scene, cands):
    with pytest.raises(ValueError, match=r"task: unknown task \"bogus\""):
        ev.utility(scene, cands, task="bogus")
    with pytest.raises(ValueError, match="backend: unknown backend"):
        permap.Evaluator("cuda")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reduce: unknown reduction"):
        ev.log_psi_grid(scene, resolution=10, reduce="median")
    with pytest.raises(ValueError, match="target 9 does not exist; the scene has 4 targets"):
        ev.log_psi_grid(scene, resolution=10, target=9)
    with pytest.raises(ValueError, match="target and reduce: give one of them"):
        ev.log_psi_grid(scene, resolution=10, target=0, reduce="max")
    plain = permap.Scene.from_dict({"dims": 2, "bounds": {"min": [0, 0], "max": [10, 10]}, "targets": [{"position": [5, 5]}]})
    with pytest.raises(ValueError, match="class_probs"):
        ev.utility(plain, cands, task="semantic")
    with pytest.raises(ValueError, match=r"pose: has shape \(2,\); expected shape \(3,\)"):
        permap.plan(scene, (1.0, 2.0))
    with pytest.raises(ValueError, match=r"pose: the position \[50.0, 5.0\] is outside the scene's bounds"):
        permap.plan(scene, (50.0, 5.0, 0.0))
    with pytest.raises(ValueError, match="samples: must be at least 1"):
        permap.plan(scene, (5.0, 5.0, 0.0), samples=0)
    with pytest.raises(ValueError, match="give one of them, not both"):
        permap.plan(scene, (5.0, 5.0, 0.0), backend="cpu", evaluator=ev)
    # With a map: a pose in a wall, and a radius too short to leave the pose's cell.
    office = permap.Scene.load(scene_path("office.json"))
    with pytest.raises(ValueError, match=r"^pose: the pose \[10.0, 5.0\] is in a cell of the map that is occupied"):
        permap.plan(office, (10.0, 5.0, 0.0), evaluator=ev)
    with pytest.raises(ValueError, match=r"^radius: no free cell of the map is reachable"):
        permap.plan(office, (10.02, 6.02, 0.0), radius=0.01, evaluator=ev)
    ev2 = permap.Evaluator("cpu")
    ev2.set_memory_limit(1000)
    with pytest.raises(MemoryError, match="not enough memory"):
        ev2.log_psi(scene, cands)
    ev2.set_memory_limit(None)
    assert ev2.log_psi(scene, cands).shape == (400, 4)


def test_backend_attribute(ev):
    assert ev.backend == "cpu" and ev.requested == "cpu"
    ref = permap.Evaluator("reference")
    assert ref.backend == "reference" and ref.describe().startswith("reference: f64 model")
    auto = permap.Evaluator()
    assert auto.requested == "auto" and auto.backend in ("gpu", "cpu")
    assert auto.describe().startswith(auto.backend + ":")


def test_scene_errors_name_the_field_as_the_cli_does(tmp_path, permap_bin):
    assert issubclass(permap.SceneError, ValueError)
    bad = tmp_path / "bad.json"
    bad.write_text('{"dims": 2, "targets": [{"position": [1.0, 2.0, 3.0]}]}')
    with pytest.raises(permap.SceneError) as e:
        permap.Scene.load(bad)
    assert str(e.value) == f"{bad}: targets[0].position: has 3 components; a 2D scene expects 2"
    done = subprocess.run([str(permap_bin), "map", "--scene", str(bad), "--out", str(tmp_path / "x.png")], capture_output=True, text=True)
    assert done.returncode != 0 and str(e.value) in done.stderr
    with pytest.raises(permap.SceneError, match=r"^<dict>: targets\[0\]\.raduis: unknown field `raduis`, expected one of"):
        permap.Scene.from_dict({"dims": 2, "targets": [{"position": [1, 2], "raduis": 0.2}]})
    with pytest.raises(permap.SceneError, match=r"^<scene>: .*key must be a string at line 1 column 2"):
        permap.Scene.from_json("{not json")
    with pytest.raises(permap.SceneError, match=r"^mine: dims"):
        permap.Scene.from_json('{"dims": 4, "targets": []}', source="mine")
    with pytest.raises(permap.SceneError, match=r"cannot be written as JSON"):
        permap.Scene.from_dict({"dims": 2, "targets": [{"position": object()}]})
    with pytest.raises(FileNotFoundError, match="nowhere.json"):
        permap.Scene.load(tmp_path / "nowhere.json")


def test_min_range_is_read_checked_and_written_back():
    plain = {"dims": 2, "bounds": {"min": [-5.0, -5.0], "max": [5.0, 5.0]}, "targets": [{"position": [0.0, 0.0]}]}
    assert permap.Scene.from_dict(plain).to_dict()["sensor"]["min_range"] == 1.0
    s = permap.Scene.from_dict({**plain, "sensor": {"min_range": 2.0}})
    assert s.to_dict()["sensor"]["min_range"] == 2.0
    # No drawn candidate, and so no plan, comes within the minimum range of the target.
    views = permap.sample_candidates(s, [0.5, 0.0, 0.0], 500, radius=3.0)
    assert np.all(np.hypot(views[:, 0], views[:, 1]) >= 2.0)
    best = permap.plan(s, [0.5, 0.0, 0.0], samples=500, radius=3.0, backend="cpu")
    x, y = best["best"]["position"][:2]
    assert np.hypot(x, y) >= 2.0
    with pytest.raises(permap.SceneError, match=r"^<dict>: sensor\.min_range: -1 is negative"):
        permap.Scene.from_dict({**plain, "sensor": {"min_range": -1.0}})
    with pytest.raises(permap.SceneError, match=r"^<dict>: sensor\.min_range: 6 m is above sensor\.range 5 m"):
        permap.Scene.from_dict({**plain, "sensor": {"min_range": 6.0}})


def test_scene_round_trips_through_dict_json_and_pickle(ev, cands):
    s = permap.Scene.load(scene_path("multi.json"))
    for back in (permap.Scene.from_dict(s.to_dict()), permap.Scene.from_json(s.to_json()), pickle.loads(pickle.dumps(s))):
        assert back.to_json() == s.to_json()
        np.testing.assert_array_equal(ev.log_psi(back, cands), ev.log_psi(s, cands))
    assert (s.dims, s.n_targets, s.has_map) == (2, 4, False)
    assert repr(s).startswith("Scene(dims=2, targets=4")


def test_no_panic_reaches_python(ev, scene, cands):
    import permap._testing

    with pytest.raises(permap.InternalError, match="internal error in permap .*a deliberate panic"):
        permap._testing.panic()
    # An Exception (PyO3's own PanicException is only a BaseException, which `except Exception` misses).
    assert issubclass(permap.InternalError, RuntimeError) and issubclass(permap.InternalError, Exception)
    # The module keeps working afterwards.
    assert ev.log_psi(scene, cands).shape == (400, 4)
