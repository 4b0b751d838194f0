//! The sparse-storage check: a 200 m × 200 m × 20 m OctoMap at 0.1 m (2000 × 2000 × 200 cells, 800
//! million: 1.6 GB as dense cells and clearance bytes) whose known part is five buildings, written
//! as `.bt`, read through a scene and evaluated (ln Ψ with visibility for candidates inside the
//! buildings). Run it under `/usr/bin/time -v` for the peak memory:
//!
//! `cargo run --release --example octomap_city -- [auto|cpu|gpu|reference] [candidates]`

use std::time::Instant;

use permap::scene::map_files::octomap::Format;
use permap::testkit::octree_worlds;
use permap::{BackendChoice, Evaluator, Scene, Viewpoint};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let backend = match args.get(1).map(String::as_str).unwrap_or("auto") {
        "cpu" => BackendChoice::Cpu,
        "gpu" => BackendChoice::Gpu,
        "reference" => BackendChoice::Reference,
        _ => BackendChoice::Auto,
    };
    let n: usize = args.get(2).map_or(Ok(100_000), |s| s.parse())?;
    let dir = tempfile::tempdir()?;
    let t = Instant::now();
    let bytes = octree_worlds::city().encode(Format::Binary, 0.1)?;
    std::fs::write(dir.path().join("city.bt"), &bytes)?;
    println!("encoded the city: {} bytes in {:.2} s", bytes.len(), t.elapsed().as_secs_f64());
    // Targets and candidates inside the first building (x, y in [0.2, 19.8] m, z in [0.2, 19.8] m).
    let scene_text = r#"{"dims": 3,
        "targets": [{"position": [5.0, 5.0, 1.0], "radius": 0.3}, {"position": [15.0, 12.0, 1.5], "radius": 0.3},
                    {"position": [120.0, 40.0, 2.0], "radius": 0.3}],
        "map": {"octomap": "city.bt", "unknown": "occupied"},
        "factors": {"occlusion": {"enabled": false}, "light": {"enabled": false}, "redundancy": {"enabled": false}},
        "sensor": {"range": 30.0}}"#;
    let t = Instant::now();
    let scene = Scene::from_json_str_in(scene_text, "city.json", dir.path())?;
    let map = scene.map.as_ref().expect("the scene has its map");
    println!(
        "read: {:?} cells ({} million) kept in {:.1} MB, in {:.2} s",
        map.size,
        map.cell_count() / 1_000_000,
        map.stored_bytes() as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    let cands: Vec<Viewpoint> = (0..n)
        .map(|i| {
            let f = |k: usize, m: f64| 0.5 + ((i * k) % 1000) as f64 / 1000.0 * m;
            Viewpoint { position: permap::Vec3::new(f(7, 18.9), f(13, 18.9), f(31, 3.0)), yaw: 0.0, pitch: 0.0 }
        })
        .collect();
    let mut ev = Evaluator::new(backend)?;
    let t = Instant::now();
    let out = ev.log_psi_candidates(&scene, &cands)?;
    let hidden = out.iter().filter(|&&x| x > 0.0).count();
    println!(
        "{}: ln Psi of {} candidates x {} targets in {:.2} s; {hidden} pairs partly or fully hidden",
        ev.describe(),
        n,
        scene.targets.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
