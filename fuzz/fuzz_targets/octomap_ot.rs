//! The OctoMap reader on arbitrary bytes, header included (`.ot` and `.bt` alike, as the first
//! line decides): a map whose cells cover its box, or an error; never a panic or a hang.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use permap::scene::map_files::octomap::octomap_from_bytes;

fuzz_target!(|data: &[u8]| {
    for thresh in [None, Some(0.7)] {
        if let Ok(map) = octomap_from_bytes(data, Path::new("/fuzz/map.ot"), thresh) {
            assert_eq!(map.cells.len(), map.size.iter().product::<usize>());
        }
    }
});
