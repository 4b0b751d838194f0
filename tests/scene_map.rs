//! The scene's `"map"` block (MAPS.md, SCENE.md): files relative to the scene, the bounds and the
//! visibility switch it implies, its errors (scene errors at `map.<key>`, map errors from the
//! files), and the round trip through `to_json`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use permap::scene::{Cell, MapSource, OccupancyMap, UnknownAs, Vec3};
use permap::{PermapError, Scene};

/// Writes a 4 x 2 map (`maps/office.yaml` + `maps/office.pgm`, 0.5 m cells from (1, 2)) into `dir`.
fn write_ros_map(dir: &Path) -> PathBuf {
    let maps = dir.join("maps");
    std::fs::create_dir_all(&maps).unwrap();
    let mut pgm = b"P5\n4 2\n255\n".to_vec();
    pgm.extend_from_slice(&[0, 254, 254, 205, 254, 254, 254, 254]);
    std::fs::write(maps.join("office.pgm"), pgm).unwrap();
    let yaml = maps.join("office.yaml");
    std::fs::write(
        &yaml,
        "image: office.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    yaml
}

/// A `.npy` bool grid of shape (2, 2, 2), one voxel occupied.
fn write_npy(dir: &Path) -> PathBuf {
    let mut header = "{'descr': '|b1', 'fortran_order': False, 'shape': (2, 2, 2), }".to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&[0, 0, 0, 1, 0, 0, 0, 0]);
    let path = dir.join("room.npy");
    std::fs::write(&path, out).unwrap();
    path
}

fn write_ply(dir: &Path) -> PathBuf {
    let path = dir.join("scan.ply");
    std::fs::write(&path, "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0.5 0.5 0.5\n1.5 1.5 0.2\n").unwrap();
    path
}

fn scene_2d(map: &str, extra: &str) -> String {
    format!(r#"{{"dims": 2, "targets": [{{"position": [2.2, 2.7], "radius": 0.2}}], "map": {map}{extra}}}"#)
}

fn scene_3d(map: &str, extra: &str) -> String {
    format!(r#"{{"dims": 3, "targets": [{{"position": [0.5, 0.5, 1.5], "radius": 0.2}}], "map": {map}{extra}}}"#)
}

#[test]
fn an_occupancy_map_is_found_next_to_the_scene_and_sets_the_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = write_ros_map(dir.path());
    let scene_path = dir.path().join("scene.json");
    std::fs::write(&scene_path, scene_2d(r#"{"occupancy": "maps/office.yaml"}"#, "")).unwrap();
    let s = Scene::load(&scene_path).unwrap();
    let m = s.map.as_ref().expect("the scene has a map");
    assert_eq!((m.dims, m.size, m.origin, m.resolution), (2, [4, 2, 1], Vec3::new(1.0, 2.0, 0.0), 0.5));
    assert_eq!(m.cell(0, 1, 0), Cell::Occupied);
    assert_eq!(m.cell(3, 1, 0), Cell::Unknown);
    assert_eq!(m.unknown, UnknownAs::Occupied);
    assert_eq!(m.source, MapSource::Occupancy { yaml: std::path::absolute(&yaml).unwrap() });
    // No bounds given: the map's extent.
    assert_eq!((s.bounds.min, s.bounds.max), (Vec3::new(1.0, 2.0, 0.0), Vec3::new(3.0, 3.0, 0.0)));
    assert!(s.factors.visibility.enabled && s.visibility_active());
    assert_eq!((s.factors.visibility.delta, s.visibility_rays()), (3.0, 8));

    // The same text read from elsewhere finds the files through the base folder given.
    let text = std::fs::read_to_string(&scene_path).unwrap();
    assert_eq!(Scene::from_json_str_in(&text, "scene.json", dir.path()).unwrap(), s);
    // And an absolute path needs none.
    let abs = scene_2d(&format!(r#"{{"occupancy": {:?}, "unknown": "free"}}"#, yaml.display().to_string()), "");
    let s2 = Scene::from_json_str(&abs, "abs.json").unwrap();
    assert_eq!(s2.map.as_ref().unwrap().unknown, UnknownAs::Free);
    assert_eq!(s2.map.as_ref().unwrap().cells, m.cells);
}

#[test]
fn given_bounds_and_switches_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    write_ros_map(dir.path());
    let extra =
        r#", "bounds": {"min": [0, 0], "max": [5, 5]}, "factors": {"visibility": {"enabled": false, "delta": 1.5, "rays": 16}}"#;
    let s = Scene::from_json_str_in(&scene_2d(r#"{"occupancy": "maps/office.yaml"}"#, extra), "s.json", dir.path()).unwrap();
    assert_eq!(s.bounds.max, Vec3::new(5.0, 5.0, 0.0));
    assert!(!s.factors.visibility.enabled && !s.visibility_active());
    assert_eq!((s.factors.visibility.delta, s.visibility_rays()), (1.5, 16));
}

#[test]
fn voxel_and_point_maps_load_in_3d() {
    let dir = tempfile::tempdir().unwrap();
    write_npy(dir.path());
    write_ply(dir.path());
    let s = Scene::from_json_str_in(
        &scene_3d(r#"{"voxels": "room.npy", "origin": [-1, 0, 0.5], "resolution": 1.0, "unknown": "free"}"#, ""),
        "v.json",
        dir.path(),
    )
    .unwrap();
    let m = s.map.as_ref().unwrap();
    assert_eq!((m.size, m.origin, m.unknown), ([2, 2, 2], Vec3::new(-1.0, 0.0, 0.5), UnknownAs::Free));
    assert_eq!(m.cell(1, 1, 0), Cell::Occupied);
    assert_eq!((s.bounds.min, s.bounds.max), (Vec3::new(-1.0, 0.0, 0.5), Vec3::new(1.0, 2.0, 2.5)));
    assert_eq!(s.visibility_rays(), 9);

    let bounds = r#", "bounds": {"min": [0, 0, 0], "max": [2, 2, 2]}"#;
    let s =
        Scene::from_json_str_in(&scene_3d(r#"{"points": "scan.ply", "resolution": 1.0}"#, bounds), "p.json", dir.path()).unwrap();
    let m = s.map.as_ref().unwrap();
    assert_eq!(m.size, [2, 2, 2]);
    let occupied: Vec<usize> = (0..8).filter(|&n| m.cells[n] == Cell::Occupied).collect();
    assert_eq!(occupied, vec![0, 3]);
}

#[test]
fn scenes_with_maps_round_trip_through_json() {
    let dir = tempfile::tempdir().unwrap();
    write_ros_map(dir.path());
    write_npy(dir.path());
    write_ply(dir.path());
    let scenes = [
        scene_2d(r#"{"occupancy": "maps/office.yaml", "unknown": "free"}"#, ""),
        scene_2d(r#"{"occupancy": "maps/office.yaml"}"#, r#", "factors": {"visibility": {"enabled": false, "rays": 4}}"#),
        scene_3d(r#"{"voxels": "room.npy", "origin": [0.1, 0.2, 0.3], "resolution": 0.7}"#, ""),
        scene_3d(r#"{"points": "scan.ply", "resolution": 0.3}"#, r#", "bounds": {"min": [0, 0, 0], "max": [2, 2, 2]}"#),
    ];
    for text in scenes {
        let s = Scene::from_json_str_in(&text, "s.json", dir.path()).unwrap();
        let json = s.to_json();
        assert!(json.contains(&dir.path().display().to_string()), "the map block holds the absolute path: {json}");
        // Read from another folder: the absolute paths still lead to the files.
        let again = Scene::from_json_str_in(&json, "again.json", Path::new("/")).unwrap();
        assert_eq!(again, s, "{text}");
    }
}

#[test]
fn a_map_built_in_code_is_left_out_of_the_json() {
    let mut s = Scene::from_json_str(r#"{"dims": 2, "targets": [{"position": [0.5, 0.5], "radius": 0.2}]}"#, "s.json").unwrap();
    let map = OccupancyMap::new(2, [2, 1, 1], Vec3::zeros(), 1.0, vec![Cell::Free, Cell::Occupied]).unwrap();
    s.map = Some(Arc::new(map));
    s.factors.visibility.enabled = true;
    s.factors.visibility.delta = 2.5;
    s.validate("code").unwrap();
    let json = s.to_json();
    assert!(!json.contains("\"map\""), "{json}");
    let again = Scene::from_json_str(&json, "again.json").unwrap();
    assert!(again.map.is_none() && !again.factors.visibility.enabled);
    assert_eq!(again.factors.visibility.delta, 2.5);
}

/// A bad scene: its text, the JSON path the error must start with, and a fragment of the message.
fn check_scene_error(dir: &Path, text: &str, path: &str, says: &str) {
    match Scene::from_json_str_in(text, "bad.json", dir) {
        Err(e @ PermapError::Scene { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.starts_with(&format!("bad.json: {path}")) && msg.contains(says),
                "{text}\ngot {msg:?}, expected {path}: ..{says}.."
            );
        }
        other => panic!("{text}\nexpected a scene error at {path}, got {other:?}"),
    }
}

#[test]
fn every_bad_map_block_is_a_scene_error_at_its_key() {
    let dir = tempfile::tempdir().unwrap();
    write_ros_map(dir.path());
    write_npy(dir.path());
    write_ply(dir.path());
    let d = dir.path();
    let occ = r#"{"occupancy": "maps/office.yaml"}"#;
    let bounds3 = r#", "bounds": {"min": [0, 0, 0], "max": [2, 2, 2]}"#;
    let cases: Vec<(String, &str, &str)> = vec![
        (scene_2d(r#"{}"#, ""), "map", "exactly one of"),
        (scene_2d(r#"{"occupancy": "maps/office.yaml", "voxels": "room.npy"}"#, ""), "map", "exactly one of"),
        (scene_2d(r#"{"occupancy": ""}"#, ""), "map.occupancy", "is empty"),
        (scene_2d(r#"{"occupancy": "maps/office.yaml", "origin": [0, 0]}"#, ""), "map.origin", "YAML file"),
        (scene_2d(r#"{"occupancy": "maps/office.yaml", "resolution": 0.1}"#, ""), "map.resolution", "YAML file"),
        (scene_2d(r#"{"occupancy": "maps/office.yaml", "unknown": "maybe"}"#, ""), "map.unknown", "unknown variant"),
        (scene_2d(r#"{"occupancy": "maps/office.yaml", "colour": 1}"#, ""), "map", "unknown field"),
        (
            scene_2d(r#"{"voxels": "room.npy", "origin": [0, 0, 0], "resolution": 1}"#, ""),
            "map.voxels",
            "2D scene takes \"occupancy\"",
        ),
        (scene_2d(r#"{"points": "scan.ply", "resolution": 1}"#, ""), "map.points", "2D scene takes \"occupancy\""),
        (scene_3d(occ, ""), "map.occupancy", "3D scene takes"),
        (scene_3d(r#"{"voxels": "room.npy", "resolution": 1}"#, ""), "map.origin", "is missing"),
        (scene_3d(r#"{"voxels": "room.npy", "origin": [0, 0, 0]}"#, ""), "map.resolution", "is missing"),
        (scene_3d(r#"{"voxels": "room.npy", "origin": [0, 0], "resolution": 1}"#, ""), "map.origin", "2 components"),
        (scene_3d(r#"{"voxels": "room.npy", "origin": [0, 0, 0], "resolution": 0}"#, ""), "map.resolution", "must be > 0"),
        (scene_3d(r#"{"voxels": "room.npy", "origin": [0, 0, 0], "resolution": -1}"#, ""), "map.resolution", "must be > 0"),
        (scene_3d(r#"{"points": "scan.ply", "resolution": 1}"#, ""), "bounds", "is missing; a points map"),
        (scene_3d(r#"{"points": "scan.ply"}"#, bounds3), "map.resolution", "is missing"),
        (scene_3d(r#"{"points": "scan.ply", "resolution": 1, "origin": [0, 0, 0]}"#, bounds3), "map.origin", "bounds.min"),
        (
            scene_3d(r#"{"points": "scan.ply", "resolution": 1}"#, r#", "bounds": {"min": [0, 0, 0], "max": [2, 0, 2]}"#),
            "bounds.max[1]",
            "positive size",
        ),
        (scene_2d(occ, r#", "factors": {"visibility": {"delta": -1}}"#), "factors.visibility.delta", "negative"),
        (scene_2d(occ, r#", "factors": {"visibility": {"rays": 0}}"#), "factors.visibility.rays", "outside 1..=64"),
        (scene_2d(occ, r#", "factors": {"visibility": {"rays": 65}}"#), "factors.visibility.rays", "outside 1..=64"),
        (
            r#"{"dims": 2, "targets": [{"position": [1, 1]}], "factors": {"visibility": {"enabled": true}}}"#.to_string(),
            "factors.visibility.enabled",
            "has no map",
        ),
    ];
    for (text, path, says) in cases {
        check_scene_error(d, &text, path, says);
    }
}

#[test]
fn errors_in_the_map_files_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = write_ros_map(dir.path());
    // A missing file, resolved against the scene's folder.
    let r = Scene::from_json_str_in(&scene_2d(r#"{"occupancy": "maps/none.yaml"}"#, ""), "s.json", dir.path());
    match r {
        Err(PermapError::Map { file, key, .. }) => {
            assert_eq!((file, key.as_str()), (std::path::absolute(dir.path().join("maps/none.yaml")).unwrap(), "(file)"));
        }
        other => panic!("expected a map error, got {other:?}"),
    }
    // A bad key in the YAML.
    std::fs::write(&yaml, "image: office.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\n")
        .unwrap();
    let msg = Scene::from_json_str_in(&scene_2d(r#"{"occupancy": "maps/office.yaml"}"#, ""), "s.json", dir.path())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("office.yaml: free_thresh: is missing"), "{msg}");
}

#[test]
fn a_scene_built_in_code_with_a_map_of_other_dims_is_refused() {
    let mut s = Scene::from_json_str(r#"{"dims": 3, "targets": [{"position": [1, 1, 1]}]}"#, "s.json").unwrap();
    s.map = Some(Arc::new(OccupancyMap::new(2, [1, 1, 1], Vec3::zeros(), 1.0, vec![Cell::Free]).unwrap()));
    let msg = s.validate("code").unwrap_err().to_string();
    assert!(msg.starts_with("code: map: is a 2D map in a 3D scene"), "{msg}");
}

#[test]
fn the_office_example_loads_with_its_targets_in_free_space() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let s = Scene::load(root.join("examples/scenes/office.json")).unwrap();
    let m = s.map.as_ref().unwrap();
    assert_eq!((m.size, m.origin, m.resolution), ([400, 240, 1], Vec3::zeros(), 0.05));
    assert_eq!((s.bounds.min, s.bounds.max), (Vec3::zeros(), Vec3::new(20.0, 12.0, 0.0)));
    assert!(s.visibility_active());
    s.check_task(permap::Task::Semantic).unwrap();
    let at = |x: f64, y: f64| m.cell_of(&Vec3::new(x, y, 0.0)).map(|[i, j, k]| m.cell(i, j, k));
    // Outside the building, the corridor, a partition between rooms, a door in the corridor wall.
    assert_eq!(at(0.2, 0.2), Some(Cell::Unknown));
    assert_eq!(at(10.0, 6.0), Some(Cell::Free));
    assert_eq!(at(6.5, 3.5), Some(Cell::Occupied));
    assert_eq!(at(2.5, 5.0), Some(Cell::Free));
    assert_eq!(at(4.0, 5.0), Some(Cell::Occupied));
    // Every cell that a target's disc (grown by a cell) touches is free.
    for (k, t) in s.targets.iter().enumerate() {
        let r = t.radius + m.resolution;
        let mut steps = 0;
        for dx in -10..=10 {
            for dy in -10..=10 {
                let p = t.position + Vec3::new(dx as f64, dy as f64, 0.0) * (r / 10.0);
                if (p - t.position).norm() <= r {
                    assert_eq!(at(p.x, p.y), Some(Cell::Free), "targets[{k}] at {p:?}");
                    steps += 1;
                }
            }
        }
        assert!(steps > 300);
    }
    assert_eq!(s.targets.len(), 5);
}
