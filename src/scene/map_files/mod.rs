//! Readers of map files (MAPS.md): ROS map_server occupancy grids (`ros`), `.npy` voxel grids
//! (`voxels`), PLY point clouds (`points`) and OctoMap trees (`octomap`, with its encoder in
//! `octomap_encode`). Each returns an [`OccupancyMap`](crate::scene::OccupancyMap) or a
//! [`PermapError::Map`] naming the file and the key; each has a from-bytes entry point (for the
//! fuzzers) beside the one that reads a file.

use std::io::Read;
use std::path::Path;

use crate::error::{PermapError, Result};
use crate::memory;

mod bt_blocks;
mod bt_scan;
pub mod octomap;
pub mod octomap_encode;
pub mod octree_leaves;
pub mod points;
pub mod ros;
pub mod voxels;

pub use octomap::load_octomap;
pub use points::{VoxelisedPoints, load_points};
pub use ros::load_occupancy;
pub use voxels::load_voxels;

/// The most cells a map may have (64 Gi): beyond it a size is refused before any arithmetic on it
/// could overflow, whatever memory the machine has.
pub const MAX_CELLS: u64 = 1 << 36;

/// The largest YAML file read (a map's YAML is a few lines).
const MAX_YAML_BYTES: u64 = 1 << 20;

/// The number of cells of a grid of `sizes`, or an error at `key` of `file` past [`MAX_CELLS`].
pub(crate) fn cell_count(sizes: &[u64], file: &Path, key: &str) -> Result<usize> {
    let n = sizes.iter().try_fold(1u64, |acc, &s| acc.checked_mul(s)).filter(|&n| n <= MAX_CELLS);
    match n {
        Some(0) => Err(PermapError::map(file, key, format!("size {sizes:?} has no cells; expected at least one"))),
        Some(n) => Ok(n as usize),
        None => {
            Err(PermapError::map(file, key, format!("size {sizes:?} is more than {MAX_CELLS} cells; expected a smaller map")))
        }
    }
}

/// Checks that `bytes` fit in the memory available, as an error at `key` of `file` otherwise.
pub(crate) fn check_memory(bytes: u128, file: &Path, key: &str, what: &str) -> Result<()> {
    memory::check(bytes, None, what).map_err(|e| PermapError::map(file, key, e.to_string()))
}

/// Reads a whole regular file of at most `max` bytes (a device or a pipe could be endless).
fn read_bounded(path: &Path, key: &str, max: Option<u64>) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path).map_err(|e| PermapError::map(path, key, format!("cannot be read: {e}")))?;
    if !meta.is_file() {
        return Err(PermapError::map(path, key, "is not a regular file"));
    }
    if let Some(max) = max
        && meta.len() > max
    {
        return Err(PermapError::map(path, key, format!("is {} bytes; expected at most {max}", meta.len())));
    }
    check_memory(meta.len() as u128, path, key, "reading the file")?;
    let file = std::fs::File::open(path).map_err(|e| PermapError::map(path, key, format!("cannot be read: {e}")))?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // A file that grew since its size was read is cut at that size plus one byte, and refused.
    let limit = max.unwrap_or(meta.len()).max(meta.len()) + 1;
    file.take(limit).read_to_end(&mut bytes).map_err(|e| PermapError::map(path, key, format!("cannot be read: {e}")))?;
    if bytes.len() as u64 == limit {
        return Err(PermapError::map(path, key, "grew while it was read"));
    }
    Ok(bytes)
}

/// Reads a map file's bytes; errors name `key` (the scene key or YAML key that named the file).
pub(crate) fn read_file(path: &Path, key: &str) -> Result<Vec<u8>> {
    read_bounded(path, key, None)
}

/// Reads a YAML file as UTF-8 text.
pub(crate) fn read_yaml_text(path: &Path) -> Result<String> {
    let bytes = read_bounded(path, "(file)", Some(MAX_YAML_BYTES))?;
    String::from_utf8(bytes).map_err(|e| PermapError::map(path, "(file)", format!("is not UTF-8 text: {e}")))
}

/// The depth of an OctoMap tree: a leaf at depth `d` spans `2^(16 − d)` keys along each axis.
pub const TREE_DEPTH: u32 = 16;

/// The error of an OctoMap node stream that ends after `nodes` of the `size` its header gives.
fn stream_truncated(file: &Path, nodes: u64, size: u64) -> PermapError {
    PermapError::map(file, "data", format!("node stream ends after {nodes} of {size} nodes"))
}

/// The error of an OctoMap node stream with a node below [`TREE_DEPTH`].
fn stream_too_deep(file: &Path) -> PermapError {
    PermapError::map(file, "data", format!("a node nests deeper than {TREE_DEPTH}, the depth of an OctoMap tree"))
}
