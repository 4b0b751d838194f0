"""Scenes with maps of every kind (a ROS 2D grid, .npy voxels, PLY points, an OctoMap .bt) load as
any other scene, and `Scene.occupancy()` gives their cells as a NumPy array with the map's origin
and resolution, checked against maps whose cells the test wrote itself."""
import json
import struct
from typing import List

import numpy as np
import pytest

import permap
from conftest import evaluator, scene_path
from test_cli_equality import random_candidates


def one_chain_bt(resolution):
    """A .bt file written by hand (MAPS.md's format): a chain of inner nodes from the root down to
    depth 15 (child 7 of the root, then child 0), whose depth-16 children are child 0 occupied (key
    32768 on every axis: the cell [0, R)^3) and child 1 free (x key 32769: [R, 2R) x [0, R)^2)."""
    nodes = [bytes([0x00, 0xC0])]  # the root: child 7 inner
    nodes += [bytes([0x03, 0x00])] * 14  # depths 1..14: child 0 inner
    nodes += [bytes([0x02 | (0x01 << 2), 0x00])]  # depth 15: child 0 occupied, child 1 free
    header = f"# Octomap OcTree binary file\nid OcTree\nsize {len(nodes) + 2}\nres {resolution}\ndata\n"
    return header.encode() + b"".join(nodes)


def one_chain_ot(resolution, log_odds):
    """The same chain as an .ot file: a log-odds f32 and a child mask per node, the two leaves'
    log-odds given."""
    node = lambda value, mask: struct.pack("<fB", value, mask)  # noqa: E731
    nodes = [node(0.0, 1 << 7)] + [node(0.0, 1)] * 14 + [node(0.0, 0b11)] + [node(v, 0) for v in log_odds]
    header = f"# Octomap OcTree file\nid OcTree\nsize {len(nodes)}\nres {resolution}\ndata\n"
    return header.encode() + b"".join(nodes)


def chain_scene(tmp_path, name, map_block):
    scene_json = {"dims": 3, "map": map_block, "bounds": {"min": [-1, -1, -1], "max": [1, 1, 1]}, "targets": [{"position": [0.75, 0.1, 0.1]}]}
    (tmp_path / name).write_text(json.dumps(scene_json))
    return permap.Scene.load(tmp_path / name)


def test_octomap_scene_loads_and_evaluates(tmp_path, cli):
    scene = permap.Scene.load(scene_path("office3d.json"))
    assert scene.dims == 3 and scene.has_map and scene.n_targets == 5
    d = scene.to_dict()
    assert d["map"]["octomap"].endswith("office3d.bt") and d["map"]["unknown"] == "occupied"
    # Round trip through the dict, relative to the scene's folder as the file's own path is.
    again = permap.Scene.from_dict(d)
    cands = random_candidates(scene, 300, seed=3)
    ev = permap.Evaluator("cpu")
    np.testing.assert_array_equal(ev.log_psi(again, cands), ev.log_psi(scene, cands))
    # Equal to the CLI on the same backend, and the visibility factor makes Psi vary.
    from test_cli_equality import read_rows, write_candidates

    write_candidates(tmp_path / "c.csv", cands, 3)
    cli("eval", "--scene", scene_path("office3d.json"), "--candidates", tmp_path / "c.csv", "--out", tmp_path / "psi.csv", "--backend", "cpu")
    want = np.array([float(r["log_psi"]) for r in read_rows(tmp_path / "psi.csv")]).reshape(len(cands), 5)
    got = ev.log_psi(scene, cands)
    np.testing.assert_array_equal(got, want)
    assert np.unique(got).size > 50


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_octomap_scene_on_the_fast_paths_equals_the_reference(backend):
    scene = permap.Scene.load(scene_path("office3d.json"))
    cands = random_candidates(scene, 200, seed=8)
    want = permap.Evaluator("reference").log_psi(scene, cands)
    got = evaluator(backend).log_psi(scene, cands)
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-3)


def test_occupancy_of_a_hand_written_octomap(tmp_path):
    (tmp_path / "chain.bt").write_bytes(one_chain_bt(0.25))
    occ = chain_scene(tmp_path, "s.json", {"octomap": "chain.bt", "unknown": "free"}).occupancy()
    assert occ is not None
    assert occ["cells"].dtype == np.uint8 and occ["cells"].shape == (1, 1, 2)
    np.testing.assert_array_equal(occ["cells"], [[[1, 0]]])
    assert occ["origin"] == [0.0, 0.0, 0.0] and occ["resolution"] == 0.25 and occ["unknown"] == "free"


def test_occupancy_of_an_ot_file_follows_occupied_thresh(tmp_path):
    # p = 0.73 and 0.38: occupied and free at 0.7; both occupied at 0.3.
    (tmp_path / "chain.ot").write_bytes(one_chain_ot(0.5, [1.0, -0.5]))
    at_07 = chain_scene(tmp_path, "a.json", {"octomap": "chain.ot", "occupied_thresh": 0.7}).occupancy()
    at_03 = chain_scene(tmp_path, "b.json", {"octomap": "chain.ot", "occupied_thresh": 0.3}).occupancy()
    assert at_07 is not None and at_03 is not None
    np.testing.assert_array_equal(at_07["cells"], [[[1, 0]]])
    np.testing.assert_array_equal(at_03["cells"], [[[1, 1]]])
    assert at_07["resolution"] == 0.5


def test_occupancy_of_npy_voxels_is_the_array(tmp_path):
    grid = np.full((3, 5, 7), 0, dtype=np.uint8)
    grid[1, 2, 3] = 1
    grid[0, 4, 6] = 255
    grid[2, 0, :] = 7  # any value but 0 and 255 is occupied
    np.save(tmp_path / "v.npy", grid)
    scene_json = {"dims": 3, "map": {"voxels": "v.npy", "origin": [1.0, -2.0, 0.5], "resolution": 0.2},
                  "targets": [{"position": [1.1, -1.9, 0.6]}]}
    (tmp_path / "s.json").write_text(json.dumps(scene_json))
    occ = permap.Scene.load(tmp_path / "s.json").occupancy()
    assert occ is not None
    want = np.where(grid == 7, 1, grid)
    np.testing.assert_array_equal(occ["cells"], want)
    assert occ["origin"] == [1.0, -2.0, 0.5] and occ["resolution"] == 0.2 and occ["unknown"] == "occupied"


def test_occupancy_of_ply_points(tmp_path):
    points = [(0.05, 0.05, 0.05), (0.45, 0.25, 0.15)]
    body = b"".join(struct.pack("<3f", *p) for p in points)
    header = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    (tmp_path / "p.ply").write_bytes(header + body)
    scene_json = {"dims": 3, "bounds": {"min": [0, 0, 0], "max": [1, 1, 1]},
                  "map": {"points": "p.ply", "resolution": 0.1, "unknown": "free"}, "targets": [{"position": [0.5, 0.5, 0.5]}]}
    (tmp_path / "s.json").write_text(json.dumps(scene_json))
    occ = permap.Scene.load(tmp_path / "s.json").occupancy()
    assert occ is not None
    cells, origin, res = occ["cells"], np.array(occ["origin"]), occ["resolution"]
    assert res == 0.1 and cells.ndim == 3
    # Every point's cell is occupied and those are the only occupied cells.
    idx = {tuple(np.floor((np.array(p) - origin) / res + 1e-9).astype(int)[::-1]) for p in points}
    assert set(map(tuple, np.argwhere(cells == 1))) == idx


def test_occupancy_of_a_ros_map():
    scene = permap.Scene.load(scene_path("office.json"))
    occ = scene.occupancy()
    assert occ is not None
    cells = occ["cells"]
    assert cells.ndim == 2 and cells.dtype == np.uint8 and len(occ["origin"]) == 2
    assert set(np.unique(cells)) <= {0, 1, 255} and (cells == 0).any() and (cells == 1).any()
    # The image rows run from the top (largest y); the cells' rows from the smallest y.
    w, h, image = read_pgm(scene_path("office.json").parent.parent / "maps" / "office.pgm")
    assert cells.shape == (h, w)
    # trinary mode (office.yaml): p = 1 - v/255, occupied above 0.65, free below 0.196.
    p = 1.0 - image.astype(np.float64) / 255.0
    want = np.where(p > 0.65, 1, np.where(p < 0.196, 0, 255))
    np.testing.assert_array_equal(cells[::-1], want)


def read_pgm(path):
    """A binary 8-bit PGM (P5): width, height and the rows, top first (comments skipped)."""
    data = path.read_bytes()
    fields: List[bytes] = []
    pos = 0
    while len(fields) < 4:
        while data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while not data[end:end + 1].isspace():
            end += 1
        fields.append(data[pos:end])
        pos = end
    w, h = int(fields[1]), int(fields[2])
    return w, h, np.frombuffer(data[pos + 1: pos + 1 + w * h], dtype=np.uint8).reshape(h, w)


def test_occupancy_without_a_map_is_none():
    assert permap.Scene.load(scene_path("teaser.json")).occupancy() is None
