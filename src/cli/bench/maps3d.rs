//! The 3D maps workload of `permap bench`: an OctoMap of some 10^6 known leaves (the test kit's
//! block of buildings, 60 m × 60 m × 6 m at 0.1 m; the log line gives the count) read from its
//! `.bt` bytes, then ln Ψ with the visibility factor and the metric utility with its argmax for candidates in its free space
//! and 10 targets; only the visibility factor is on.

use std::path::Path;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::measure::{BenchConfig, OnRefusal, Push, Row, Workload, median_seconds, pair_rows};
use permap::scene::map_files::octomap::{Format, octomap_from_bytes};
use permap::testkit::octree_worlds::{BENCHMARK_RESOLUTION, benchmark_block};
use permap::{BackendChoice, Evaluator, Result, Scene, Vec3, Viewpoint};

/// The workload's seed.
pub const MAPS3D_SEED: u64 = 2027;

/// The scene over the block's map (`bytes`, its `.bt` file): 10 targets in free space.
fn scene_of(bytes: &[u8], seed: u64) -> Result<Scene> {
    let mut map = octomap_from_bytes(bytes, Path::new("block.bt"), None)?;
    map.unknown = permap::scene::UnknownAs::Occupied;
    let e = map.extent();
    let text = r#"{"dims": 3, "targets": [{"position": [0, 0, 0], "radius": 0.25}], "factors": {"occlusion": {"enabled": false},
        "light": {"enabled": false}, "redundancy": {"enabled": false}}, "sensor": {"range": 12.0}}"#;
    let mut scene = Scene::from_json_str(text, "<maps3d>")?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut t = scene.targets.pop().expect("the template's target");
    while scene.targets.len() < 10 {
        let p = free_point(&map, &e, &mut rng);
        if map.is_free_within(&p, 0.3) {
            t.position = p;
            scene.targets.push(t.clone());
        }
    }
    scene.bounds = e;
    scene.map = Some(std::sync::Arc::new(map));
    scene.factors.visibility.enabled = true;
    scene.factors.visibility.rays = Some(9);
    scene.validate("<maps3d>")?;
    Ok(scene)
}

fn free_point(map: &permap::scene::OccupancyMap, e: &permap::Bounds, rng: &mut ChaCha8Rng) -> Vec3 {
    loop {
        let p = Vec3::new(
            rng.random_range(e.min.x..e.max.x),
            rng.random_range(e.min.y..e.max.y),
            rng.random_range(e.min.z + 0.3..(e.min.z + 2.5).min(e.max.z)),
        );
        if map.is_free_at(&p) {
            return p;
        }
    }
}

/// The 3D maps rows: reading the file (on the CPU, whatever the path), ln Ψ and the utility on
/// every path.
pub fn maps3d_rows(
    config: &BenchConfig,
    evaluators: &mut [(BackendChoice, Evaluator)],
    rows: &mut Vec<Row>,
    log: &mut dyn FnMut(&str),
    push: &Push<'_>,
) -> Result<()> {
    let start = Instant::now();
    let bytes = benchmark_block(MAPS3D_SEED).encode(Format::Binary, BENCHMARK_RESOLUTION)?;
    let scene = scene_of(&bytes, MAPS3D_SEED)?;
    let map = scene.map.as_ref().expect("the scene has its map");
    let leaves = leaf_count(&bytes);
    log(&format!(
        "3D maps workload: a {} byte .bt of {leaves} known leaves, {:?} cells kept in {:.1} MB (made in {:.1} s)",
        bytes.len(),
        map.size,
        map.stored_bytes() as f64 / 1e6,
        start.elapsed().as_secs_f64()
    ));
    if config.workloads.contains(&Workload::Maps3dRead) {
        let s = median_seconds(config.repeats, || {
            std::hint::black_box(octomap_from_bytes(&bytes, Path::new("block.bt"), None)?);
            Ok(())
        })?;
        push(rows, log, BackendChoice::Cpu, Workload::Maps3dRead, bytes.len(), s, leaves as f64, None);
        log(&format!("          reading: {:.1} MB/s", bytes.len() as f64 / s / 1e6));
    }
    let e = map.extent();
    for &n in &config.candidate_sizes {
        let mut rng = ChaCha8Rng::seed_from_u64(MAPS3D_SEED ^ n as u64);
        let cands: Vec<Viewpoint> = (0..n)
            .map(|_| Viewpoint {
                position: free_point(map, &e, &mut rng),
                yaw: rng.random_range(0.0..std::f64::consts::TAU),
                pitch: 0.0,
            })
            .collect();
        // A path that cannot take the request (a software adapter's loop limit, a map larger than
        // the device's buffers) is skipped with its reason, as an absent adapter is.
        let workloads = (Workload::Maps3dPsi, Workload::Maps3dUtility);
        pair_rows(config, evaluators, &scene, &cands, workloads, OnRefusal::Skip, rows, log, push, |_, _, _, _| {})?;
    }
    Ok(())
}

/// The known leaves of a `.bt` file (its free and occupied child codes).
fn leaf_count(bytes: &[u8]) -> usize {
    let data = bytes.windows(5).position(|w| w == b"data\n").map_or(0, |i| i + 5);
    bytes[data..].iter().map(|b| (0..4).filter(|j| matches!((b >> (2 * j)) & 3, 1 | 2)).count()).sum()
}
