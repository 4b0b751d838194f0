//! The OctoMap `.bt` reader on arbitrary bytes after a `.bt` header (`size` and `res` taken from
//! the input's first two bytes, so that the fuzzer explores node streams rather than headers; the
//! header itself is fuzzed by `octomap_ot`): a map whose cells cover its box, or an error; never a
//! panic or a hang.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use permap::scene::map_files::octomap::octomap_from_bytes;

fuzz_target!(|data: &[u8]| {
    let Some((size, stream)) = data.split_first_chunk::<2>() else {
        return;
    };
    let size = u16::from_le_bytes(*size);
    let mut bytes = format!("# Octomap OcTree binary file\nid OcTree\nsize {size}\nres 0.1\ndata\n").into_bytes();
    bytes.extend_from_slice(stream);
    if let Ok(map) = octomap_from_bytes(&bytes, Path::new("/fuzz/map.bt"), None) {
        assert_eq!(map.cells.len(), map.size.iter().product::<usize>());
        // Cells are stored one by one only in blocks that a leaf smaller than a block falls in: at
        // most eight leaves a node's two bytes.
        if let permap::scene::CellStore::Blocks(b) = &map.cells {
            assert!(b.allocated_blocks() <= 4 * stream.len());
        }
    }
});
