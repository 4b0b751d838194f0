//! The second pass over a checked `.bt` node stream: the nodes that span one block decoded into
//! the map's pool, in parallel (each block on its own, into its own place: the same pool whatever
//! the thread count), then the pool, the leaves of a block or more and the box of the known cells
//! made into the map's blocks.
//!
//! A block's 8³ cells (x fastest, a row of 8 cells along x is 8 bytes) are written by rows, not by
//! leaves: the node's codes give the block's 64 rows (a table from two children's codes to a row
//! of 4 + 4 cells), an inner child of 4³ cells then its 16 rows of 4 cells (2 + 2) and an inner
//! child of 2³ cells its 4 rows of 2 cells. Whether a block holds one state is read from the codes
//! on the way, not from the cells.

use std::mem::MaybeUninit;
use std::path::Path;

use rayon::prelude::*;

use super::bt_scan::{BlockNode, BtParts, children_coded};
use super::check_memory;
use crate::error::Result;
use crate::scene::Cell;
use crate::scene::cells::{BLOCK, BLOCK_CELLS, BlockCells, block_state};

/// The cell a leaf's code stands for; an inner node's code (3) stands for unknown here, and the
/// rows written for it are overwritten by its children's.
const CELL_OF_CODE: [u8; 4] = [Cell::Unknown as u8, Cell::Free as u8, Cell::Occupied as u8, Cell::Unknown as u8];

/// Two children's codes (`n & 3` the child at lower x) as a row of `2·W` bytes (`W` cells each).
const fn rows_of_pairs(width: u32) -> [u64; 16] {
    let mut t = [0u64; 16];
    let mut n = 0;
    while n < 16 {
        let (a, b) = (CELL_OF_CODE[n & 3] as u64, CELL_OF_CODE[n >> 2] as u64);
        let mut x = 0;
        while x < width {
            t[n] |= a << (8 * x) | b << (8 * (x + width));
            x += 1;
        }
        n += 1;
    }
    t
}

/// A block node's two children at x = 0, 4 as a row of 8 cells.
const ROW8: [u64; 16] = rows_of_pairs(4);
/// A 4³ node's two children at x = 0, 2 as a row of 4 cells.
const ROW4: [u64; 16] = rows_of_pairs(2);
/// A 2³ node's two children at x = 0, 1 as a row of 2 cells.
const ROW2: [u64; 16] = rows_of_pairs(1);

/// The states of `codes`'s leaf children (a bit `1 << cell` each).
#[inline(always)]
fn leaf_states(codes: u32) -> u8 {
    ((children_coded(codes, 1) != 0) as u8) << Cell::Free as u8
        | ((children_coded(codes, 2) != 0) as u8) << Cell::Occupied as u8
        | ((children_coded(codes, 0) != 0) as u8) << Cell::Unknown as u8
}

/// The two bytes at `at` of a checked stream.
#[inline(always)]
fn word(bytes: &[u8], at: usize) -> u32 {
    u16::from_le_bytes([bytes[at], bytes[at + 1]]) as u32
}

/// Writes `n` bytes of `value` (little-endian) at `at` of `cells`.
#[inline(always)]
fn put<const N: usize>(cells: &mut [u8; BLOCK_CELLS], at: usize, value: u64) {
    cells[at..at + N].copy_from_slice(&value.to_le_bytes()[..N]);
}

/// Decodes the block node at `at` of a checked stream into `cells` (in-block index
/// `(k·8 + j)·8 + i`), writing every cell; gives the states it holds (a bit `1 << cell` each).
fn decode_block(bytes: &[u8], mut at: usize, cells: &mut [u8; BLOCK_CELLS]) -> u8 {
    let codes = word(bytes, at);
    at += 2;
    let mut states = leaf_states(codes);
    for half in 0..4 {
        // The children at y = 4·(half & 1), z = 4·(half >> 1): 16 rows of the same cells.
        let row = ROW8[((codes >> (4 * half)) & 15) as usize];
        let (y, z) = (4 * (half & 1), 4 * (half >> 1));
        for dz in 0..4 {
            for dy in 0..4 {
                put::<8>(cells, ((z + dz) * BLOCK + y + dy) * BLOCK, row);
            }
        }
    }
    let mut inner = children_coded(codes, 3);
    while inner != 0 {
        let i = (inner.trailing_zeros() / 2) as usize;
        inner &= inner - 1;
        let corner = [4 * (i & 1), 4 * ((i >> 1) & 1), 4 * (i >> 2)];
        let codes = word(bytes, at);
        at += 2;
        states |= leaf_states(codes);
        for half in 0..4 {
            let row = ROW4[((codes >> (4 * half)) & 15) as usize];
            let (y, z) = (corner[1] + 2 * (half & 1), corner[2] + 2 * (half >> 1));
            for dz in 0..2 {
                for dy in 0..2 {
                    put::<4>(cells, ((z + dz) * BLOCK + y + dy) * BLOCK + corner[0], row);
                }
            }
        }
        let mut inner = children_coded(codes, 3);
        while inner != 0 {
            let j = (inner.trailing_zeros() / 2) as usize;
            inner &= inner - 1;
            let [x, y, z] = [corner[0] + 2 * (j & 1), corner[1] + 2 * ((j >> 1) & 1), corner[2] + 2 * (j >> 2)];
            let codes = word(bytes, at);
            at += 2;
            states |= leaf_states(codes);
            for half in 0..4 {
                let row = ROW2[((codes >> (4 * half)) & 15) as usize];
                put::<2>(cells, ((z + (half >> 1)) * BLOCK + y + (half & 1)) * BLOCK + x, row);
            }
        }
    }
    states
}

/// The top bit of each byte of `row` (8 cells) that is a known cell's.
#[inline(always)]
fn known_bytes(row: &[u8]) -> u64 {
    let t = u64::from_le_bytes(row.try_into().expect("8 bytes")) ^ u64::from_le_bytes([Cell::Unknown as u8; 8]);
    ((t & 0x7f7f_7f7f_7f7f_7f7f).wrapping_add(0x7f7f_7f7f_7f7f_7f7f) | t) & 0x8080_8080_8080_8080
}

/// The first (or, `last`, one past the last) in-block coordinate along `axis` of a known cell of a
/// block's `cells`, which holds one; the planes are looked at from that side inwards.
fn known_edge(cells: &[Cell], axis: usize, last: bool) -> u32 {
    let cells: &[u8] = bytemuck::cast_slice(cells);
    let row = |j: usize, k: usize| known_bytes(&cells[(k * BLOCK + j) * BLOCK..][..BLOCK]);
    if axis == 0 {
        let xs = (0..BLOCK * BLOCK).fold(0, |xs, r| xs | row(r % BLOCK, r / BLOCK));
        return if last { (63 - xs.leading_zeros()) / 8 + 1 } else { xs.trailing_zeros() / 8 };
    }
    let plane_known = |c: usize| (0..BLOCK).any(|o| if axis == 1 { row(c, o) } else { row(o, c) } != 0);
    let at = if last { (0..BLOCK).rev().find(|&c| plane_known(c)).map(|c| c + 1) } else { (0..BLOCK).find(|&c| plane_known(c)) };
    at.expect("a kept block holds a known cell") as u32
}

/// What became of a decoded block: its cells kept, or one state (unknown: nothing known).
const KEPT: u8 = u8::MAX;

/// A box of keys (`hi` exclusive), empty while `lo` is `u32::MAX`.
#[derive(Clone, Copy)]
struct KeyBox {
    lo: [u32; 3],
    hi: [u32; 3],
}

impl KeyBox {
    fn union(self, o: KeyBox) -> KeyBox {
        KeyBox { lo: std::array::from_fn(|a| self.lo[a].min(o.lo[a])), hi: std::array::from_fn(|a| self.hi[a].max(o.hi[a])) }
    }
}

/// Blocks decoded by one task.
const TASK_BLOCKS: usize = 128;

/// The decoded blocks of a checked stream: their pool (a place per block node, in stream order),
/// what became of each and the box of the known cells, the leaves' included.
pub struct DecodedBlocks {
    pool: Vec<Cell>,
    kinds: Vec<u8>,
    lo: [u32; 3],
    hi: [u32; 3],
}

/// Decodes every block node of `parts` (a checked stream of `bytes`); the pool's memory is checked
/// first (`file` names it in errors).
pub fn decode_blocks(bytes: &[u8], parts: &BtParts, file: &Path) -> Result<DecodedBlocks> {
    let n = parts.blocks.len();
    check_memory((n * (BLOCK_CELLS + 1)) as u128, file, "data", "the octree's blocks")?;
    let mut pool: Vec<Cell> = Vec::with_capacity(n * BLOCK_CELLS);
    let mut kinds = vec![0u8; n];
    let leaves = KeyBox { lo: parts.lo, hi: parts.hi };
    let found = parts
        .blocks
        .par_chunks(TASK_BLOCKS)
        .zip(pool.spare_capacity_mut()[..n * BLOCK_CELLS].par_chunks_mut(TASK_BLOCKS * BLOCK_CELLS))
        .zip(kinds.par_chunks_mut(TASK_BLOCKS))
        .map(|((nodes, places), kinds)| decode_task(bytes, nodes, places, kinds, leaves))
        .reduce(|| leaves, KeyBox::union);
    // SAFETY: every task wrote each cell of its places, one block of cells per block node.
    unsafe { pool.set_len(n * BLOCK_CELLS) };
    Ok(DecodedBlocks { pool, kinds, lo: found.lo, hi: found.hi })
}

/// Decodes `nodes` into `places` (a block of cells each) and notes what became of each in `kinds`;
/// gives `known` grown by the blocks that hold a known cell.
fn decode_task(bytes: &[u8], nodes: &[BlockNode], places: &mut [MaybeUninit<Cell>], kinds: &mut [u8], known: KeyBox) -> KeyBox {
    let mut known = known;
    let mut cells = [0u8; BLOCK_CELLS];
    for ((node, place), kind) in nodes.iter().zip(places.chunks_exact_mut(BLOCK_CELLS)).zip(kinds) {
        let states = decode_block(bytes, node.at, &mut cells);
        let key = node.block.map(|b| b as u32 * BLOCK as u32);
        *kind = if states & (states - 1) == 0 { states.trailing_zeros() as u8 } else { KEPT };
        if *kind != Cell::Unknown as u8 {
            known = known.union(KeyBox { lo: key, hi: key.map(|k| k + BLOCK as u32) });
        }
        // SAFETY: `decode_block` writes only `Cell` discriminants (the tables hold nothing else),
        // and `place` is a block of cells.
        unsafe { std::ptr::copy_nonoverlapping(cells.as_ptr(), place.as_mut_ptr() as *mut u8, BLOCK_CELLS) };
    }
    known
}

impl DecodedBlocks {
    /// The box of the known cells (keys, `hi` exclusive), if there is any known cell. The box of
    /// the blocks and leaves that hold one is known; at each of its faces that only kept blocks
    /// reach, those blocks' cells say how far in from the face the known ones start.
    pub fn known_box(&self, parts: &BtParts) -> Option<([u32; 3], [u32; 3])> {
        if self.lo[0] == u32::MAX {
            return None;
        }
        let coarse = KeyBox { lo: self.lo, hi: self.hi };
        // Whether a leaf or a block of one known state reaches each face (then it is the box's).
        let mut reached = [[false; 3]; 2];
        let mut reach = |lo: [u32; 3], hi: [u32; 3]| {
            for a in 0..3 {
                reached[0][a] |= lo[a] == coarse.lo[a];
                reached[1][a] |= hi[a] == coarse.hi[a];
            }
        };
        for leaf in &parts.leaves {
            let lo = leaf.block.map(|b| b as u32 * BLOCK as u32);
            reach(lo, lo.map(|k| k + leaf.span as u32 * BLOCK as u32));
        }
        for (node, &kind) in parts.blocks.iter().zip(&self.kinds) {
            if kind != KEPT && kind != Cell::Unknown as u8 {
                let lo = node.block.map(|b| b as u32 * BLOCK as u32);
                reach(lo, lo.map(|k| k + BLOCK as u32));
            }
        }
        let mut fine = coarse;
        let open: Vec<(usize, bool)> =
            (0..3).flat_map(|a| [(a, false), (a, true)]).filter(|&(a, last)| !reached[last as usize][a]).collect();
        for &(a, last) in &open {
            if last { fine.hi[a] = coarse.lo[a] } else { fine.lo[a] = coarse.hi[a] }
        }
        for (place, (node, _)) in parts.blocks.iter().zip(&self.kinds).enumerate().filter(|(_, (_, k))| **k == KEPT) {
            let key = node.block.map(|b| b as u32 * BLOCK as u32);
            for &(a, last) in &open {
                let cells = &self.pool[place * BLOCK_CELLS..][..BLOCK_CELLS];
                if last && key[a] + BLOCK as u32 == coarse.hi[a] {
                    fine.hi[a] = fine.hi[a].max(key[a] + known_edge(cells, a, true));
                } else if !last && key[a] == coarse.lo[a] {
                    fine.lo[a] = fine.lo[a].min(key[a] + known_edge(cells, a, false));
                }
            }
        }
        Some((fine.lo, fine.hi))
    }

    /// The bytes the kept blocks' cells take.
    pub fn pool_bytes(&self) -> usize {
        self.kinds.iter().filter(|&&k| k == KEPT).count() * BLOCK_CELLS
    }

    /// The map's blocks for the box `lo..hi` of [`DecodedBlocks::known_box`]. A kept block at the
    /// box's far edges whose stored cells (those inside the box) hold one state becomes uniform;
    /// the places of the blocks that left the pool are taken by the pool's last kept blocks.
    pub fn into_blocks(self, parts: &BtParts, lo: [u32; 3], hi: [u32; 3]) -> BlockCells {
        let DecodedBlocks { mut pool, mut kinds, .. } = self;
        let size: [usize; 3] = std::array::from_fn(|a| (hi[a] - lo[a]) as usize);
        let offset = lo.map(|k| k as usize % BLOCK);
        let base = lo.map(|k| k as usize / BLOCK);
        // The blocks are visited in pool order, so that their cells are read front to back.
        let cut = hi.map(|k| k as usize % BLOCK != 0);
        if cut.contains(&true) {
            for (place, (node, kind)) in parts.blocks.iter().zip(kinds.iter_mut()).enumerate() {
                let key = node.block.map(|b| b as usize * BLOCK);
                if *kind == KEPT && (0..3).any(|a| cut[a] && key[a] + BLOCK > hi[a] as usize) {
                    let n: [usize; 3] = std::array::from_fn(|a| (hi[a] as usize - key[a]).min(BLOCK));
                    if let Some(state) = block_state(&pool[place * BLOCK_CELLS..][..BLOCK_CELLS], n) {
                        *kind = state as u8;
                    }
                }
            }
        }
        let kept = kinds.iter().filter(|&&k| k == KEPT).count();
        // Each place below `kept` that no kept block holds takes the next kept block beyond it.
        let mut places: Vec<usize> = (0..kinds.len()).collect();
        let mut movers = (kept..kinds.len()).filter(|&p| kinds[p] == KEPT);
        for hole in (0..kept).filter(|&p| kinds[p] != KEPT) {
            let from = movers.next().expect("as many kept blocks beyond the kept count as places free below it");
            pool.copy_within(from * BLOCK_CELLS..(from + 1) * BLOCK_CELLS, hole * BLOCK_CELLS);
            places[from] = hole;
        }
        pool.truncate(kept * BLOCK_CELLS);
        // The pool was sized for every block node; the map keeps only what it holds.
        if pool.capacity() > 2 * pool.len() {
            pool.shrink_to_fit();
        }
        let mut cells = BlockCells::with_pool(size, offset, pool);
        for leaf in &parts.leaves {
            let b_lo: [usize; 3] = std::array::from_fn(|a| leaf.block[a] as usize - base[a]);
            cells.fill_blocks(b_lo, b_lo.map(|b| b + leaf.span as usize), leaf.state);
        }
        for ((node, &kind), &place) in parts.blocks.iter().zip(&kinds).zip(&places) {
            // A block with no known cell may lie outside the box; the others lie inside it.
            if kind == Cell::Unknown as u8 {
                continue;
            }
            let bc: [usize; 3] = std::array::from_fn(|a| node.block[a] as usize - base[a]);
            if kind == KEPT {
                cells.set_pooled(bc, place);
            } else {
                cells.fill_blocks(bc, bc.map(|b| b + 1), STATES[kind as usize]);
            }
        }
        cells
    }
}

const STATES: [Cell; 3] = [Cell::Free, Cell::Occupied, Cell::Unknown];
