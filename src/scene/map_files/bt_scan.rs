//! The first pass over a `.bt` node stream: it checks the whole stream (its length, its depth, its
//! node count against the header, nothing after it) and finds its parts without writing a cell:
//! the nodes that span one block, by their place in the stream (so that they can be decoded apart,
//! on any thread), and the leaves of a block or more.
//!
//! A `.bt` inner node is two bytes, the 2-bit codes of its eight children (child `i` in bits
//! `2i, 2i + 1`: 1 free, 2 occupied, 3 inner, 0 unknown), its inner children's nodes following in
//! pre-order.

use std::path::Path;

use super::{TREE_DEPTH, check_memory, stream_too_deep, stream_truncated};
use crate::error::{PermapError, Result};
use crate::scene::Cell;
use crate::scene::cells::BLOCK;

/// The depth of the nodes that span one block.
const BLOCK_DEPTH: u32 = TREE_DEPTH - BLOCK.trailing_zeros();

/// The children of a node's codes that are leaves of one state (bit `2i` set for child `i`).
#[inline(always)]
pub fn children_coded(codes: u32, code: u32) -> u32 {
    let lo = codes & 0x5555;
    let hi = (codes >> 1) & 0x5555;
    match code {
        0 => !(lo | hi) & 0x5555,
        1 => lo & !hi,
        2 => hi & !lo,
        _ => lo & hi,
    }
}

/// Per byte of codes (four children), how many are known or inner (`COUNTS[b] & 15`) and how many
/// are inner (`COUNTS[b] >> 4`): two loads count a node's children (the baseline x86-64 target has
/// no population count instruction).
const COUNTS: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut b = 0;
    while b < 256 {
        let mut i = 0;
        while i < 4 {
            let code = (b >> (2 * i)) & 3;
            t[b] += (code != 0) as u8 + 16 * (code == 3) as u8;
            i += 1;
        }
        b += 1;
    }
    t
};

/// The children of `codes` that are nodes (known or inner), and those that are inner.
#[inline(always)]
fn child_counts(codes: u32) -> (u32, u32) {
    let (lo, hi) = (COUNTS[(codes & 0xff) as usize] as u32, COUNTS[(codes >> 8) as usize] as u32);
    ((lo & 15) + (hi & 15), (lo >> 4) + (hi >> 4))
}

/// A node that spans one block: where its two bytes are and its block (its first key / [`BLOCK`]).
#[derive(Clone, Copy, Debug)]
pub struct BlockNode {
    pub at: usize,
    pub block: [u16; 3],
}

/// A leaf of whole blocks: its first block (key / [`BLOCK`]), its blocks per axis and its state.
#[derive(Clone, Copy, Debug)]
pub struct BlockLeaf {
    pub block: [u16; 3],
    pub span: u16,
    pub state: Cell,
}

/// What the first pass finds in a checked stream.
pub struct BtParts {
    /// The nodes that span one block, in stream order.
    pub blocks: Vec<BlockNode>,
    /// The leaves of a block or more.
    pub leaves: Vec<BlockLeaf>,
    /// The box of [`BtParts::leaves`] (keys, `hi` exclusive); `lo` is `u32::MAX` when there is none.
    pub lo: [u32; 3],
    pub hi: [u32; 3],
}

/// Checks the `.bt` node stream of `bytes` from `data_at` against the header's `size` and finds
/// its parts; `file` names it in errors.
pub fn scan_bt(bytes: &[u8], data_at: usize, size: u64, file: &Path) -> Result<BtParts> {
    let parts = BtParts { blocks: Vec::new(), leaves: Vec::new(), lo: [u32::MAX; 3], hi: [0; 3] };
    let mut scan = Scanner { bytes, file, size, at: data_at, nodes: 0, parts };
    if size == 0 && data_at == bytes.len() {
        return Ok(scan.parts);
    }
    scan.nodes = 1;
    scan.node([0; 3], 0)?;
    if scan.nodes != size {
        return Err(PermapError::map(file, "size", format!("says {size} nodes; the node stream holds {}", scan.nodes)));
    }
    let left = bytes.len() - scan.at;
    if left > 0 {
        return Err(PermapError::map(file, "data", format!("{left} bytes follow the end of the node stream")));
    }
    Ok(scan.parts)
}

/// A walk of the stream: the next byte, the nodes met so far (a node is counted when its parent's
/// codes are read, the root from the start) and the parts found.
struct Scanner<'a> {
    bytes: &'a [u8],
    file: &'a Path,
    size: u64,
    at: usize,
    nodes: u64,
    parts: BtParts,
}

impl Scanner<'_> {
    fn truncated(&self) -> PermapError {
        stream_truncated(self.file, self.nodes, self.size)
    }

    fn too_deep(&self) -> PermapError {
        stream_too_deep(self.file)
    }

    /// The codes of the inner node at `depth` whose two bytes come next; counts its children.
    #[inline(always)]
    fn codes(&mut self, depth: u32) -> Result<u32> {
        let Some(&[b0, b1]) = self.bytes.get(self.at..self.at + 2) else {
            return Err(self.truncated());
        };
        self.at += 2;
        let codes = u16::from_le_bytes([b0, b1]) as u32;
        self.nodes += child_counts(codes).0 as u64;
        if depth + 1 >= TREE_DEPTH && children_coded(codes, 3) != 0 {
            return Err(self.too_deep());
        }
        Ok(codes)
    }

    /// Grows `v` to take one more item, its memory checked first (it doubles when full).
    fn reserve<T>(v: &mut Vec<T>, file: &Path) -> Result<()> {
        if v.len() == v.capacity() {
            let want = (v.capacity() * 2).max(64);
            check_memory((want * std::mem::size_of::<T>()) as u128, file, "data", "the octree's blocks")?;
            v.reserve_exact(want - v.len());
        }
        Ok(())
    }

    /// An inner node at `depth` above the nodes that span one block, from `key`.
    fn node(&mut self, key: [u32; 3], depth: u32) -> Result<()> {
        if depth == BLOCK_DEPTH {
            return self.block_node(key);
        }
        let codes = self.codes(depth)?;
        let half = 1u32 << (TREE_DEPTH - depth - 1);
        for i in 0..8 {
            let child: [u32; 3] = std::array::from_fn(|a| key[a] + ((i >> a) & 1) as u32 * half);
            match (codes >> (2 * i)) & 3 {
                0 => {}
                3 => self.node(child, depth + 1)?,
                c => {
                    Self::reserve(&mut self.parts.leaves, self.file)?;
                    let state = if c == 1 { Cell::Free } else { Cell::Occupied };
                    let block = child.map(|k| (k / BLOCK as u32) as u16);
                    self.parts.leaves.push(BlockLeaf { block, span: (half / BLOCK as u32) as u16, state });
                    for a in 0..3 {
                        self.parts.lo[a] = self.parts.lo[a].min(child[a]);
                        self.parts.hi[a] = self.parts.hi[a].max(child[a] + half);
                    }
                }
            }
        }
        Ok(())
    }

    /// A node that spans one block, from `key`: noted, and its subtree (two more levels of inner
    /// nodes at most) stepped over.
    fn block_node(&mut self, key: [u32; 3]) -> Result<()> {
        Self::reserve(&mut self.parts.blocks, self.file)?;
        self.parts.blocks.push(BlockNode { at: self.at, block: key.map(|k| (k / BLOCK as u32) as u16) });
        let codes = self.codes(BLOCK_DEPTH)?;
        for _ in 0..child_counts(codes).1 {
            let codes = self.codes(BLOCK_DEPTH + 1)?;
            let inner = child_counts(codes).1 as usize;
            // The nodes of 2^3 keys, one after another: their leaves counted and their depth
            // checked at once (one by one where the stream ends among them, for the count).
            let Some(words) = self.bytes.get(self.at..self.at + 2 * inner) else {
                for _ in 0..inner {
                    self.codes(BLOCK_DEPTH + 2)?;
                }
                continue;
            };
            let (mut deep, mut leaves) = (0, 0);
            for w in words.chunks_exact(2) {
                let codes = u16::from_le_bytes([w[0], w[1]]) as u32;
                deep |= children_coded(codes, 3);
                leaves += child_counts(codes).0;
            }
            self.at += 2 * inner;
            self.nodes += leaves as u64;
            if deep != 0 {
                return Err(self.too_deep());
            }
        }
        Ok(())
    }
}
