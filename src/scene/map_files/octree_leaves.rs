//! An octree's leaves, met in pre-order, gathered into a map's blocks in one walk of the tree,
//! before the map's box (the box of the known leaves) is known: a leaf of a block or more (the
//! block grid follows the key grid) is kept as a run of whole blocks; the smaller leaves of one
//! block come one after another (the block is one subtree of the tree), so they are written
//! straight into one block of cells at the end of the map's pool, which is dropped again when it
//! holds one state. The blocks are placed in the map's block table once the box is known. (The
//! `.ot` reader's walk; a `.bt` stream's blocks are decoded row by row, in `bt_blocks`.)

use std::path::Path;

use super::check_memory;
use crate::error::Result;
use crate::scene::Cell;
use crate::scene::cells::{BLOCK, BLOCK_CELLS, BlockCells};

/// Where a walk of an octree puts its known leaves.
pub trait LeafSink {
    /// The leaf of `span` keys per axis from `key` (a multiple of `span`) holds `state`.
    fn leaf(&mut self, key: [u32; 3], span: u32, state: Cell) -> Result<()>;
}

/// A leaf of whole blocks: its first block (key / [`BLOCK`]), its blocks per axis and its state.
#[derive(Clone, Copy)]
struct BlockLeaf {
    block: [u16; 3],
    span: u16,
    state: Cell,
}

/// A gathered block of one state (`UNIFORM | state`) or the index of its cells in the pool.
const UNIFORM: u32 = 1 << 31;

/// The known leaves of a tree, gathered for its map's blocks.
pub struct LeafBlocks<'a> {
    /// The file the tree comes from, for the errors.
    file: &'a Path,
    /// The box of the known cells so far (keys, `hi` exclusive); `lo` is `u32::MAX` before any.
    lo: [u32; 3],
    hi: [u32; 3],
    leaves: Vec<BlockLeaf>,
    /// The blocks met cell by cell: their block key and their [`UNIFORM`] state or pool index.
    blocks: Vec<([u16; 3], u32)>,
    pool: Vec<Cell>,
    /// The block key of the block being written (the pool's last [`BLOCK_CELLS`] cells).
    current: Option<[u32; 3]>,
}

impl<'a> LeafBlocks<'a> {
    /// No leaf yet; `file` names the tree in errors.
    pub fn new(file: &'a Path) -> LeafBlocks<'a> {
        LeafBlocks {
            file,
            lo: [u32::MAX; 3],
            hi: [0; 3],
            leaves: Vec::new(),
            blocks: Vec::new(),
            pool: Vec::new(),
            current: None,
        }
    }

    /// The box of the known cells (keys, `hi` exclusive), if there is any known cell.
    pub fn known_box(&mut self) -> Option<([u32; 3], [u32; 3])> {
        self.flush();
        (self.lo[0] != u32::MAX).then_some((self.lo, self.hi))
    }

    /// The bytes the gathered blocks' cells take.
    pub fn pool_bytes(&self) -> usize {
        self.pool.len()
    }

    /// The map's blocks for the box `lo..hi` of [`LeafBlocks::known_box`].
    pub fn into_blocks(mut self, lo: [u32; 3], hi: [u32; 3]) -> BlockCells {
        self.flush();
        let size: [usize; 3] = std::array::from_fn(|a| (hi[a] - lo[a]) as usize);
        let offset = lo.map(|k| k as usize % BLOCK);
        let base = lo.map(|k| k as usize / BLOCK);
        let mut cells = BlockCells::with_pool(size, offset, std::mem::take(&mut self.pool));
        for leaf in &self.leaves {
            let b_lo: [usize; 3] = std::array::from_fn(|a| leaf.block[a] as usize - base[a]);
            cells.fill_blocks(b_lo, b_lo.map(|b| b + leaf.span as usize), leaf.state);
        }
        for &(block, entry) in &self.blocks {
            let bc: [usize; 3] = std::array::from_fn(|a| block[a] as usize - base[a]);
            if entry & UNIFORM != 0 {
                cells.fill_blocks(bc, bc.map(|b| b + 1), STATES[(entry & 3) as usize]);
            } else {
                cells.set_pooled(bc, entry as usize);
            }
        }
        cells.settle_edges();
        cells
    }

    /// Grows the box of the known cells by `lo..hi`.
    #[inline]
    fn grow(&mut self, lo: [u32; 3], hi: [u32; 3]) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(lo[a]);
            self.hi[a] = self.hi[a].max(hi[a]);
        }
    }

    /// Files the block being written: dropped when it holds no known cell, one entry when it
    /// holds one state, else its cells stay in the pool.
    fn flush(&mut self) {
        let Some(key) = self.current.take() else { return };
        let at = self.pool.len() - BLOCK_CELLS;
        let mut rows = [0u64; BLOCK_CELLS / 8];
        let cells: &[u8] = bytemuck::cast_slice(&self.pool[at..]);
        for (r, row) in rows.iter_mut().enumerate() {
            *row = u64::from_le_bytes(cells[8 * r..8 * r + 8].try_into().expect("8 bytes"));
        }
        let first = cells[0];
        let block = key.map(|k| (k / BLOCK as u32) as u16);
        if rows.iter().all(|&r| r == u64::from_le_bytes([first; 8])) {
            self.pool.truncate(at);
            if first != Cell::Unknown as u8 {
                self.blocks.push((block, UNIFORM | first as u32));
                self.grow(key, key.map(|k| k + BLOCK as u32));
            }
            return;
        }
        // The known cells' box within the block, where the block is not inside the box already.
        let inside = (0..3).all(|a| self.lo[a] <= key[a] && key[a] + BLOCK as u32 <= self.hi[a]);
        if !inside {
            let unknown = u64::from_le_bytes([Cell::Unknown as u8; 8]);
            let (mut xs, mut ys, mut zs) = (0u64, 0u32, 0u32);
            for (r, &row) in rows.iter().enumerate() {
                let t = row ^ unknown;
                // The top bit of each byte of `t` that is not 0 (a known cell's byte).
                let known = ((t & 0x7f7f_7f7f_7f7f_7f7f).wrapping_add(0x7f7f_7f7f_7f7f_7f7f) | t) & 0x8080_8080_8080_8080;
                if known != 0 {
                    xs |= known;
                    ys |= 1 << (r % BLOCK);
                    zs |= 1 << (r / BLOCK);
                }
            }
            if xs != 0 {
                let x = [xs.trailing_zeros() / 8, (63 - xs.leading_zeros()) / 8];
                let extent = [x, [ys.trailing_zeros(), 31 - ys.leading_zeros()], [zs.trailing_zeros(), 31 - zs.leading_zeros()]];
                self.grow(std::array::from_fn(|a| key[a] + extent[a][0]), std::array::from_fn(|a| key[a] + extent[a][1] + 1));
            }
        }
        self.blocks.push((block, (at / BLOCK_CELLS) as u32));
    }

    /// Checks that `v` can take `items` more (it doubles when full, or grows to fit them).
    fn reserve<T>(v: &mut Vec<T>, file: &Path, items: usize) -> Result<()> {
        if v.len() + items > v.capacity() {
            let want = (v.capacity() * 2).max(v.len() + items).max(64);
            check_memory((want * std::mem::size_of::<T>()) as u128, file, "data", "the octree's blocks")?;
            v.reserve_exact(want - v.len());
        }
        Ok(())
    }
}

const STATES: [Cell; 3] = [Cell::Free, Cell::Occupied, Cell::Unknown];

impl LeafSink for LeafBlocks<'_> {
    #[inline]
    fn leaf(&mut self, key: [u32; 3], span: u32, state: Cell) -> Result<()> {
        if span as usize >= BLOCK {
            Self::reserve(&mut self.leaves, self.file, 1)?;
            let block = key.map(|k| (k / BLOCK as u32) as u16);
            self.leaves.push(BlockLeaf { block, span: (span / BLOCK as u32) as u16, state });
            self.grow(key, key.map(|k| k + span));
            return Ok(());
        }
        let first = key.map(|k| k & !(BLOCK as u32 - 1));
        let l: [usize; 3] = std::array::from_fn(|a| (key[a] - first[a]) as usize);
        fill_cube(self.block(first)?, l, span as usize, state);
        Ok(())
    }
}

impl LeafBlocks<'_> {
    /// The cells of the block from `key` (a multiple of [`BLOCK`]) for the leaves of the subtree
    /// that spans it; unknown where nothing was written yet.
    #[inline]
    fn block(&mut self, key: [u32; 3]) -> Result<&mut [Cell; BLOCK_CELLS]> {
        if self.current != Some(key) {
            self.flush();
            Self::reserve(&mut self.pool, self.file, BLOCK_CELLS)?;
            Self::reserve(&mut self.blocks, self.file, 1)?;
            self.pool.resize(self.pool.len() + BLOCK_CELLS, Cell::Unknown);
            self.current = Some(key);
        }
        let at = self.pool.len() - BLOCK_CELLS;
        Ok((&mut self.pool[at..]).try_into().expect("a block of cells"))
    }
}

/// Sets the cube of `span` cells per axis from `l` (in-block coordinates) of `block` to `state`
/// (clipped to the block). The small cubes of a tree's last levels are written row by row with
/// fixed-size copies (a call to `memset` per row of two cells would cost more than the row).
#[inline]
fn fill_cube(block: &mut [Cell; BLOCK_CELLS], l: [usize; 3], span: usize, state: Cell) {
    match span {
        1 => block[(l[2] * BLOCK + l[1]) * BLOCK + l[0]] = state,
        2 => fill_rows::<2>(block, l, state),
        4 => fill_rows::<4>(block, l, state),
        _ => {
            for k in l[2]..(l[2] + span).min(BLOCK) {
                for j in l[1]..(l[1] + span).min(BLOCK) {
                    let row = (k * BLOCK + j) * BLOCK;
                    block[row + l[0]..row + (l[0] + span).min(BLOCK)].fill(state);
                }
            }
        }
    }
}

/// [`fill_cube`] of a cube of `S` cells per axis that lies inside the block.
#[inline(always)]
fn fill_rows<const S: usize>(block: &mut [Cell; BLOCK_CELLS], l: [usize; 3], state: Cell) {
    for k in l[2]..l[2] + S {
        for j in l[1]..l[1] + S {
            let row = (k * BLOCK + j) * BLOCK + l[0];
            block[row..row + S].copy_from_slice(&[state; S]);
        }
    }
}
