//! The PLY point reader on arbitrary bytes, voxelised over a fixed box: a 10 x 10 x 10 grid of
//! free and occupied voxels with no more points left out than read, or an error; never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use permap::scene::map_files::points;
use permap::scene::{Bounds, Cell, Vec3};

fuzz_target!(|data: &[u8]| {
    let bounds = Bounds { min: Vec3::new(0.0, 0.0, 0.0), max: Vec3::new(1.0, 1.0, 1.0) };
    if let Ok(v) = points::points_from_reader(data, Path::new("/fuzz/points.ply"), &bounds, 0.1) {
        assert_eq!(v.map.size, [10, 10, 10]);
        assert!(v.outside <= v.points);
        let occupied = v.map.cells.iter().filter(|&&c| c == Cell::Occupied).count() as u64;
        assert!(occupied <= v.points - v.outside && !v.map.cells.contains(&Cell::Unknown));
    }
});
