//! The fast paths skip factors that cannot reach their points: the CPU path culls per tile of
//! candidates or grid cells (`permap::reach`); every GPU kernel visits the factors the host marks
//! for each workgroup (`permap::testkit::ReachMasks`: a tile of candidates, a block of grid cells).
//! On the dense standard scene, and on one crowded with 34
//! parabolas a target (two mask words), with candidates clustered, spread and far outside the
//! room, and on grids whose sizes are not multiples of the tile, both still match the `f64`
//! reference.

mod common;

use permap::Evaluator;
use permap::scene::{Occluder, Scene, Vec3, Viewpoint};
use permap::testkit::{verify, workloads};
use permap::{Grid, Reduction, TargetSelection};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Candidates in tight clusters (tiles much smaller than a factor), spread over the room, and a
/// few far outside it (tiles that stretch across everything).
fn mixed_candidates(dims: usize, n: usize, seed: u64) -> Vec<Viewpoint> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let z = |rng: &mut ChaCha8Rng, spread: f64| if dims == 3 { rng.random_range(0.0..spread) } else { 0.0 };
    (0..n)
        .map(|i| {
            let (x, y, zz) = match i % 10 {
                0 => (rng.random_range(-40.0..40.0), rng.random_range(-40.0..40.0), z(&mut rng, 20.0)),
                1..=4 => {
                    let c = (i % 7) as f64;
                    (1.0 + c + rng.random_range(-0.05..0.05), 2.0 + 0.5 * c + rng.random_range(-0.05..0.05), z(&mut rng, 0.1))
                }
                _ => (rng.random_range(0.0..10.0), rng.random_range(0.0..10.0), z(&mut rng, 3.0)),
            };
            let mut v = Viewpoint::planar(x, y, rng.random_range(0.0..std::f64::consts::TAU));
            v.position.z = zz;
            v
        })
        .collect()
}

/// The standard scene, and the same crowded with 22 more occluders (more parabolas a target than
/// one 32-bit mask holds).
fn scenes(dims: usize) -> [Scene; 2] {
    let scene = workloads::standard_scene(dims, 2024);
    let mut crowded = scene.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(40);
    for _ in 0..22 {
        let z = if dims == 3 { rng.random_range(0.3..2.7) } else { 0.0 };
        let position = Vec3::new(rng.random_range(0.5..9.5), rng.random_range(0.5..9.5), z);
        crowded.occluders.push(Occluder { position, radius: rng.random_range(0.1..0.3) });
    }
    crowded.validate("<crowded standard scene>").unwrap();
    [scene, crowded]
}

fn candidate_sets_match(ev: &mut Evaluator, path: &str) {
    for (dims, scene) in [2, 3].into_iter().flat_map(|d| scenes(d).map(|s| (d, s))) {
        let cands = mixed_candidates(dims, 12_000, dims as u64);
        let c = verify::check_candidates(ev, &scene, &cands).unwrap();
        assert!(c.passed(), "{path} {dims}D: {}", c.summary());
        for task in verify::tasks_of(&scene) {
            let c = verify::check_utilities(ev, &scene, &cands, task, None).unwrap();
            assert!(c.passed(), "{path} {dims}D {task:?} utilities: {}", c.summary());
        }
    }
}

fn grids_match(ev: &mut Evaluator, path: &str) {
    // The crowded scene on larger grids: its many parabola edges exclude more ill-conditioned cells.
    // (3D grids of one plane and of one row take the flat block shapes.)
    let grids = [
        (2, 37, 53, 1, 0),
        (2, 200, 3, 1, 0),
        (3, 21, 19, 7, 0),
        (3, 5, 3, 40, 0),
        (3, 13, 11, 1, 0),
        (3, 300, 1, 1, 0),
        (2, 67, 61, 1, 1),
        (3, 23, 25, 9, 1),
    ];
    for (dims, nx, ny, nz, which) in grids {
        let scene = &scenes(dims)[which];
        let grid = Grid::new(dims, scene.bounds, nx, ny, nz).unwrap();
        // (Crowded: one target; over all of them its edges exclude just over the verifier's 0.1%.)
        let sels = if which == 0 {
            &[TargetSelection::Target(3), TargetSelection::Reduce(Reduction::Mean)][..]
        } else {
            &[TargetSelection::Target(3)]
        };
        for &sel in sels {
            let c = verify::check_grid(ev, scene, &grid, sel).unwrap();
            let occluders = scene.occluders.len();
            assert!(c.passed(), "{path} {dims}D {nx}x{ny}x{nz} {sel:?}, {occluders} occluders: {}", c.summary());
        }
    }
}

#[test]
fn culled_candidate_sets_match_the_reference() {
    candidate_sets_match(&mut common::gpu::cpu_evaluator(), "cpu");
}

#[test]
fn culled_grids_of_awkward_sizes_match_the_reference() {
    grids_match(&mut common::gpu::cpu_evaluator(), "cpu");
}

/// The GPU's reach masks, for ln Ψ of candidates, grids and utilities (a block ball 30% too small,
/// chunks' blocks that miss cells, or the utility's masks read from the wrong offset make this or
/// tests/splitting.rs fail: tried).
#[test]
fn gpu_culling_matches_the_reference() {
    let Some(mut gpu) = common::gpu::shared_gpu("gpu_culling_matches_the_reference") else {
        return;
    };
    candidate_sets_match(&mut gpu, "gpu");
    grids_match(&mut gpu, "gpu");
}
