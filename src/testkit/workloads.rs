//! Seeded synthetic workloads: the standard benchmark scene and its candidates, and the random
//! scenes and candidates that verification runs on.

use nalgebra::Matrix3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::scene::{
    Bounds, FactorConfig, Light, LightConfig, Occluder, OcclusionConfig, Profile, RedundancyConfig, Scene, SensorConfig, Target,
    Vec3, Viewpoint, identity_block,
};

/// Seed of the standard workload.
pub const STANDARD_SEED: u64 = 2024;

/// The standard workload's scene in `dims` dimensions (targets with a semantic belief too).
pub fn standard_scene(dims: usize, seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let height = if dims == 3 { 3.0 } else { 0.0 };
    let bounds = Bounds { min: Vec3::zeros(), max: Vec3::new(10.0, 10.0, height) };
    let point = |rng: &mut ChaCha8Rng| {
        Vec3::new(
            rng.random_range(0.5..9.5),
            rng.random_range(0.5..9.5),
            if dims == 3 { rng.random_range(0.3..2.7) } else { 0.0 },
        )
    };
    let classes = 4;
    let targets: Vec<Target> = (0..10)
        .map(|_| {
            let mut probs: Vec<f64> = (0..classes).map(|_| rng.random_range(0.1..1.0)).collect();
            let sum: f64 = probs.iter().sum();
            probs.iter_mut().for_each(|p| *p /= sum);
            let s = rng.random_range(0.05..0.5);
            let mut covariance = identity_block(dims) * s;
            covariance[(0, 1)] = 0.3 * s;
            covariance[(1, 0)] = 0.3 * s;
            Target { position: point(&mut rng), radius: rng.random_range(0.1..0.3), covariance, class_probs: Some(probs) }
        })
        .collect();
    let occluders: Vec<Occluder> =
        (0..10).map(|_| Occluder { position: point(&mut rng), radius: rng.random_range(0.2..0.5) }).collect();
    let lights = vec![
        Light::Point { position: point(&mut rng) },
        Light::Directional { direction: Vec3::new(0.6, -0.8, if dims == 3 { -0.3 } else { 0.0 }).normalize() },
    ];
    let previous_poses: Vec<Viewpoint> = (0..50)
        .map(|_| Viewpoint { position: point(&mut rng), yaw: rng.random_range(0.0..std::f64::consts::TAU), pitch: 0.0 })
        .collect();
    let scene = Scene {
        dims,
        bounds,
        targets,
        occluders,
        lights,
        previous_poses,
        factors: FactorConfig::default(),
        sensor: SensorConfig::default(),
        map: None,
    };
    scene.validate("<standard workload>").expect("the standard workload is a valid scene");
    scene
}

/// `n` seeded candidates uniform in the scene's bounds with uniform headings.
pub fn standard_candidates(scene: &Scene, n: usize, seed: u64) -> Vec<Viewpoint> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let b = scene.bounds;
    (0..n)
        .map(|_| {
            let mut p = Vec3::zeros();
            for i in 0..scene.dims {
                p[i] = rng.random_range(b.min[i]..b.max[i]);
            }
            Viewpoint { position: p, yaw: rng.random_range(0.0..std::f64::consts::TAU), pitch: 0.0 }
        })
        .collect()
}

/// Factor evaluations per (candidate or cell, target) of a scene: occluders + lights + poses.
pub fn factors_per_pair(scene: &Scene) -> usize {
    scene.occluders.len() + scene.lights.len() + scene.previous_poses.len()
}

/// The three family switches of ablation `index` (0..8): bit 0 occlusion, 1 light, 2 redundancy.
pub fn ablation(index: usize) -> (bool, bool, bool) {
    (index & 1 != 0, index & 2 != 0, index & 4 != 0)
}

fn uniform_in(rng: &mut ChaCha8Rng, b: &Bounds, dims: usize, margin: f64) -> Vec3 {
    let mut p = Vec3::zeros();
    for i in 0..dims {
        p[i] = rng.random_range(b.min[i] - margin..=b.max[i] + margin);
    }
    p
}

fn random_covariance(rng: &mut ChaCha8Rng, dims: usize) -> Matrix3<f64> {
    let mut a = Matrix3::zeros();
    for i in 0..dims {
        for j in 0..dims {
            a[(i, j)] = rng.random_range(-0.7..0.7);
        }
    }
    let mut p = a * a.transpose();
    for i in 0..dims {
        p[(i, i)] += rng.random_range(0.02..0.5);
    }
    // exact symmetry
    (p + p.transpose()) * 0.5
}

fn random_belief(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    let mut x: Vec<f64> = (0..n).map(|_| if rng.random_bool(0.1) { 0.0 } else { rng.random_range(0.01..1.0) }).collect();
    if x.iter().all(|&v| v == 0.0) {
        x[0] = 1.0;
    }
    let s: f64 = x.iter().sum();
    x.iter_mut().for_each(|v| *v /= s);
    x
}

/// A random valid scene: `dims` 2 or 3, 1..5 targets, 0..12 occluders, 0..3 lights (point and
/// directional), 0..60 previous poses, random widths and strengths, the given ablation (0..8) and
/// profile, beliefs over 2..16 classes, and sometimes far from the coordinate origin.
pub fn random_scene(seed: u64, dims: usize, ablation_index: usize, profile: Profile) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centre = if rng.random_bool(0.3) {
        Vec3::new(
            rng.random_range(-2000.0..2000.0),
            rng.random_range(-2000.0..2000.0),
            if dims == 3 { rng.random_range(-500.0..500.0) } else { 0.0 },
        )
    } else {
        Vec3::zeros()
    };
    let half = rng.random_range(2.0..10.0);
    let mut min = centre - Vec3::repeat(half);
    let mut max = centre + Vec3::repeat(half);
    if dims == 2 {
        min.z = 0.0;
        max.z = 0.0;
    }
    let bounds = Bounds { min, max };
    let n_classes = rng.random_range(2..=16);
    let n_targets = rng.random_range(1..=5);
    let targets: Vec<Target> = (0..n_targets)
        .map(|_| Target {
            position: uniform_in(&mut rng, &bounds, dims, 0.0),
            radius: rng.random_range(0.02..0.5),
            covariance: random_covariance(&mut rng, dims),
            class_probs: Some(random_belief(&mut rng, n_classes)),
        })
        .collect();
    let far_from_targets = |p: &Vec3| targets.iter().all(|t| (t.position - p).norm() > 1e-3);
    let mut occluders = Vec::new();
    for _ in 0..rng.random_range(0..=12) {
        let p = uniform_in(&mut rng, &bounds, dims, 0.0);
        if far_from_targets(&p) {
            occluders.push(Occluder { position: p, radius: rng.random_range(0.02..1.0) });
        }
    }
    let mut lights = Vec::new();
    for _ in 0..rng.random_range(0..=3) {
        if rng.random_bool(0.5) {
            let p = uniform_in(&mut rng, &bounds, dims, 3.0);
            if far_from_targets(&p) {
                lights.push(Light::Point { position: p });
            }
        } else {
            let mut d = Vec3::zeros();
            for i in 0..dims {
                d[i] = rng.random_range(-1.0..1.0);
            }
            if d.norm() > 0.1 {
                lights.push(Light::Directional { direction: d.normalize() });
            }
        }
    }
    let previous_poses = (0..rng.random_range(0..=60))
        .map(|_| {
            let p = uniform_in(&mut rng, &bounds, dims, 0.0);
            Viewpoint { position: p, yaw: rng.random_range(0.0..6.3), pitch: 0.0 }
        })
        .collect();
    let (occ, light, red) = ablation(ablation_index);
    let factors = FactorConfig {
        occlusion: OcclusionConfig {
            enabled: occ,
            delta: rng.random_range(0.5..5.0),
            width: if rng.random_bool(0.5) { None } else { Some(rng.random_range(0.2..3.0)) },
        },
        light: LightConfig { enabled: light, delta: rng.random_range(0.5..5.0), width: rng.random_range(0.5..4.0) },
        redundancy: RedundancyConfig { enabled: red, delta: rng.random_range(0.5..5.0), sigma: rng.random_range(0.05..1.0) },
        visibility: FactorConfig::default().visibility,
        profile,
        psi_power: 1,
    };
    let sensor = SensorConfig {
        range: rng.random_range(2.0..12.0),
        // The default minimum range (no draw, so the scenes' other draws stay as they were): the
        // candidates near a target fall inside it too.
        min_range: SensorConfig::default().min_range,
        fov_deg: rng.random_range(40.0..360.0),
        vfov_deg: rng.random_range(30.0..150.0),
        sigma_range: rng.random_range(0.05..0.5),
        sigma_bearing: rng.random_range(0.02..0.3),
        // Above chance (1/C), as `Scene::validate` requires for a semantic scene.
        confidence_near: rng.random_range(0.6..0.95),
        confidence_far: rng.random_range((1.0 / n_classes as f64 + 0.02).max(0.3)..0.6),
    };
    let scene = Scene { dims, bounds, targets, occluders, lights, previous_poses, factors, sensor, map: None };
    scene.validate("<random scene>").expect("random scenes are valid");
    scene
}

/// `n` random candidates: half uniform in (and a little around) the bounds, half near a target
/// (so that targets are visible), with yaw in `[0, 2π)` (3D: pitch in `[-1.2, 1.2]`).
pub fn random_candidates(scene: &Scene, n: usize, seed: u64) -> Vec<Viewpoint> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = scene.dims;
    (0..n)
        .map(|i| {
            let position = if i % 2 == 0 || scene.targets.is_empty() {
                uniform_in(&mut rng, &scene.bounds, d, 1.0)
            } else {
                let t = &scene.targets[rng.random_range(0..scene.targets.len())].position;
                let mut p = *t;
                for j in 0..d {
                    p[j] += rng.random_range(-4.0..4.0);
                }
                p
            };
            let yaw = rng.random_range(0.0..std::f64::consts::TAU);
            let pitch = if d == 3 { rng.random_range(-1.2..1.2) } else { 0.0 };
            Viewpoint { position, yaw, pitch }
        })
        .collect()
}

/// A random map over `scene`'s bounds (a little inside them, so that rays also leave the map):
/// blocks of occupied cells, a few unknown cells, unknown counted as occupied or free at random.
pub fn random_map(scene: &Scene, seed: u64) -> crate::scene::OccupancyMap {
    use crate::scene::{Cell, OccupancyMap, UnknownAs};
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = scene.dims;
    let b = &scene.bounds;
    let extent = b.max - b.min;
    let cells_along = if d == 2 { rng.random_range(30..90) } else { rng.random_range(10..24) } as f64;
    let res = (0..d).map(|a| extent[a]).fold(0.0f64, f64::max) / cells_along;
    let mut origin = b.min;
    let mut size = [1usize; 3];
    for a in 0..d {
        origin[a] += 0.05 * extent[a];
        size[a] = ((0.9 * extent[a] / res).ceil() as usize).max(1);
    }
    let n: usize = size.iter().product();
    let mut cells = vec![Cell::Free; n];
    let index = |c: [usize; 3]| (c[2] * size[1] + c[1]) * size[0] + c[0];
    for _ in 0..rng.random_range(3..14) {
        let lo: [usize; 3] = std::array::from_fn(|a| if a < d { rng.random_range(0..size[a]) } else { 0 });
        let len: [usize; 3] = std::array::from_fn(|a| if a < d { rng.random_range(1..=(size[a] / 4).max(1)) } else { 1 });
        for k in lo[2]..(lo[2] + len[2]).min(size[2]) {
            for j in lo[1]..(lo[1] + len[1]).min(size[1]) {
                for i in lo[0]..(lo[0] + len[0]).min(size[0]) {
                    cells[index([i, j, k])] = Cell::Occupied;
                }
            }
        }
    }
    for c in cells.iter_mut() {
        if rng.random_bool(0.02) {
            *c = Cell::Unknown;
        }
    }
    let mut map = OccupancyMap::new(d, size, origin, res, cells).expect("a random map is valid");
    map.unknown = if rng.random_bool(0.5) { UnknownAs::Occupied } else { UnknownAs::Free };
    map
}

/// `scene` with a random map and its visibility factor on (strength and rays drawn from `seed`).
pub fn with_random_map(mut scene: Scene, seed: u64) -> Scene {
    let map = random_map(&scene, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3C3C);
    scene.map = Some(std::sync::Arc::new(map));
    scene.factors.visibility.enabled = true;
    scene.factors.visibility.delta = rng.random_range(0.5..5.0);
    scene.factors.visibility.rays = if rng.random_bool(0.5) { None } else { Some(rng.random_range(1..12)) };
    scene
}

/// Seed of the maps workload.
pub const MAPS_SEED: u64 = 2026;

/// The maps workload (the occupancy-map benchmark): a 30 m × 15 m floor at 5 cm (600 × 300 cells) of
/// 5 m rooms with 10 cm walls, a 1 m door in each wall, furniture blocks, and 10 targets in free
/// space; only the visibility factor is on (`K = 8`), so ln Ψ times the ray casting.
pub fn maps_scene(seed: u64) -> Scene {
    use crate::scene::{Cell, OccupancyMap};
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (nx, ny, res) = (600usize, 300usize, 0.05);
    let mut cells = vec![Cell::Free; nx * ny];
    let fill = |cells: &mut [Cell], x0: usize, y0: usize, x1: usize, y1: usize| {
        for j in y0..y1.min(ny) {
            for i in x0..x1.min(nx) {
                cells[j * nx + i] = Cell::Occupied;
            }
        }
    };
    // Outer walls, then the room walls every 100 cells with a 20-cell door at a random place.
    fill(&mut cells, 0, 0, nx, 2);
    fill(&mut cells, 0, ny - 2, nx, ny);
    fill(&mut cells, 0, 0, 2, ny);
    fill(&mut cells, nx - 2, 0, nx, ny);
    for wx in (100..nx).step_by(100) {
        for room in 0..ny / 100 {
            let door = room * 100 + rng.random_range(10..70);
            fill(&mut cells, wx - 1, room * 100, wx + 1, door);
            fill(&mut cells, wx - 1, door + 20, wx + 1, (room + 1) * 100);
        }
    }
    for wy in (100..ny).step_by(100) {
        for room in 0..nx / 100 {
            let door = room * 100 + rng.random_range(10..70);
            fill(&mut cells, room * 100, wy - 1, door, wy + 1);
            fill(&mut cells, door + 20, wy - 1, (room + 1) * 100, wy + 1);
        }
    }
    // Furniture: two blocks per room.
    for ry in 0..ny / 100 {
        for rx in 0..nx / 100 {
            for _ in 0..2 {
                let (w, h) = (rng.random_range(8..30), rng.random_range(8..30));
                let x0 = rx * 100 + rng.random_range(5..95 - w);
                let y0 = ry * 100 + rng.random_range(5..95 - h);
                fill(&mut cells, x0, y0, x0 + w, y0 + h);
            }
        }
    }
    let map = OccupancyMap::new(2, [nx, ny, 1], Vec3::zeros(), res, cells).expect("the maps workload's map is valid");
    let bounds = map.extent();
    let mut targets = Vec::new();
    while targets.len() < 10 {
        let p = Vec3::new(rng.random_range(0.5..29.5), rng.random_range(0.5..14.5), 0.0);
        if map.is_free_within(&p, 0.3) {
            let mut covariance = identity_block(2) * 0.3;
            covariance[(0, 1)] = 0.05;
            covariance[(1, 0)] = 0.05;
            targets.push(Target { position: p, radius: 0.2, covariance, class_probs: Some(vec![0.5, 0.3, 0.2]) });
        }
    }
    let mut factors = FactorConfig::default().with_families(false, false, false);
    factors.visibility.enabled = true;
    factors.visibility.rays = Some(8);
    let scene = Scene {
        dims: 2,
        bounds,
        targets,
        occluders: Vec::new(),
        lights: Vec::new(),
        previous_poses: Vec::new(),
        factors,
        sensor: SensorConfig::default(),
        map: Some(std::sync::Arc::new(map)),
    };
    scene.validate("<maps workload>").expect("the maps workload is a valid scene");
    scene
}

/// `n` seeded candidates of the maps workload: uniform in the free cells, any heading.
pub fn maps_candidates(scene: &Scene, n: usize, seed: u64) -> Vec<Viewpoint> {
    let map = scene.map.as_ref().expect("a maps scene has a map");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let e = map.extent();
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let p = Vec3::new(rng.random_range(e.min.x..e.max.x), rng.random_range(e.min.y..e.max.y), 0.0);
        if map.is_free_at(&p) {
            out.push(Viewpoint { position: p, yaw: rng.random_range(0.0..std::f64::consts::TAU), pitch: 0.0 });
        }
    }
    out
}

/// Rays cast and cells visited by the visibility factor for `cands` (every pair with its target in
/// range; a ray stops at its first blocking cell), counted with the reference traversal.
pub fn visibility_work(scene: &Scene, cands: &[Viewpoint]) -> (u64, u64) {
    use crate::model::visibility::{ray_targets, traverse};
    let map = scene.map.as_ref().expect("a maps scene has a map");
    let (mut rays, mut steps) = (0u64, 0u64);
    for c in cands {
        for k in 0..scene.targets.len() {
            let Some(points) = ray_targets(scene, k, &c.position) else {
                continue;
            };
            for s in &points {
                rays += 1;
                let mut blocked_seen = false;
                traverse(map, &c.position, s, |cell| {
                    steps += 1;
                    let inside = (0..2).all(|a| cell[a] >= 0 && (cell[a] as usize) < map.size[a]);
                    let blocks = !inside || map.blocks(map.cell(cell[0] as usize, cell[1] as usize, 0));
                    let centre = map.cell_center(cell[0].max(0) as usize, cell[1].max(0) as usize, 0);
                    let own = (centre - scene.targets[k].position).norm()
                        <= scene.targets[k].radius + map.resolution * std::f64::consts::SQRT_2 / 2.0;
                    blocked_seen = blocks && !own;
                    blocked_seen
                });
            }
        }
    }
    (rays, steps)
}
