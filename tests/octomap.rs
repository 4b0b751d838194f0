//! OctoMap maps (MAPS.md): `.bt` and `.ot` streams built by hand and checked cell by cell, the
//! encoder and the reader round-tripping random maps, every bad input refused with a one-line
//! error naming the file, the scene's `"octomap"` block, and Ψ with visibility over an octree on
//! the three paths equal to the reference's traversal of the same map's voxels kept densely.

mod common;

use std::path::Path;
use std::sync::Arc;

use permap::scene::map_files::octomap::{Format, octomap_from_bytes};
use permap::scene::map_files::octomap_encode::encode_map;
use permap::scene::{Cell, CellStore, OccupancyMap, UnknownAs};
use permap::testkit::{verify, workloads};
use permap::{Evaluator, Scene, Vec3};

const F: Cell = Cell::Free;
const O: Cell = Cell::Occupied;
const U: Cell = Cell::Unknown;

fn header(magic: &str, body: &str) -> Vec<u8> {
    format!("{magic}\n# a comment\n{body}data\n").into_bytes()
}

/// The inner nodes from the root down to the node at depth 14 covering keys [32768, 32772)^3: the
/// root's child 7 (+x +y +z), then child 0 each time.
fn chain_bt() -> Vec<u8> {
    let mut b = vec![0x00, 0xC0]; // root: child 7 inner, (1, 1) in bits 6, 7 of byte 1
    for _ in 1..14 {
        b.extend_from_slice(&[0x03, 0x00]); // child 0 inner
    }
    b
}

/// The hand-built tree's leaves below the depth-14 node (keys relative to 32768): child 0 a free
/// leaf [0, 2)^3; child 6 (+y +z) an occupied leaf [0, 2) x [2, 4) x [2, 4); child 1 (+x) inner,
/// with its child 3 (+x +y) occupied at key (3, 1, 0) and child 4 (+z) free at (2, 0, 1).
fn expected_cell(i: usize, j: usize, k: usize) -> Cell {
    if i < 2 && j < 2 && k < 2 || (i, j, k) == (2, 0, 1) {
        F
    } else if i < 2 && (2..4).contains(&j) && (2..4).contains(&k) || (i, j, k) == (3, 1, 0) {
        O
    } else {
        U
    }
}

fn hand_built_bt() -> Vec<u8> {
    // Keys in another order than OctoMap writes them, an unknown key, CRLF line ends.
    let mut bytes = header("# Octomap OcTree binary file", "res 0.25\r\nsize 20\r\nfoo bar baz\nid OcTree\n");
    bytes.extend(chain_bt());
    // Depth 14: child 0 free (1, 0) = 0b01, child 1 inner (1, 1) << 2, child 6 occupied (0, 1) << 4.
    bytes.extend_from_slice(&[0x0D, 0x20]);
    // Depth 15 (child 1): child 3 occupied (0, 1) << 6, child 4 free (1, 0) in byte 1.
    bytes.extend_from_slice(&[0x80, 0x01]);
    bytes
}

fn ot_node(out: &mut Vec<u8>, log_odds: f32, mask: u8) {
    out.extend_from_slice(&log_odds.to_le_bytes());
    out.push(mask);
}

fn hand_built_ot() -> Vec<u8> {
    let mut bytes = header("# Octomap OcTree file", "id OcTree\nsize 20\nres 0.25\n");
    ot_node(&mut bytes, 1.0, 0x80);
    for _ in 1..14 {
        ot_node(&mut bytes, 1.0, 0x01);
    }
    ot_node(&mut bytes, 1.0, 0x43); // children 0, 1, 6
    ot_node(&mut bytes, -1.0, 0); // child 0: free leaf (p = 0.27)
    ot_node(&mut bytes, 0.5, 0x18); // child 1: inner, children 3 and 4
    ot_node(&mut bytes, 0.5, 0); // its child 3: p = 0.62
    ot_node(&mut bytes, -0.1, 0); // its child 4: p = 0.475
    ot_node(&mut bytes, 0.0, 0); // child 6: p = 0.5 exactly
    bytes
}

fn check_hand_built(map: &OccupancyMap, occupied_at_half: bool) {
    assert_eq!(map.dims, 3);
    assert_eq!(map.size, [4, 4, 4]);
    assert_eq!(map.origin, Vec3::zeros());
    assert_eq!(map.resolution, 0.25);
    for k in 0..4 {
        for j in 0..4 {
            for i in 0..4 {
                let mut want = expected_cell(i, j, k);
                if !occupied_at_half && i < 2 && j >= 2 && k >= 2 {
                    want = F;
                }
                assert_eq!(map.cell(i, j, k), want, "cell ({i}, {j}, {k})");
            }
        }
    }
}

#[test]
fn a_hand_built_bt_stream_gives_the_cells_maps_md_defines() {
    let map = octomap_from_bytes(&hand_built_bt(), Path::new("hand.bt"), None).unwrap();
    assert!(matches!(map.cells, CellStore::Blocks(_)));
    check_hand_built(&map, true);
    // Cells outside the box are unknown; a point in a free cell is free.
    assert!(map.is_free_at(&Vec3::new(0.1, 0.1, 0.1)));
    assert!(!map.is_free_at(&Vec3::new(-0.1, 0.1, 0.1)));
}

#[test]
fn a_hand_built_ot_stream_gives_the_cells_maps_md_defines_at_either_threshold() {
    let map = octomap_from_bytes(&hand_built_ot(), Path::new("hand.ot"), None).unwrap();
    // p = 0.5 reaches the default threshold: occupied.
    check_hand_built(&map, true);
    let map = octomap_from_bytes(&hand_built_ot(), Path::new("hand.ot"), Some(0.6)).unwrap();
    // At 0.6 the leaf of p = 0.5 is free, the key of p = 0.62 still occupied.
    check_hand_built(&map, false);
}

#[test]
fn a_tree_below_the_key_centre_has_a_negative_origin() {
    // The root's child 0 (keys below 32768) down to depth 15, whose child 7 is occupied: key 32767.
    let mut bytes = header("# Octomap OcTree binary file", "id OcTree\nsize 17\nres 0.5\n");
    bytes.extend_from_slice(&[0x03, 0x00]); // the root's child 0 inner: keys [0, 32768)
    for _ in 1..15 {
        bytes.extend_from_slice(&[0x00, 0xC0]); // then child 7 each time: towards key 32767
    }
    bytes.extend_from_slice(&[0x00, 0x80]); // depth 15: child 7 occupied, key 32767
    let map = octomap_from_bytes(&bytes, Path::new("neg.bt"), None).unwrap();
    assert_eq!(map.size, [1, 1, 1]);
    assert_eq!(map.origin, Vec3::new(-0.5, -0.5, -0.5));
    assert_eq!(map.cell(0, 0, 0), O);
}

/// A random 3D map on the key grid (origin a multiple of its resolution) with known corners, so
/// that the box of its known leaves is its own box.
fn random_key_map(seed: u64) -> OccupancyMap {
    let scene = workloads::random_scene(seed, 3, 0, permap::scene::Profile::Paper);
    let mut map = workloads::random_map(&scene, seed);
    let res = map.resolution;
    map.origin = map.origin.map(|x| (x / res).round() * res);
    let [nx, ny, nz] = map.size;
    let mut cells = map.cells.to_dense();
    for (i, j, k) in [(0, 0, 0), (nx - 1, ny - 1, nz - 1)] {
        cells[(k * ny + j) * nx + i] = F;
    }
    map.cells = CellStore::Dense(cells);
    map
}

#[test]
fn the_encoder_and_the_readers_round_trip_random_maps() {
    for seed in 0..12 {
        let map = random_key_map(seed);
        for format in [Format::Binary, Format::Full] {
            let bytes = encode_map(&map, format).unwrap();
            let back = octomap_from_bytes(&bytes, Path::new("random.bt"), None).unwrap();
            assert_eq!(back.size, map.size, "seed {seed} {format:?}");
            assert!((back.origin - map.origin).norm() < 1e-9 * map.resolution, "seed {seed}");
            assert_eq!(back.resolution, map.resolution);
            assert_eq!(back.cells, map.cells, "seed {seed} {format:?}");
        }
    }
}

#[test]
fn large_uniform_leaves_are_whole_blocks() {
    // 64^3 free cells with one occupied cell: the tree is a few large free leaves, the map a few
    // blocks stored cell by cell.
    let mut cells = vec![F; 64 * 64 * 64];
    cells[(20 * 64 + 30) * 64 + 40] = O;
    let map = OccupancyMap::new(3, [64, 64, 64], Vec3::new(1.6, -3.2, 0.0), 0.1, cells).unwrap();
    let bytes = encode_map(&map, Format::Binary).unwrap();
    assert!(bytes.len() < 400, "{} bytes", bytes.len());
    let back = octomap_from_bytes(&bytes, Path::new("big.bt"), None).unwrap();
    let CellStore::Blocks(b) = &back.cells else { panic!("an octomap is kept in blocks") };
    assert_eq!(b.allocated_blocks(), 1);
    assert!(back.stored_bytes() < 64 * 64 * 64 / 50, "{} bytes", back.stored_bytes());
    assert_eq!(back.cells, map.cells);
}

fn error_of(bytes: &[u8], name: &str, thresh: Option<f64>) -> String {
    let e = octomap_from_bytes(bytes, Path::new(name), thresh).expect_err("a bad file is refused").to_string();
    assert!(e.starts_with(name), "{e}");
    assert!(!e.contains('\n'), "{e}");
    e
}

#[test]
fn bad_files_get_one_line_errors_that_name_the_file() {
    let bt = hand_built_bt();
    let data_at = bt.len() - 2 * 16;
    // Truncated anywhere in the stream.
    for cut in data_at..bt.len() {
        let e = error_of(&bt[..cut], "lab.bt", None);
        assert!(e.contains("node stream ends after") && e.contains("of 20 nodes"), "{e}");
    }
    assert!(error_of(&bt[..data_at + 3], "lab.bt", None).contains("ends after 2 of 20 nodes"));
    // Trailing bytes.
    let mut long = bt.clone();
    long.push(0);
    assert!(error_of(&long, "lab.bt", None).contains("1 bytes follow the end of the node stream"));
    // The header's text edited (the node stream after it kept as it is).
    let replace = |from: &str, to: &str| {
        let s = String::from_utf8_lossy(&bt[..data_at]).replace(from, to);
        let mut b = s.into_bytes();
        b.extend_from_slice(&bt[data_at..]);
        b
    };
    // A size that disagrees with the nodes.
    assert!(error_of(&replace("size 20", "size 21"), "lab.bt", None).contains("size: says 21 nodes; the node stream holds 20"));
    // Unknown id, missing keys, bad resolutions, bad magic, no data line.
    assert!(error_of(&replace("id OcTree", "id ColorOcTree"), "lab.bt", None).contains("id: \"ColorOcTree\""));
    assert!(error_of(&replace("id OcTree", ""), "lab.bt", None).contains("id: is missing"));
    assert!(error_of(&replace("size 20", ""), "lab.bt", None).contains("size: is missing"));
    assert!(error_of(&replace("size 20", "size -3"), "lab.bt", None).contains("size: \"-3\""));
    for res in ["0", "-0.1", "nan", "inf", "x"] {
        let e = error_of(&replace("res 0.25", &format!("res {res}")), "lab.bt", None);
        assert!(e.contains("res: "), "{e}");
    }
    assert!(error_of(&replace("res 0.25", ""), "lab.bt", None).contains("res: is missing"));
    assert!(error_of(&replace("# Octomap OcTree binary file", "# Octomap"), "lab.bt", None).contains("first line"));
    assert!(error_of(&bt[..data_at - 5], "lab.bt", None).contains("ends before its data line"));
    assert!(error_of(b"", "lab.bt", None).contains("first line"));
    // A .bt takes no threshold; an .ot's must lie in [0, 1].
    assert!(error_of(&bt, "lab.bt", Some(0.6)).contains("occupied_thresh"));
    assert!(error_of(&hand_built_ot(), "lab.ot", Some(1.5)).contains("occupied_thresh: 1.5 is outside [0, 1]"));
    // Deeper than 16: the depth-15 node's child 3 made inner.
    let mut deep = bt.clone();
    let n = deep.len();
    deep[n - 2] = 0xC0;
    deep.extend_from_slice(&[0x01, 0x00]);
    assert!(error_of(&deep, "lab.bt", None).contains("nests deeper than 16"));
    // An empty tree.
    let empty = header("# Octomap OcTree binary file", "id OcTree\nsize 0\nres 0.1\n");
    assert!(error_of(&empty, "lab.bt", None).contains("holds no known leaf"));
    // .ot: truncated, trailing, too deep, NaN, size.
    let ot = hand_built_ot();
    let ot_data = ot.len() - 5 * 20;
    for cut in ot_data..ot.len() {
        assert!(error_of(&ot[..cut], "lab.ot", None).contains("node stream ends after"));
    }
    let mut long = ot.clone();
    long.extend_from_slice(&[1, 2, 3]);
    assert!(error_of(&long, "lab.ot", None).contains("3 bytes follow"));
    let mut nan = ot.clone();
    let at = ot.len() - 5;
    nan[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(error_of(&nan, "lab.ot", None).contains("NaN"));
    // An .ot leaf at depth 16 given a child.
    let mut deep = header("# Octomap OcTree file", "id OcTree\nsize 18\nres 0.25\n");
    for _ in 0..17 {
        ot_node(&mut deep, 0.0, 0x01);
    }
    ot_node(&mut deep, 0.0, 0);
    assert!(error_of(&deep, "lab.ot", None).contains("nests deeper than 16"));
    // A root leaf covers the whole key space: more cells than any map may have.
    let mut root = header("# Octomap OcTree file", "id OcTree\nsize 1\nres 0.25\n");
    ot_node(&mut root, 1.0, 0);
    assert!(error_of(&root, "lab.ot", None).contains("cells"));
}

/// A node of one block's size with no known leaf (OctoMap never writes one; a file may) whose keys
/// lie before the map's first known leaf: the block stays unknown, the map is the leaf's.
#[test]
fn an_empty_block_sized_node_outside_the_known_leaves_is_skipped() {
    let mut bytes = header("# Octomap OcTree binary file", "id OcTree\nsize 15\nres 0.1\n");
    bytes.extend_from_slice(&[0x00, 0xC0]); // root: child 7 inner
    for _ in 1..12 {
        bytes.extend_from_slice(&[0x03, 0x00]); // depths 1-11: child 0 inner
    }
    bytes.extend_from_slice(&[0x03, 0x40]); // depth 12: child 0 inner, child 7 a free leaf of 8^3 keys
    bytes.extend_from_slice(&[0x00, 0x00]); // depth 13: no known child
    let map = octomap_from_bytes(&bytes, Path::new("empty.bt"), None).expect("the free leaf is a map");
    assert_eq!(map.size, [8, 8, 8]);
    assert!(map.cells.iter().all(|&c| c == F));
    assert!((map.origin.x - 0.8).abs() < 1e-12, "{:?}", map.origin);
}

#[test]
fn random_bytes_after_a_header_never_panic() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for magic in ["# Octomap OcTree binary file", "# Octomap OcTree file"] {
        for _ in 0..2000 {
            let size = rng.random_range(0..200u32);
            let mut b = header(magic, &format!("id OcTree\nsize {size}\nres 0.1\n"));
            let n = rng.random_range(0..400);
            b.extend((0..n).map(|_| rng.random::<u8>()));
            let _ = octomap_from_bytes(&b, Path::new("random.bt"), None);
        }
    }
}

fn write_scene(dir: &Path, map_block: &str) -> std::path::PathBuf {
    let text = format!(r#"{{"dims": 3, "targets": [{{"position": [0.6, 0.6, 0.6], "radius": 0.1}}], "map": {map_block}}}"#);
    let path = dir.join("scene.json");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_scene_names_an_octomap_and_takes_its_extent_as_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let map = random_key_map(3);
    std::fs::create_dir(dir.path().join("maps")).unwrap();
    std::fs::write(dir.path().join("maps/lab.bt"), encode_map(&map, Format::Binary).unwrap()).unwrap();
    std::fs::write(dir.path().join("maps/lab.ot"), encode_map(&map, Format::Full).unwrap()).unwrap();
    let path = write_scene(dir.path(), r#"{"octomap": "maps/lab.bt", "unknown": "free"}"#);
    let scene = Scene::load(&path).unwrap();
    let got = scene.map.as_ref().unwrap();
    assert_eq!(got.cells, map.cells);
    assert_eq!(got.unknown, UnknownAs::Free);
    let e = got.extent();
    assert!((scene.bounds.min - e.min).norm() < 1e-12 && (scene.bounds.max - e.max).norm() < 1e-12);
    assert!(scene.visibility_active());
    // Written back with an absolute path, it reads back the same.
    let again = Scene::from_json_str(&scene.to_json(), "<again>").unwrap();
    assert_eq!(again.map.as_ref().unwrap().cells, map.cells);
    // .ot with a threshold, written back with it.
    let path = write_scene(dir.path(), r#"{"octomap": "maps/lab.ot", "occupied_thresh": 0.7}"#);
    let scene = Scene::load(&path).unwrap();
    assert_eq!(scene.map.as_ref().unwrap().cells, map.cells);
    assert!(scene.to_json().contains("\"occupied_thresh\": 0.7"), "{}", scene.to_json());
    // Errors at the block's keys.
    for (block, want) in [
        (r#"{"octomap": "maps/lab.bt", "resolution": 0.1}"#, "map.resolution"),
        (r#"{"octomap": "maps/lab.bt", "origin": [0, 0, 0]}"#, "map.origin"),
        (r#"{"octomap": "maps/lab.bt", "voxels": "a.npy"}"#, "exactly one of"),
        (r#"{"octomap": "maps/lab.bt", "occupied_thresh": 0.6}"#, "lab.bt: occupied_thresh"),
        (r#"{"voxels": "a.npy", "occupied_thresh": 0.6}"#, "map.occupied_thresh"),
        (r#"{"octomap": "maps/missing.bt"}"#, "missing.bt"),
        (r#"{"octomap": ""}"#, "map.octomap"),
    ] {
        let path = write_scene(dir.path(), block);
        let e = Scene::load(&path).unwrap_err().to_string();
        assert!(e.contains(want), "{block}: {e}");
    }
    let text = r#"{"dims": 2, "targets": [{"position": [0.6, 0.6]}], "map": {"octomap": "maps/lab.bt"}}"#;
    let e = Scene::from_json_str_in(text, "<2d>", dir.path()).unwrap_err().to_string();
    assert!(e.contains("map.octomap") && e.contains("3D map"), "{e}");
}

/// A random 3D scene over an octree map read from its `.bt` bytes (visibility only).
fn octree_scene(seed: u64) -> (Scene, Scene) {
    let base = workloads::random_scene(seed, 3, 0, permap::scene::Profile::Paper);
    let mut scene = workloads::with_random_map(base, seed ^ 0x77);
    scene.factors = scene.factors.with_families(false, false, false);
    scene.sensor.range = 8.0;
    let mut map = random_key_map(seed ^ 0x77);
    map.unknown = scene.map.as_ref().unwrap().unknown;
    let bytes = encode_map(&map, Format::Binary).unwrap();
    let mut tree = octomap_from_bytes(&bytes, Path::new("random.bt"), None).unwrap();
    tree.unknown = map.unknown;
    let mut dense = scene.clone();
    dense.map = Some(Arc::new(tree.to_dense()));
    scene.map = Some(Arc::new(tree));
    (scene, dense)
}

#[test]
fn the_reference_sees_the_octree_as_its_voxels() {
    for seed in 0..6 {
        let (tree, dense) = octree_scene(seed);
        let cands = workloads::random_candidates(&tree, 300, seed);
        let a = permap::model::factors::log_psi_candidates(&tree, &cands);
        let b = permap::model::factors::log_psi_candidates(&dense, &cands);
        assert_eq!(a, b, "seed {seed}");
        assert!(a.iter().any(|&x| x > 0.0), "seed {seed}: the map hides something");
    }
}

/// Every path on the octree against the reference, and the blocked map against the same map kept
/// densely on the same path.
fn check_octree_paths(ev: &mut Evaluator) {
    let mut all = verify::Comparison::default();
    let (mut same, mut differ) = (0usize, 0usize);
    for seed in 0..8 {
        let (tree, dense) = octree_scene(200 + seed);
        let cands = workloads::random_candidates(&tree, 400, seed);
        all.merge(verify::check_candidates(ev, &tree, &cands).unwrap());
        for task in verify::tasks_of(&tree) {
            all.merge(verify::check_utilities(ev, &tree, &cands, task, None).unwrap());
        }
        let a = ev.log_psi_candidates(&tree, &cands).unwrap();
        let b = ev.log_psi_candidates(&dense, &cands).unwrap();
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            if x == y {
                same += 1;
            } else {
                differ += 1;
                let (q, k) = (&cands[i / tree.targets.len()].position, i % tree.targets.len());
                assert!(
                    permap::model::visibility::near_traversal_boundary(&tree, k, q, 1e-6),
                    "seed {seed}: blocked {x} and dense {y} differ away from a traversal boundary"
                );
            }
        }
    }
    println!(
        "{}: {}; blocked = dense at {same} pairs, differing (at traversal boundaries) at {differ}",
        ev.backend().name(),
        all.summary()
    );
    assert!(all.passed(), "{}", all.summary());
    assert!(differ * 100 <= same, "{differ} of {same}");
}

#[test]
fn fast_cpu_on_an_octree_matches_the_reference_and_the_dense_map() {
    check_octree_paths(&mut common::gpu::cpu_evaluator());
}

#[test]
fn gpu_on_an_octree_matches_the_reference_and_the_dense_map() {
    let Some(mut gpu) = common::gpu::shared_gpu("gpu_on_an_octree_matches_the_reference_and_the_dense_map") else {
        return;
    };
    check_octree_paths(&mut gpu);
}

#[test]
fn boxes_fill_blocks_and_compact_back_to_uniform() {
    use permap::scene::cells::{BlockCells, BlockView};
    let size = [20, 9, 17];
    let mut b = BlockCells::uniform(size, [3, 0, 5], Cell::Unknown);
    let mut dense = vec![Cell::Unknown; 20 * 9 * 17];
    let boxes =
        [([0, 0, 0], [20, 9, 17], Cell::Free), ([3, 1, 2], [11, 9, 16], Cell::Occupied), ([5, 0, 3], [13, 8, 11], Cell::Free)];
    for (lo, hi, s) in boxes {
        b.fill_box(lo, hi, s);
        for k in lo[2]..hi[2] {
            for j in lo[1]..hi[1] {
                for i in lo[0]..hi[0] {
                    dense[(k * 9 + j) * 20 + i] = s;
                }
            }
        }
    }
    let before = b.allocated_blocks();
    b.compact();
    assert!(b.allocated_blocks() <= before);
    let store = CellStore::Blocks(b);
    assert_eq!(store, dense);
    assert_eq!(store, CellStore::Dense(dense.clone()));
    // Block (1, 0, 1) of the 3 x 2 x 3 block grid, map cells [5, 13) x [0, 8) x [3, 11), was
    // set whole by the box of free cells last: it is one uniform entry.
    let CellStore::Blocks(b) = &store else { unreachable!() };
    assert!(matches!(b.block(7), BlockView::Uniform(Cell::Free)));
    // Block 0 holds margin cells (unknown) and map cells (free): stored cell by cell.
    assert!(matches!(b.block(0), BlockView::Cells(_)));
}

#[test]
fn the_3d_office_example_loads_and_the_fast_cpu_path_matches_the_reference_over_it() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/scenes/office3d.json");
    let scene = Scene::load(&path).unwrap();
    let map = scene.map.as_ref().unwrap();
    assert_eq!(map.size, [380, 220, 80]);
    assert!(matches!(map.cells, CellStore::Blocks(_)));
    for t in &scene.targets {
        assert!(map.is_free_at(&t.position), "target at {:?} is not in free space", t.position);
    }
    let cands: Vec<_> =
        workloads::random_candidates(&scene, 600, 3).into_iter().filter(|c| map.is_free_at(&c.position)).collect();
    assert!(cands.len() > 50, "{} candidates in free space", cands.len());
    let c = verify::check_candidates(&mut common::gpu::cpu_evaluator(), &scene, &cands).unwrap();
    println!("office3d, {} candidates: {}", cands.len(), c.summary());
    assert!(c.passed(), "{}", c.summary());
}

/// Where the GPU cannot hold a map (a storage-binding limit below the map's clearance field, the
/// field kept in a buffer), `gpu` refuses the request naming the limit and `auto` gives the fast
/// CPU path's values and records why; the same limit holds the scene without its map.
#[test]
fn a_map_the_gpu_cannot_hold_runs_on_the_fast_cpu_path_under_auto() {
    let (tree, _) = octree_scene(17);
    let cands = workloads::random_candidates(&tree, 300, 17);
    let want = common::gpu::cpu_evaluator().log_psi_candidates(&tree, &cands).unwrap();
    let mut options = common::gpu::test_options().max_binding_bytes(2048);
    options.map_in_buffer = true;
    let test = "a_map_the_gpu_cannot_hold";
    let Some(mut gpu) = common::gpu::gpu_evaluator_with(test, options) else { return };
    let mut no_map = tree.clone();
    no_map.map = None;
    gpu.log_psi_candidates(&no_map, &cands).expect("the scene without its map fits the limit");
    let err = gpu.log_psi_candidates(&tree, &cands).unwrap_err();
    assert!(matches!(err, permap::PermapError::DoesNotFit(_)) && err.to_string().contains("the map's cells"), "{err}");
    let mut auto = Evaluator::with_options(permap::BackendChoice::Auto, options).unwrap();
    assert_eq!(auto.log_psi_candidates(&tree, &cands).unwrap(), want, "auto gives the fast CPU path's values");
    assert!(auto.fallbacks().iter().any(|f| f.contains("the map's cells")), "{:?}", auto.fallbacks());
    assert!(auto.uses_gpu(), "a map too large for the device does not give the device up");
}

#[test]
fn far_edge_blocks_of_one_state_become_uniform_and_the_pool_stays_compact() {
    // 20 × 20 × 12 cells: the blocks at the far edges hold 4 of the map's cells along those axes
    // and unknown beyond. All free but one occupied cell near the start and one in the far corner
    // block, so every other edge block is uniform over its stored cells and leaves the pool.
    let (nx, ny, nz) = (20, 20, 12);
    let mut cells = vec![F; nx * ny * nz];
    cells[(3 * ny + 3) * nx + 3] = O;
    cells[(10 * ny + 17) * nx + 17] = O;
    let map = OccupancyMap::new(3, [nx, ny, nz], Vec3::new(0.0, 0.0, 0.0), 0.1, cells).unwrap();
    for format in [Format::Binary, Format::Full] {
        let bytes = encode_map(&map, format).unwrap();
        let back = octomap_from_bytes(&bytes, Path::new("edge.bt"), None).unwrap();
        let CellStore::Blocks(b) = &back.cells else { panic!("an octomap is kept in blocks") };
        assert_eq!(b.allocated_blocks(), 2, "{format:?}");
        assert_eq!(back.cells, map.cells, "{format:?}");
    }
}
