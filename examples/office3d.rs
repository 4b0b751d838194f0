//! Writes the 3D office example (`examples/maps/office3d.bt`): the office floor plan
//! (`examples/maps/office.yaml`, drawn by `scripts/draw_office_map.py`) extruded into a 4 m high
//! building with a floor and a ceiling, furniture at its own heights and a mezzanine over the
//! north-west room, encoded by permap's own OctoMap encoder.
//!
//! `cargo run --release --example office3d` rewrites the file identically.

use std::path::Path;

use permap::scene::map_files::octomap::Format;
use permap::scene::map_files::octomap_encode::encode_map;
use permap::scene::map_files::{load_occupancy, octomap};
use permap::scene::{Cell, OccupancyMap, Vec3};

/// The building's height and slabs, in metres.
const HEIGHT: f64 = 4.0;
const SLAB: f64 = 0.1;
/// The mezzanine: a slab over part of room D (north-west) with a railing along its open edge.
const MEZZANINE: (f64, f64, f64, f64) = (0.7, 8.2, 5.0, 11.3);
const MEZZANINE_Z: f64 = 2.4;
const RAILING: f64 = 1.0;

/// The furniture of `scripts/draw_office_map.py` (`x0, y0, x1, y1`), with heights: desks and
/// tables 0.75 m, shelves 2 m, a cabinet, a cupboard, a printer, a sofa and a low table.
const FURNITURE: [(f64, f64, f64, f64, f64); 17] = [
    (1.2, 1.2, 2.8, 2.0, 0.75),
    (4.0, 1.2, 5.6, 2.0, 0.75),
    (0.7, 3.4, 1.1, 4.6, 2.0),
    (8.5, 2.0, 11.0, 3.2, 0.75),
    (12.3, 0.8, 12.8, 1.8, 1.2),
    (14.0, 1.0, 15.6, 1.8, 0.75),
    (16.4, 1.0, 18.0, 1.8, 0.75),
    (17.8, 3.0, 19.0, 4.2, 1.8),
    (11.5, 6.6, 12.3, 6.9, 1.0),
    (1.0, 10.4, 3.4, 11.2, 0.8),
    (1.6, 8.6, 2.8, 9.4, 0.45),
    (6.2, 7.6, 7.6, 8.4, 0.75),
    (9.0, 9.2, 10.6, 10.0, 0.75),
    (9.0, 10.0, 10.6, 10.8, 0.75),
    (12.0, 7.8, 13.4, 8.6, 0.75),
    (18.6, 7.6, 19.2, 9.6, 2.0),
    (15.0, 9.6, 16.4, 10.6, 0.75),
];

fn inside(x: f64, y: f64, b: (f64, f64, f64, f64)) -> bool {
    b.0 <= x && x < b.2 && b.1 <= y && y < b.3
}

/// The 3D office: every column of the plan's known cells, from the floor to the ceiling.
pub fn office_3d(plan: &OccupancyMap) -> OccupancyMap {
    let res = plan.resolution;
    let [nx, ny, _] = plan.size;
    let nz = (HEIGHT / res).round() as usize;
    let z_of = |z: f64| (z / res).round() as usize;
    let mut cells = vec![Cell::Unknown; nx * ny * nz];
    for j in 0..ny {
        for i in 0..nx {
            let c = plan.cell_center(i, j, 0);
            let column: Box<dyn Fn(usize) -> Cell> = match plan.cell(i, j, 0) {
                Cell::Unknown => continue,
                Cell::Occupied => match FURNITURE.iter().find(|f| inside(c.x, c.y, (f.0, f.1, f.2, f.3))) {
                    // Furniture: occupied to its height, free above.
                    Some(f) => {
                        let top = z_of(SLAB + f.4);
                        Box::new(move |k| if k < top { Cell::Occupied } else { Cell::Free })
                    }
                    // A wall: floor to ceiling.
                    None => Box::new(|_| Cell::Occupied),
                },
                Cell::Free => Box::new(|_| Cell::Free),
            };
            let mezzanine = inside(c.x, c.y, MEZZANINE);
            let railing = mezzanine && c.x >= MEZZANINE.2 - 0.05;
            for k in 0..nz {
                let z = (k as f64 + 0.5) * res;
                let mut cell = column(k);
                if z < SLAB || z > HEIGHT - SLAB {
                    cell = Cell::Occupied;
                } else if mezzanine && (MEZZANINE_Z..MEZZANINE_Z + SLAB).contains(&z) {
                    cell = Cell::Occupied;
                } else if railing && (MEZZANINE_Z..MEZZANINE_Z + SLAB + RAILING).contains(&z) {
                    cell = Cell::Occupied;
                }
                cells[(k * ny + j) * nx + i] = cell;
            }
        }
    }
    OccupancyMap::new(3, [nx, ny, nz], Vec3::new(plan.origin.x, plan.origin.y, 0.0), res, cells).expect("the office is a map")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/maps");
    let plan = load_occupancy(root.join("office.yaml"))?;
    let map = office_3d(&plan);
    let bytes = encode_map(&map, Format::Binary)?;
    let path = root.join("office3d.bt");
    let tmp = root.join("office3d.bt.tmp");
    std::fs::write(&tmp, &bytes)?;
    std::fs::rename(&tmp, &path)?;
    // Read back: the reader sees the map the encoder was given.
    let back = octomap::octomap_from_bytes(&bytes, &path, None)?;
    let known = map.cells.iter().filter(|&&c| c != Cell::Unknown).count();
    assert_eq!(back.cells.iter().filter(|&&c| c != Cell::Unknown).count(), known);
    println!(
        "wrote {}: {} bytes, {:?} cells of {} m ({known} known), read back in {} bytes of blocks",
        path.display(),
        bytes.len(),
        back.size,
        map.resolution,
        back.stored_bytes()
    );
    Ok(())
}
