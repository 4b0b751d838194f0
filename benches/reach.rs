//! Criterion benchmark of the geodesic field ([`ReachField`]) on a 600 × 300 cell floor plan
//! (30 m × 15 m at 5 cm: rooms of 5 m with a 1 m door in every wall, seeded furniture blocks).
//!
//! `cargo bench --bench reach`. The whole field (an infinite budget) and the plan's field (2 m),
//! without and with a 0.2 m clearance.

use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use permap::Scene;
use permap::scene::geodesic::ReachField;
use permap::scene::{Cell, OccupancyMap, Vec3};
use rand::{Rng, SeedableRng};

/// The benchmark's floor plan: walls 10 cm thick every 5 m, a door of 1 m in each wall segment,
/// and 40 blocks of 0.4-1.2 m placed from seed 7 (possibly blocking nothing or a door: the field
/// takes what it gets).
pub fn floor_plan_scene() -> Scene {
    let (nx, ny, res) = (600usize, 300usize, 0.05);
    let mut cells = vec![Cell::Free; nx * ny];
    let mut block = |i0: usize, j0: usize, i1: usize, j1: usize| {
        for j in j0..j1.min(ny) {
            for i in i0..i1.min(nx) {
                cells[j * nx + i] = Cell::Occupied;
            }
        }
    };
    block(0, 0, nx, 2);
    block(0, ny - 2, nx, ny);
    block(0, 0, 2, ny);
    block(nx - 2, 0, nx, ny);
    for wall in (100..nx).step_by(100) {
        for room in (0..ny).step_by(100) {
            block(wall, room, wall + 2, room + 40);
            block(wall, room + 60, wall + 2, room + 100);
        }
    }
    for wall in (100..ny).step_by(100) {
        for room in (0..nx).step_by(100) {
            block(room, wall, room + 40, wall + 2);
            block(room + 60, wall, room + 100, wall + 2);
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..40 {
        let (w, h) = (rng.random_range(8..24), rng.random_range(8..24));
        let (i, j) = (rng.random_range(4..nx - 30), rng.random_range(4..ny - 30));
        block(i, j, i + w, j + h);
    }
    let map = OccupancyMap::new(2, [nx, ny, 1], Vec3::zeros(), res, cells).expect("a valid map");
    let mut scene = Scene::from_json_str(
        r#"{"dims": 2, "bounds": {"min": [0, 0], "max": [30, 15]}, "targets": [{"position": [12.5, 7.5]}]}"#,
        "<bench>",
    )
    .expect("a valid scene");
    scene.map = Some(Arc::new(map));
    scene
}

fn field(c: &mut Criterion) {
    let scene = floor_plan_scene();
    let start = Vec3::new(2.5, 2.5, 0.0);
    let whole = ReachField::compute(&scene, &start, 0.0, f64::INFINITY).unwrap();
    let reached = whole.reached_cells().unwrap().len();
    eprintln!("600 x 300 floor plan: {reached} cells reached of 180000");
    let mut group = c.benchmark_group("reach_field/600x300");
    group.throughput(Throughput::Elements(180_000));
    group.sample_size(20);
    for (name, clearance, budget) in [
        ("whole", 0.0, f64::INFINITY),
        ("whole_clearance_0.2", 0.2, f64::INFINITY),
        ("budget_2m", 0.0, 2.0),
        ("budget_2m_clearance_0.2", 0.2, 2.0),
    ] {
        group.bench_function(name, |b| b.iter(|| ReachField::compute(&scene, &start, clearance, budget).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, field);
criterion_main!(benches);
