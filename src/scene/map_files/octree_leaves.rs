//! An octree's leaves, met in pre-order, straight into a map's blocks: a leaf of a block or more
//! (the block grid follows the key grid) sets whole table entries; the smaller leaves of one
//! block come one after another (the block is one subtree of the tree), so they are gathered in
//! one block of cells that is stored once, as one entry when it holds one state.

use crate::scene::Cell;
use crate::scene::cells::{BLOCK, BLOCK_CELLS, BlockCells};

/// The blocks of a map being filled from its leaves.
pub struct LeafBlocks {
    cells: BlockCells,
    /// The key of the block grid's first cell (the map's first key rounded down to a block).
    base: [u32; 3],
    /// The block whose small leaves are being gathered, and its cells.
    current: Option<[usize; 3]>,
    block: [Cell; BLOCK_CELLS],
}

impl LeafBlocks {
    /// The blocks of a map of `size` cells whose first cell has the key `lo`, every cell unknown.
    pub fn new(size: [usize; 3], lo: [u32; 3]) -> LeafBlocks {
        let offset = lo.map(|k| k as usize % BLOCK);
        LeafBlocks {
            cells: BlockCells::uniform(size, offset, Cell::Unknown),
            base: lo.map(|k| k - k % BLOCK as u32),
            current: None,
            block: [Cell::Unknown; BLOCK_CELLS],
        }
    }

    /// The leaf of `span` keys per axis from `key` (inside the map) holds `state`.
    #[inline]
    pub fn leaf(&mut self, key: [u32; 3], span: u32, state: Cell) {
        let p: [usize; 3] = std::array::from_fn(|a| (key[a] - self.base[a]) as usize);
        let span = span as usize;
        if span >= BLOCK {
            let b_lo = p.map(|x| x / BLOCK);
            let b_hi: [usize; 3] = std::array::from_fn(|a| (p[a] + span).div_ceil(BLOCK));
            self.cells.fill_blocks(b_lo, b_hi, state);
            return;
        }
        let l = p.map(|x| x % BLOCK);
        fill_cube(self.block_at(key), l, span, state);
    }

    /// The cells of the block holding `key`, to fill with the leaves of its subtree; the block
    /// gathered before is stored. A subtree without known leaves (a file may hold one) may lie
    /// outside the map: its block stays unknown and is never stored.
    #[inline]
    pub fn block_at(&mut self, key: [u32; 3]) -> &mut [Cell; BLOCK_CELLS] {
        let bc: [usize; 3] = std::array::from_fn(|a| key[a].wrapping_sub(self.base[a]) as usize / BLOCK);
        if self.current != Some(bc) {
            self.flush();
            self.current = Some(bc);
        }
        &mut self.block
    }

    /// Stores the gathered block, if any, and starts the next one unknown.
    fn flush(&mut self) {
        if let Some(bc) = self.current.take() {
            if self.block.iter().any(|&c| c != Cell::Unknown) {
                self.cells.set_block(bc, &self.block);
                self.block.fill(Cell::Unknown);
            }
        }
    }

    /// The filled blocks.
    pub fn finish(mut self) -> BlockCells {
        self.flush();
        self.cells
    }
}

/// Sets the cube of `span` cells per axis from `l` (in-block coordinates) of `block` to `state`
/// (clipped to the block). The small cubes of a tree's last levels are written row by row with
/// fixed-size copies (a call to `memset` per row of two cells would cost more than the row).
#[inline]
pub fn fill_cube(block: &mut [Cell; BLOCK_CELLS], l: [usize; 3], span: usize, state: Cell) {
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
