//! OctoMap files (MAPS.md): `.bt` (a 2-bit code per child of each inner node) and `.ot` (a
//! log-odds `f32` and a child bit mask per node), both a text header then the nodes in pre-order
//! from the root. The tree has depth 16; a node at depth `d` covers `2^(16−d)` keys per axis, key
//! `k` covering `[(k − 32768)·res, (k − 32767)·res)`. What no leaf covers is unknown; the map is
//! the box of the known leaves, its cells kept in blocks (only where leaves smaller than a block
//! fall are cells stored one by one).

use std::path::Path;

use super::bt_blocks::decode_blocks;
use super::bt_scan::scan_bt;
use super::octree_leaves::{LeafBlocks, LeafSink};
use super::{cell_count, check_memory, read_file};
use crate::error::{PermapError, Result};
use crate::scene::cells::{BLOCK, BlockCells};
use crate::scene::{Cell, MapSource, OccupancyMap, Vec3};

pub use super::TREE_DEPTH;
/// The key at the centre of the key space (key `k` starts at `(k − KEY_CENTRE)·res`).
pub const KEY_CENTRE: i64 = 32768;

/// The first line of a `.bt` file.
pub const BT_MAGIC: &str = "# Octomap OcTree binary file";
/// The first line of an `.ot` file.
pub const OT_MAGIC: &str = "# Octomap OcTree file";

/// The largest header read before the `data` line (an OctoMap header is a few short lines).
const MAX_HEADER_BYTES: usize = 1 << 16;

/// Which of the two formats a file is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// `.bt`: free and occupied leaves only.
    Binary,
    /// `.ot`: a log-odds value per node.
    Full,
}

/// What a file's header says.
#[derive(Clone, Debug)]
struct Header {
    format: Format,
    size: u64,
    resolution: f64,
    /// Where the node stream starts.
    data_at: usize,
}

/// Reads an OctoMap file; `occupied_thresh` (`.ot` only; 0.5 when absent, as OctoMap's) is the
/// probability at and above which a leaf is occupied.
pub fn load_octomap(file: impl AsRef<Path>, occupied_thresh: Option<f64>) -> Result<OccupancyMap> {
    let file = file.as_ref();
    let bytes = read_file(file, "(file)")?;
    let mut map = octomap_from_bytes(&bytes, file, occupied_thresh)?;
    map.source = MapSource::Octomap { file: file.to_path_buf(), occupied_thresh };
    Ok(map)
}

/// Reads an OctoMap file from its bytes (`file` names it in errors).
pub fn octomap_from_bytes(bytes: &[u8], file: &Path, occupied_thresh: Option<f64>) -> Result<OccupancyMap> {
    let header = read_header(bytes, file)?;
    let thresh = match (header.format, occupied_thresh) {
        (Format::Binary, Some(_)) => {
            return Err(PermapError::map(
                file,
                "occupied_thresh",
                "is given in the scene, but a .bt file holds occupied and free leaves, not probabilities",
            ));
        }
        (_, Some(t)) if !(0.0..=1.0).contains(&t) => {
            return Err(PermapError::map(file, "occupied_thresh", format!("{t} is outside [0, 1]")));
        }
        (_, t) => t.unwrap_or(0.5),
    };
    let (cells, lo, hi) = match header.format {
        Format::Binary => bt_blocks(bytes, &header, file)?,
        Format::Full => ot_blocks(&Stream { bytes, file, header: &header, thresh })?,
    };
    let size: [usize; 3] = std::array::from_fn(|a| (hi[a] - lo[a]) as usize);
    let res = header.resolution;
    let origin = Vec3::new(
        (lo[0] as i64 - KEY_CENTRE) as f64 * res,
        (lo[1] as i64 - KEY_CENTRE) as f64 * res,
        (lo[2] as i64 - KEY_CENTRE) as f64 * res,
    );
    OccupancyMap::from_blocks(size, origin, res, cells).map_err(|e| PermapError::map(file, "(file)", e.to_string()))
}

/// The box of the known leaves of a tree (keys, `hi` exclusive) as a map's size, checked, and the
/// memory of its blocks' table and `pool_bytes` of cells, checked before they are allocated.
fn checked_box(file: &Path, known: Option<([u32; 3], [u32; 3])>, pool_bytes: usize) -> Result<([u32; 3], [u32; 3])> {
    let Some((lo, hi)) = known else {
        return Err(PermapError::map(file, "data", "holds no known leaf; a map needs at least one free or occupied cell"));
    };
    let sizes: Vec<u64> = (0..3).map(|a| (hi[a] - lo[a]) as u64).collect();
    cell_count(&sizes, file, "data")?;
    let size = [sizes[0] as usize, sizes[1] as usize, sizes[2] as usize];
    // The block grid is aligned to the key space: leaves of a block or more fill whole blocks.
    let offset = lo.map(|k| k as usize % BLOCK);
    let table = BlockCells::blocks_for(size, offset) * 4;
    check_memory(table + pool_bytes as u128, file, "data", &format!("a {size:?} map in blocks of {BLOCK}^3 cells"))?;
    Ok((lo, hi))
}

/// A `.bt` tree's blocks and the box of its known cells: the stream checked and split into its
/// blocks in a first pass, the blocks decoded in parallel in a second.
fn bt_blocks(bytes: &[u8], header: &Header, file: &Path) -> Result<(BlockCells, [u32; 3], [u32; 3])> {
    let parts = scan_bt(bytes, header.data_at, header.size, file)?;
    let decoded = decode_blocks(bytes, &parts, file)?;
    let (lo, hi) = checked_box(file, decoded.known_box(&parts), decoded.pool_bytes())?;
    Ok((decoded.into_blocks(&parts, lo, hi), lo, hi))
}

/// An `.ot` tree's blocks and the box of its known cells, in one walk of its nodes.
fn ot_blocks(stream: &Stream<'_>) -> Result<(BlockCells, [u32; 3], [u32; 3])> {
    let mut leaves = LeafBlocks::new(stream.file);
    stream.walk(&mut leaves)?;
    let known = leaves.known_box();
    let (lo, hi) = checked_box(stream.file, known, leaves.pool_bytes())?;
    Ok((leaves.into_blocks(lo, hi), lo, hi))
}

/// Reads the text header up to and including the `data` line.
fn read_header(bytes: &[u8], file: &Path) -> Result<Header> {
    let err = |key: &str, msg: String| PermapError::map(file, key, msg);
    let mut at = 0usize;
    let first = next_line(bytes, &mut at).unwrap_or_default();
    let format = if first.starts_with(BT_MAGIC.as_bytes()) {
        Format::Binary
    } else if first.starts_with(OT_MAGIC.as_bytes()) {
        Format::Full
    } else {
        let shown: String = String::from_utf8_lossy(&first[..first.len().min(40)]).into_owned();
        return Err(err("(header)", format!("the first line is {shown:?}; expected {BT_MAGIC:?} (.bt) or {OT_MAGIC:?} (.ot)")));
    };
    let (mut id, mut size, mut res) = (None, None, None);
    loop {
        if at > MAX_HEADER_BYTES {
            return Err(err("(header)", format!("has no data line in its first {MAX_HEADER_BYTES} bytes")));
        }
        let Some(line) = next_line(bytes, &mut at) else {
            return Err(err("(header)", "ends before its data line".into()));
        };
        let text = String::from_utf8_lossy(line);
        let mut words = text.split_whitespace();
        let Some(key) = words.next() else { continue };
        if key.starts_with('#') {
            continue;
        }
        let value = words.next();
        match key {
            "data" => break,
            "id" => id = value.map(str::to_string),
            "size" => {
                let v = value.ok_or_else(|| err("size", "has no value; expected the number of nodes".into()))?;
                size = Some(v.parse::<u64>().map_err(|_| err("size", format!("{v:?} is not a count of nodes")))?);
            }
            "res" => {
                let v = value.ok_or_else(|| err("res", "has no value; expected the leaf size in metres".into()))?;
                let r: f64 = v.parse().map_err(|_| err("res", format!("{v:?} is not a number")))?;
                if !(r.is_finite() && r > 0.0) {
                    return Err(err("res", format!("{v} is not a finite number > 0")));
                }
                res = Some(r);
            }
            // OctoMap skips keys it does not know; so does this reader.
            _ => {}
        }
    }
    match id.as_deref() {
        Some("OcTree") => {}
        Some(other) => return Err(err("id", format!("{other:?} is not a tree this reader knows; expected OcTree"))),
        None => return Err(err("id", "is missing; expected id OcTree".into())),
    }
    let size = size.ok_or_else(|| err("size", "is missing; expected the number of nodes".into()))?;
    let resolution = res.ok_or_else(|| err("res", "is missing; expected the leaf size in metres".into()))?;
    Ok(Header { format, size, resolution, data_at: at })
}

/// The line of `bytes` from `at` (without its `\n` or `\r\n`), moving `at` past it.
fn next_line<'a>(bytes: &'a [u8], at: &mut usize) -> Option<&'a [u8]> {
    if *at >= bytes.len() {
        return None;
    }
    let rest = &bytes[*at..];
    let n = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
    *at += (n + 1).min(rest.len());
    let line = &rest[..n];
    Some(line.strip_suffix(b"\r").unwrap_or(line))
}

/// A node stream to walk.
struct Stream<'a> {
    bytes: &'a [u8],
    file: &'a Path,
    header: &'a Header,
    thresh: f64,
}

/// Where a walk is: the next byte and the nodes seen so far.
struct Cursor {
    at: usize,
    nodes: u64,
}

impl Stream<'_> {
    /// Puts every known leaf of an `.ot` stream into `sink`, in pre-order; checks the node count
    /// against the header and that nothing follows the stream.
    fn walk(&self, sink: &mut impl LeafSink) -> Result<()> {
        let size = self.header.size;
        let mut cur = Cursor { at: self.header.data_at, nodes: 0 };
        if size == 0 && cur.at == self.bytes.len() {
            return Ok(());
        }
        self.ot_node(&mut cur, [0; 3], 0, sink)?;
        if cur.nodes != size {
            return Err(PermapError::map(self.file, "size", format!("says {size} nodes; the node stream holds {}", cur.nodes)));
        }
        let left = self.bytes.len() - cur.at;
        if left > 0 {
            return Err(PermapError::map(self.file, "data", format!("{left} bytes follow the end of the node stream")));
        }
        Ok(())
    }

    fn truncated(&self, cur: &Cursor) -> PermapError {
        super::stream_truncated(self.file, cur.nodes, self.header.size)
    }

    fn too_deep(&self) -> PermapError {
        super::stream_too_deep(self.file)
    }

    /// The key of child `i` of the node at `key` whose children span `half` keys.
    #[inline(always)]
    fn child_key(key: [u32; 3], i: usize, half: u32) -> [u32; 3] {
        std::array::from_fn(|a| key[a] + ((i >> a) & 1) as u32 * half)
    }

    /// An `.ot` node at `depth`: its log-odds, its child mask, then its children.
    fn ot_node(&self, cur: &mut Cursor, key: [u32; 3], depth: u32, sink: &mut impl LeafSink) -> Result<()> {
        let Some(node) = self.bytes.get(cur.at..cur.at + 5) else {
            return Err(self.truncated(cur));
        };
        let log_odds = f32::from_le_bytes([node[0], node[1], node[2], node[3]]);
        let mask = node[4];
        cur.at += 5;
        cur.nodes += 1;
        if mask == 0 {
            if log_odds.is_nan() {
                return Err(PermapError::map(
                    self.file,
                    "data",
                    format!("node {} has a log-odds of NaN; expected a number", cur.nodes),
                ));
            }
            let p = 1.0 / (1.0 + (-(log_odds as f64)).exp());
            let state = if p >= self.thresh { Cell::Occupied } else { Cell::Free };
            return sink.leaf(key, 1 << (TREE_DEPTH - depth), state);
        }
        if depth >= TREE_DEPTH {
            return Err(self.too_deep());
        }
        let half = 1u32 << (TREE_DEPTH - depth - 1);
        for i in 0..8 {
            if mask & (1 << i) != 0 {
                self.ot_node(cur, Self::child_key(key, i, half), depth + 1, sink)?;
            }
        }
        Ok(())
    }
}
