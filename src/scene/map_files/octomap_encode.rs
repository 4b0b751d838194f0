//! Writes OctoMap files (`.bt` and `.ot`, MAPS.md) from a description of the space by boxes of
//! keys, or from a map: used by the tests, the examples and `permap bench` to make trees.

use super::octomap::{BT_MAGIC, Format, KEY_CENTRE, OT_MAGIC, TREE_DEPTH};
use crate::error::{PermapError, Result};
use crate::scene::{Cell, OccupancyMap};

/// What a cube of keys holds, as the encoder asks of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Region {
    /// Every key of the cube is in this state (`Unknown`: no leaf covers it).
    Uniform(Cell),
    /// The cube holds more than one state: the encoder splits it.
    Mixed,
}

/// The log-odds an `.ot` file gives an occupied leaf (probability 0.88).
pub const OCCUPIED_LOG_ODDS: f32 = 2.0;
/// The log-odds an `.ot` file gives a free leaf (probability 0.12).
pub const FREE_LOG_ODDS: f32 = -2.0;

/// Encodes the tree that `classify(key_min, span)` describes (`span` keys per axis, a power of
/// two; it is asked of the root's children first and of the children of every cube it calls
/// mixed): a pruned tree when it calls every uniform cube uniform. `classify` must call a single
/// key (`span` 1) uniform.
pub fn encode_octree(format: Format, resolution: f64, mut classify: impl FnMut([u32; 3], u32) -> Region) -> Result<Vec<u8>> {
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(PermapError::InvalidRequest(format!("octree resolution {resolution} must be a finite number > 0")));
    }
    let mut body = Vec::new();
    let mut nodes = 0u64;
    match format {
        Format::Binary => {
            nodes = 1;
            bt_node(&mut body, &mut nodes, [0; 3], 0, &mut classify)?;
        }
        Format::Full => {
            ot_node(&mut body, &mut nodes, [0; 3], 0, Region::Mixed, &mut classify)?;
        }
    }
    let magic = match format {
        Format::Binary => BT_MAGIC,
        Format::Full => OT_MAGIC,
    };
    let mut out = format!(
        "{magic}\n# (feel free to add / change comments, but leave the first line as it is!)\n#\nid OcTree\nsize {nodes}\nres {resolution}\ndata\n"
    )
    .into_bytes();
    out.extend_from_slice(&body);
    Ok(out)
}

fn child_key(key: [u32; 3], i: usize, half: u32) -> [u32; 3] {
    std::array::from_fn(|a| key[a] + ((i >> a) & 1) as u32 * half)
}

fn single_key_mixed() -> PermapError {
    PermapError::InvalidRequest("octree encoder: a single key was called mixed; it must be uniform".into())
}

fn bt_node(
    body: &mut Vec<u8>,
    nodes: &mut u64,
    key: [u32; 3],
    depth: u32,
    classify: &mut impl FnMut([u32; 3], u32) -> Region,
) -> Result<()> {
    let half = 1u32 << (TREE_DEPTH - depth - 1);
    let regions: Vec<Region> = (0..8).map(|i| classify(child_key(key, i, half), half)).collect();
    let mut bytes = [0u8; 2];
    for (i, r) in regions.iter().enumerate() {
        // (bit 2j, bit 2j+1): (1, 0) free, (0, 1) occupied, (1, 1) inner, (0, 0) unknown.
        let code = match r {
            Region::Uniform(Cell::Unknown) => 0u8,
            Region::Uniform(Cell::Free) => 1,
            Region::Uniform(Cell::Occupied) => 2,
            Region::Mixed if half == 1 => return Err(single_key_mixed()),
            Region::Mixed => 3,
        };
        *nodes += (code != 0) as u64;
        bytes[i / 4] |= code << (2 * (i % 4));
    }
    body.extend_from_slice(&bytes);
    for (i, r) in regions.iter().enumerate() {
        if *r == Region::Mixed {
            bt_node(body, nodes, child_key(key, i, half), depth + 1, classify)?;
        }
    }
    Ok(())
}

/// Writes the `.ot` node at `key` (`region` as classified) and returns its log-odds: a leaf's, or
/// the largest of its children's, as OctoMap keeps inner nodes (`-inf`: nothing known, no node).
fn ot_node(
    body: &mut Vec<u8>,
    nodes: &mut u64,
    key: [u32; 3],
    depth: u32,
    region: Region,
    classify: &mut impl FnMut([u32; 3], u32) -> Region,
) -> Result<f32> {
    let leaf = match region {
        Region::Uniform(Cell::Unknown) => return Ok(f32::NEG_INFINITY),
        Region::Uniform(Cell::Free) => Some(FREE_LOG_ODDS),
        Region::Uniform(Cell::Occupied) => Some(OCCUPIED_LOG_ODDS),
        Region::Mixed if depth >= TREE_DEPTH => return Err(single_key_mixed()),
        Region::Mixed => None,
    };
    let at = body.len();
    body.extend_from_slice(&[0; 5]);
    *nodes += 1;
    let value = match leaf {
        Some(v) => v,
        None => {
            let half = 1u32 << (TREE_DEPTH - depth - 1);
            let regions: Vec<Region> = (0..8).map(|i| classify(child_key(key, i, half), half)).collect();
            let mut mask = 0u8;
            let mut max = f32::NEG_INFINITY;
            for (i, r) in regions.iter().enumerate() {
                let v = ot_node(body, nodes, child_key(key, i, half), depth + 1, *r, classify)?;
                if v != f32::NEG_INFINITY {
                    mask |= 1 << i;
                    max = max.max(v);
                }
            }
            if mask == 0 {
                // A cube called mixed that holds no known key: no node (OctoMap keeps none).
                body.truncate(at);
                *nodes -= 1;
                return Ok(f32::NEG_INFINITY);
            }
            body[at + 4] = mask;
            max
        }
    };
    body[at..at + 4].copy_from_slice(&value.to_le_bytes());
    Ok(value)
}

/// Encodes a 3D map as an octree (unknown cells and space outside the map unknown): its origin
/// must lie on the key grid of its resolution, within the key space.
pub fn encode_map(map: &OccupancyMap, format: Format) -> Result<Vec<u8>> {
    let bad = |m: String| PermapError::InvalidRequest(format!("octree encoder: {m}"));
    if map.dims != 3 {
        return Err(bad("the map is 2D; an octree holds a 3D map".into()));
    }
    let res = map.resolution;
    let mut lo = [0i64; 3];
    for a in 0..3 {
        let k = (map.origin[a] / res).round();
        if (k * res - map.origin[a]).abs() > 1e-9 * res.max(map.origin[a].abs()) {
            return Err(bad(format!("origin[{a}] = {} is not a multiple of the resolution {res}", map.origin[a])));
        }
        lo[a] = k as i64 + KEY_CENTRE;
        if lo[a] < 0 || lo[a] + map.size[a] as i64 > 1 << TREE_DEPTH {
            return Err(bad(format!("the map's extent along axis {a} leaves the octree's key space")));
        }
    }
    encode_octree(format, res, |key, span| {
        let c_lo: [i64; 3] = std::array::from_fn(|a| key[a] as i64 - lo[a]);
        let c_hi: [i64; 3] = std::array::from_fn(|a| c_lo[a] + span as i64);
        let inside = (0..3).all(|a| c_lo[a] >= 0 && c_hi[a] <= map.size[a] as i64);
        let clip_lo: [usize; 3] = std::array::from_fn(|a| c_lo[a].max(0) as usize);
        let clip_hi: [usize; 3] = std::array::from_fn(|a| c_hi[a].clamp(0, map.size[a] as i64) as usize);
        if (0..3).any(|a| clip_lo[a] >= clip_hi[a]) {
            return Region::Uniform(Cell::Unknown);
        }
        let first = map.cell(clip_lo[0], clip_lo[1], clip_lo[2]);
        if !inside && first != Cell::Unknown {
            return Region::Mixed;
        }
        for k in clip_lo[2]..clip_hi[2] {
            for j in clip_lo[1]..clip_hi[1] {
                for i in clip_lo[0]..clip_hi[0] {
                    if map.cell(i, j, k) != first {
                        return Region::Mixed;
                    }
                }
            }
        }
        Region::Uniform(first)
    })
}
