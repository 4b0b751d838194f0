//! The clearance field of a map kept in blocks ([`BlockCells`]), kept in blocks too: one word per
//! block, either a clearance shared by the whole block (the top bit set) or the index of the
//! block's 128 words of per-cell clearance bytes after the table. The kernels (the fast CPU
//! path's `cell_clearance`, `shaders/visibility.wgsl`'s) read it when `MapParams::blocks` is 1.
//!
//! A clearance here is a lower bound of the dense field's (the Chebyshev distance in cells to the
//! nearest blocking cell, 0 exactly where a cell blocks), which is all a traversal needs to jump
//! safely: a block without a blocking cell whose nearest block with one is `D` blocks away has
//! `8·(D − 1) + 1`; a block with blocking cells has its own cells' distances within the block,
//! the block's outside counted as blocking.

use crate::scene::cells::{BLOCK, BLOCK_CELLS, BlockCells, BlockView};
use crate::scene::{Cell, OccupancyMap};

/// A table word with this bit set holds one clearance (its low byte) for the whole block.
pub const UNIFORM_CLEARANCE: u32 = 1 << 31;

/// The words of the blocked clearance field (table, then the blocks stored cell by cell), and the
/// size in cells of the box it covers (the map's box and the margin before it).
pub fn blocked_clearance(map: &OccupancyMap, cells: &BlockCells) -> (Vec<u32>, [usize; 3]) {
    let outside_blocks = map.blocks(Cell::Unknown);
    let grid = cells.block_grid();
    let offset = cells.offset();
    let padded: [usize; 3] = std::array::from_fn(|a| map.size[a] + offset[a]);
    let n = grid.iter().product::<usize>();
    // Which blocks hold a blocking cell (a block sticking out of the box does, where the outside
    // blocks).
    let sticks_out = |b: usize| {
        let bc = [b % grid[0], (b / grid[0]) % grid[1], b / (grid[0] * grid[1])];
        (0..3).any(|a| (bc[a] + 1) * BLOCK > padded[a])
    };
    let blocking: Vec<bool> = (0..n)
        .map(|b| {
            (outside_blocks && sticks_out(b))
                || match cells.block(b) {
                    BlockView::Uniform(c) => map.blocks(c),
                    BlockView::Cells(cs) => cells.stored_cells(b).any(|l| map.blocks(cs[l])),
                }
        })
        .collect();
    let block_distance = super::clearance::clearance_field(grid, |b| blocking[b], outside_blocks);
    let mut words = vec![0u32; n];
    let mut pool: Vec<u32> = Vec::new();
    for b in 0..n {
        let d = block_distance[b] as u32;
        if d > 0 {
            words[b] = UNIFORM_CLEARANCE | (8 * (d - 1) + 1).min(255);
            continue;
        }
        match cells.block(b) {
            BlockView::Uniform(_) if !sticks_out(b) => words[b] = UNIFORM_CLEARANCE,
            view => {
                let stored: Vec<bool> = {
                    let mut s = vec![false; BLOCK_CELLS];
                    cells.stored_cells(b).for_each(|l| s[l] = true);
                    s
                };
                let blocks_at = |l: usize| match &view {
                    _ if !stored[l] => outside_blocks,
                    BlockView::Uniform(c) => map.blocks(*c),
                    BlockView::Cells(cs) => map.blocks(cs[l]),
                };
                let field = super::clearance::clearance_field([BLOCK; 3], blocks_at, true);
                words[b] = (pool.len() / (BLOCK_CELLS / 4)) as u32;
                pool.extend(field.chunks(4).map(|q| q.iter().enumerate().fold(0u32, |w, (i, &v)| w | (v as u32) << (8 * i))));
            }
        }
    }
    words.extend_from_slice(&pool);
    (words, padded)
}
