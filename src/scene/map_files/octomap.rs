//! OctoMap files (MAPS.md): `.bt` (a 2-bit code per child of each inner node) and `.ot` (a
//! log-odds `f32` and a child bit mask per node), both a text header then the nodes in pre-order
//! from the root. The tree has depth 16; a node at depth `d` covers `2^(16−d)` keys per axis, key
//! `k` covering `[(k − 32768)·res, (k − 32767)·res)`. What no leaf covers is unknown; the map is
//! the box of the known leaves, its cells kept in blocks (only where leaves smaller than a block
//! fall are cells stored one by one).

use std::path::Path;

use super::octree_leaves::{LeafBlocks, fill_cube};
use super::{cell_count, check_memory, read_file};
use crate::error::{PermapError, Result};
use crate::scene::cells::{BLOCK, BLOCK_CELLS, BlockCells};
use crate::scene::{Cell, MapSource, OccupancyMap, Vec3};

/// The depth of an OctoMap tree: its leaves at depth 16 are single keys.
pub const TREE_DEPTH: u32 = 16;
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
    let stream = Stream { bytes, file, header: &header, thresh };
    // First pass: the box of the known leaves and the leaves too small to fill a block.
    let mut lo = [u32::MAX; 3];
    let mut hi = [0u32; 3];
    let mut small = 0u64;
    stream.walk(|key, span, _| {
        for a in 0..3 {
            lo[a] = lo[a].min(key[a]);
            hi[a] = hi[a].max(key[a] + span);
        }
        small += (span < BLOCK as u32) as u64;
    })?;
    if lo[0] == u32::MAX {
        return Err(PermapError::map(file, "data", "holds no known leaf; a map needs at least one free or occupied cell"));
    }
    let sizes: Vec<u64> = (0..3).map(|a| (hi[a] - lo[a]) as u64).collect();
    cell_count(&sizes, file, "data")?;
    let size = [sizes[0] as usize, sizes[1] as usize, sizes[2] as usize];
    // The block grid is aligned to the key space: leaves of a block or more fill whole blocks.
    let offset = lo.map(|k| k as usize % BLOCK);
    let blocks = BlockCells::blocks_for(size, offset);
    let worst = blocks * 4 + (small as u128).min(blocks) * BLOCK_CELLS as u128;
    check_memory(worst, file, "data", &format!("a {size:?} map in blocks of {BLOCK}^3 cells"))?;
    // Second pass: the leaves straight into the blocks.
    let mut cells = LeafBlocks::new(size, lo);
    stream.walk_into(&mut cells)?;
    let cells = cells.finish();
    let res = header.resolution;
    let origin = Vec3::new(
        (lo[0] as i64 - KEY_CENTRE) as f64 * res,
        (lo[1] as i64 - KEY_CENTRE) as f64 * res,
        (lo[2] as i64 - KEY_CENTRE) as f64 * res,
    );
    OccupancyMap::from_blocks(size, origin, res, cells).map_err(|e| PermapError::map(file, "(file)", e.to_string()))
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
    /// Calls `leaf(key_min, span, state)` for every known leaf, in pre-order; checks the node
    /// count against the header and that nothing follows the stream.
    fn walk(&self, mut leaf: impl FnMut([u32; 3], u32, Cell)) -> Result<()> {
        let size = self.header.size;
        let mut cur = Cursor { at: self.header.data_at, nodes: 0 };
        if size == 0 && cur.at == self.bytes.len() {
            return Ok(());
        }
        match self.header.format {
            Format::Binary => {
                cur.nodes = 1;
                self.bt_node(&mut cur, [0; 3], 0, &mut leaf)?;
            }
            Format::Full => self.ot_node(&mut cur, [0; 3], 0, &mut leaf)?,
        }
        if cur.nodes != size {
            return Err(PermapError::map(self.file, "size", format!("says {size} nodes; the node stream holds {}", cur.nodes)));
        }
        let left = self.bytes.len() - cur.at;
        if left > 0 {
            return Err(PermapError::map(self.file, "data", format!("{left} bytes follow the end of the node stream")));
        }
        Ok(())
    }

    /// [`Stream::walk`] into `blocks`: a `.bt` node that spans one block has its subtree decoded
    /// straight into the block's cells.
    fn walk_into(&self, blocks: &mut LeafBlocks) -> Result<()> {
        if self.header.format == Format::Full {
            return self.walk(|key, span, state| blocks.leaf(key, span, state));
        }
        let mut cur = Cursor { at: self.header.data_at, nodes: 1 };
        if self.header.size == 0 && cur.at == self.bytes.len() {
            return Ok(());
        }
        self.bt_node_into(&mut cur, [0; 3], 0, blocks)
    }

    fn truncated(&self, cur: &Cursor) -> PermapError {
        PermapError::map(self.file, "data", format!("node stream ends after {} of {} nodes", cur.nodes, self.header.size))
    }

    fn too_deep(&self) -> PermapError {
        PermapError::map(self.file, "data", format!("a node nests deeper than {TREE_DEPTH}, the depth of an OctoMap tree"))
    }

    /// The key of child `i` of the node at `key` whose children span `half` keys.
    fn child_key(key: [u32; 3], i: usize, half: u32) -> [u32; 3] {
        std::array::from_fn(|a| key[a] + ((i >> a) & 1) as u32 * half)
    }

    /// A `.bt` inner node at `depth`: its two bytes of child codes, then its inner children.
    fn bt_node(&self, cur: &mut Cursor, key: [u32; 3], depth: u32, leaf: &mut impl FnMut([u32; 3], u32, Cell)) -> Result<()> {
        let Some(&[b0, b1]) = self.bytes.get(cur.at..cur.at + 2) else {
            return Err(self.truncated(cur));
        };
        cur.at += 2;
        let half = 1u32 << (TREE_DEPTH - depth - 1);
        let code = |i: usize| ((if i < 4 { b0 } else { b1 }) >> (2 * (i % 4))) & 3;
        for i in 0..8 {
            // (bit 2j, bit 2j+1): (1, 0) free, (0, 1) occupied, (1, 1) inner, (0, 0) unknown.
            match code(i) {
                0 => continue,
                1 => leaf(Self::child_key(key, i, half), half, Cell::Free),
                2 => leaf(Self::child_key(key, i, half), half, Cell::Occupied),
                _ if depth + 1 >= TREE_DEPTH => return Err(self.too_deep()),
                _ => {}
            }
            cur.nodes += 1;
        }
        for i in 0..8 {
            if code(i) == 3 {
                self.bt_node(cur, Self::child_key(key, i, half), depth + 1, leaf)?;
            }
        }
        Ok(())
    }

    /// [`Stream::bt_node`] into `blocks`, down to the nodes that span one block.
    fn bt_node_into(&self, cur: &mut Cursor, key: [u32; 3], depth: u32, blocks: &mut LeafBlocks) -> Result<()> {
        if 1 << (TREE_DEPTH - depth) == BLOCK {
            return self.bt_in_block(cur, [0; 3], depth, blocks.block_at(key));
        }
        let Some(&[b0, b1]) = self.bytes.get(cur.at..cur.at + 2) else {
            return Err(self.truncated(cur));
        };
        cur.at += 2;
        let half = 1u32 << (TREE_DEPTH - depth - 1);
        let code = |i: usize| ((if i < 4 { b0 } else { b1 }) >> (2 * (i % 4))) & 3;
        for i in 0..8 {
            match code(i) {
                0 => continue,
                1 => blocks.leaf(Self::child_key(key, i, half), half, Cell::Free),
                2 => blocks.leaf(Self::child_key(key, i, half), half, Cell::Occupied),
                _ => {}
            }
            cur.nodes += 1;
        }
        for i in 0..8 {
            if code(i) == 3 {
                self.bt_node_into(cur, Self::child_key(key, i, half), depth + 1, blocks)?;
            }
        }
        Ok(())
    }

    /// A `.bt` inner node within one block (`l`: its first cell in the block) into the block's
    /// cells.
    fn bt_in_block(&self, cur: &mut Cursor, l: [u32; 3], depth: u32, block: &mut [Cell; BLOCK_CELLS]) -> Result<()> {
        let Some(&[b0, b1]) = self.bytes.get(cur.at..cur.at + 2) else {
            return Err(self.truncated(cur));
        };
        cur.at += 2;
        let half = 1u32 << (TREE_DEPTH - depth - 1);
        let code = |i: usize| ((if i < 4 { b0 } else { b1 }) >> (2 * (i % 4))) & 3;
        for i in 0..8 {
            let state = match code(i) {
                0 => continue,
                1 => Cell::Free,
                2 => Cell::Occupied,
                _ if depth + 1 >= TREE_DEPTH => return Err(self.too_deep()),
                _ => {
                    cur.nodes += 1;
                    continue;
                }
            };
            cur.nodes += 1;
            fill_cube(block, Self::child_key(l, i, half).map(|x| x as usize), half as usize, state);
        }
        for i in 0..8 {
            if code(i) == 3 {
                self.bt_in_block(cur, Self::child_key(l, i, half), depth + 1, block)?;
            }
        }
        Ok(())
    }

    /// An `.ot` node at `depth`: its log-odds, its child mask, then its children.
    fn ot_node(&self, cur: &mut Cursor, key: [u32; 3], depth: u32, leaf: &mut impl FnMut([u32; 3], u32, Cell)) -> Result<()> {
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
            leaf(key, 1 << (TREE_DEPTH - depth), state);
            return Ok(());
        }
        if depth >= TREE_DEPTH {
            return Err(self.too_deep());
        }
        let half = 1u32 << (TREE_DEPTH - depth - 1);
        for i in 0..8 {
            if mask & (1 << i) != 0 {
                self.ot_node(cur, Self::child_key(key, i, half), depth + 1, leaf)?;
            }
        }
        Ok(())
    }
}
