//! Every input the fuzzers kept (`fuzz/corpus/`) and every one that once failed
//! (`fuzz/regressions/`) runs through the readers here as in the fuzz targets: a value or a clean
//! error, never a panic, and an accepted scene round-trips through its JSON; the map readers'
//! inputs are checked as their fuzz targets check them.

use std::path::Path;

mod common;

use common::fuzz_inputs as inputs;

/// Runs `check` on the bytes of every input of `target`, naming the inputs that panicked.
fn run_all_bytes(target: &str, check: impl Fn(&[u8]) + std::panic::RefUnwindSafe) {
    let files = inputs(target);
    assert!(!files.is_empty(), "fuzz/corpus/{target} holds the fuzzer's corpus");
    let failed: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let data = std::fs::read(f).unwrap();
            std::panic::catch_unwind(|| check(&data)).err().map(|_| f.display().to_string())
        })
        .collect();
    assert!(failed.is_empty(), "{} of {} {target} inputs panicked: {failed:?}", failed.len(), files.len());
}

/// Runs `check` on every input of `target` that is UTF-8 text.
fn run_all(target: &str, check: impl Fn(&str) + std::panic::RefUnwindSafe) {
    run_all_bytes(target, |data| {
        if let Ok(text) = std::str::from_utf8(data) {
            check(text)
        }
    });
}

#[test]
fn every_kept_scene_input_reads_or_fails_cleanly() {
    run_all("scene_json", |text| {
        if let Ok(scene) = permap::Scene::from_json_str(text, "<fuzz>") {
            let again = permap::Scene::from_json_str(&scene.to_json(), "<again>").expect("a valid scene round-trips");
            assert_eq!(scene.targets.len(), again.targets.len());
        }
    });
}

#[test]
fn every_kept_candidate_input_reads_or_fails_cleanly() {
    run_all("candidate_csv", |text| {
        for dims in [2, 3] {
            if let Ok(cands) = permap::scene::candidates::parse(text, dims, "<fuzz>") {
                assert!(cands.iter().all(|c| c.position.iter().all(|x| x.is_finite()) && c.yaw.is_finite()));
            }
        }
    });
}

#[test]
fn every_kept_ros_map_input_reads_or_fails_cleanly() {
    use permap::scene::map_files::ros::{self, MapMode, RosMapYaml};
    run_all_bytes("ros_map", |data| {
        let (yaml, image) = match data.iter().position(|&b| b == 0) {
            Some(i) => (&data[..i], &data[i + 1..]),
            None => (data, &[][..]),
        };
        let mut metas = Vec::new();
        if let Ok(text) = std::str::from_utf8(yaml)
            && let Ok(meta) = ros::parse_yaml(text, Path::new("/fuzz/map.yaml"))
        {
            assert!(meta.resolution > 0.0 && meta.free_thresh < meta.occupied_thresh);
            metas.push(meta);
        }
        for mode in [MapMode::Trinary, MapMode::Scale, MapMode::Raw] {
            let image = "/fuzz/map.pgm".into();
            metas.push(RosMapYaml {
                image,
                resolution: 0.05,
                origin: [0.0; 3],
                negate: false,
                occupied_thresh: 0.65,
                free_thresh: 0.196,
                mode,
            });
        }
        for meta in &metas {
            if let Ok(map) = ros::decode_image(meta, image, &meta.image) {
                assert_eq!(map.cells.len(), map.size[0] * map.size[1]);
            }
        }
    });
}

#[test]
fn every_kept_npy_input_reads_or_fails_cleanly() {
    run_all_bytes("npy_voxels", |data| {
        let origin = permap::Vec3::zeros();
        if let Ok(map) = permap::scene::map_files::voxels::voxels_from_bytes(data, Path::new("/fuzz/v.npy"), origin, 0.1) {
            assert_eq!(map.cells.len(), map.size.iter().product::<usize>());
        }
    });
}

#[test]
fn every_kept_ply_input_reads_or_fails_cleanly() {
    let bounds = permap::Bounds { min: permap::Vec3::zeros(), max: permap::Vec3::repeat(1.0) };
    run_all_bytes("ply_points", |data| {
        if let Ok(v) = permap::scene::map_files::points::points_from_reader(data, Path::new("/fuzz/p.ply"), &bounds, 0.1) {
            assert!(v.outside <= v.points && v.map.size == [10, 10, 10]);
        }
    });
}

#[test]
fn every_kept_octomap_bt_input_reads_or_fails_cleanly() {
    use permap::scene::map_files::octomap::octomap_from_bytes;
    run_all_bytes("octomap_bt", |data| {
        let Some((size, stream)) = data.split_first_chunk::<2>() else { return };
        let size = u16::from_le_bytes(*size);
        let mut bytes = format!("# Octomap OcTree binary file\nid OcTree\nsize {size}\nres 0.1\ndata\n").into_bytes();
        bytes.extend_from_slice(stream);
        if let Ok(map) = octomap_from_bytes(&bytes, Path::new("/fuzz/map.bt"), None) {
            assert_eq!(map.cells.len(), map.size.iter().product::<usize>());
        }
    });
}

#[test]
fn every_kept_octomap_ot_input_reads_or_fails_cleanly() {
    use permap::scene::map_files::octomap::octomap_from_bytes;
    run_all_bytes("octomap_ot", |data| {
        for thresh in [None, Some(0.7)] {
            if let Ok(map) = octomap_from_bytes(data, Path::new("/fuzz/map.ot"), thresh) {
                assert_eq!(map.cells.len(), map.size.iter().product::<usize>());
            }
        }
    });
}
