//! The `.npy` voxel reader on arbitrary bytes: a grid whose cells match its shape, or an error;
//! never a panic, and no allocation beyond what the bytes can fill.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use permap::scene::Vec3;
use permap::scene::map_files::voxels;

fuzz_target!(|data: &[u8]| {
    if let Ok(map) = voxels::voxels_from_bytes(data, Path::new("/fuzz/voxels.npy"), Vec3::new(-1.0, 0.0, 2.0), 0.1) {
        assert_eq!(map.cells.len(), map.size.iter().product::<usize>());
        assert!(map.cells.len() <= data.len());
    }
});
