//! The clearance field of a map kept in blocks ([`BlockCells`]), kept in blocks too: one word per
//! block, either a clearance shared by the whole block (the top bit set) or the index of the
//! block's 128 words of per-cell clearance bytes after the table. The kernels (the fast CPU
//! path's `cell_clearance`, `shaders/visibility.wgsl`'s) read it when `MapParams::blocks` is 1.
//!
//! A clearance here is a lower bound of the dense field's (the Chebyshev distance in cells to the
//! nearest blocking cell, 0 exactly where a cell blocks), which is all a traversal needs to jump
//! safely: a block without a blocking cell whose nearest block with one is `D` blocks away has
//! `8·(D − 1) + 1`; a block with blocking cells has its cells' distances to the blocking cells of
//! the block and its 26 neighbours, up to [`NEAR_REACH`] + 1 (the neighbourhood's outside is at
//! least that far).

use rayon::prelude::*;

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
    // The blocking cells of every block with some (the cells of a block sticking out of the box
    // count as the outside does).
    let near: Vec<usize> = (0..n).filter(|&b| block_distance[b] == 0).collect();
    let masks: Vec<BlockMask> = near
        .par_iter()
        .map(|&b| {
            let mut stored = [false; BLOCK_CELLS];
            cells.stored_cells(b).for_each(|l| stored[l] = true);
            let view = cells.block(b);
            let mut mask = [0u64; BLOCK];
            for l in 0..BLOCK_CELLS {
                let blocks = match &view {
                    _ if !stored[l] => outside_blocks,
                    BlockView::Uniform(c) => map.blocks(*c),
                    BlockView::Cells(cs) => map.blocks(cs[l]),
                };
                mask[l / 64] |= (blocks as u64) << (l % 64);
            }
            mask
        })
        .collect();
    let mut mask_index = vec![u32::MAX; n];
    for (i, &b) in near.iter().enumerate() {
        mask_index[b] = i as u32;
    }
    let outside_mask = if outside_blocks { [u64::MAX; BLOCK] } else { [0; BLOCK] };
    let mask_at = |bc: [i64; 3]| -> BlockMask {
        if (0..3).any(|a| bc[a] < 0 || bc[a] >= grid[a] as i64) {
            return outside_mask;
        }
        let b = ((bc[2] as usize * grid[1]) + bc[1] as usize) * grid[0] + bc[0] as usize;
        match mask_index[b] {
            u32::MAX => [0; BLOCK],
            i => masks[i as usize],
        }
    };
    // The per-cell fields of the blocks with blocking cells (none for a block all of whose cells
    // block: its uniform word says 0).
    let fields: Vec<Option<Box<[u8; BLOCK_CELLS]>>> = near
        .par_iter()
        .enumerate()
        .map(|(i, &b)| {
            if masks[i] == [u64::MAX; BLOCK] && !sticks_out(b) {
                return None;
            }
            let bc = [b % grid[0], (b / grid[0]) % grid[1], b / (grid[0] * grid[1])].map(|x| x as i64);
            Some(Box::new(near_clearance(|d| mask_at(std::array::from_fn(|a| bc[a] + d[a] - 1)))))
        })
        .collect();
    let mut words = vec![0u32; n];
    let mut pool: Vec<u32> = Vec::new();
    let mut next_near = 0;
    for b in 0..n {
        let d = block_distance[b] as u32;
        if d > 0 {
            words[b] = UNIFORM_CLEARANCE | (8 * (d - 1) + 1).min(255);
            continue;
        }
        match &fields[next_near] {
            None => words[b] = UNIFORM_CLEARANCE,
            Some(field) => {
                words[b] = (pool.len() / (BLOCK_CELLS / 4)) as u32;
                pool.extend(field.chunks(4).map(|q| q.iter().enumerate().fold(0u32, |w, (i, &v)| w | (v as u32) << (8 * i))));
            }
        }
        next_near += 1;
    }
    words.extend_from_slice(&pool);
    (words, padded)
}

/// The blocking cells of a block: bit `j·8 + i` of word `k` is set where cell `(i, j, k)` blocks.
type BlockMask = [u64; BLOCK];

/// The cells of travel a block's own field looks for blocking cells in its neighbours: one block.
pub const NEAR_REACH: usize = BLOCK;

/// The Chebyshev distance of each cell of a block to the nearest blocking cell of the block and
/// its 26 neighbours (`mask_of(d)`, the neighbour at `d - 1` blocks along x, y, z), or
/// [`NEAR_REACH`] + 1 where none lies within [`NEAR_REACH`]: the cells outside the neighbourhood
/// are at least that far. By dilating the blocking cells of the 24³ neighbourhood, one cell along
/// every axis at a time, kept as rows of bits along x.
fn near_clearance(mask_of: impl Fn([i64; 3]) -> BlockMask) -> [u8; BLOCK_CELLS] {
    const SIDE: usize = 3 * BLOCK;
    const ROW: u32 = (1 << SIDE) - 1;
    // rows[z][y]: bit x set where cell (x, y, z) of the neighbourhood is covered.
    let mut rows = [[0u32; SIDE]; SIDE];
    for dz in 0..3 {
        for dy in 0..3 {
            for dx in 0..3 {
                let m = mask_of([dx as i64, dy as i64, dz as i64]);
                for k in 0..BLOCK {
                    for j in 0..BLOCK {
                        rows[dz * BLOCK + k][dy * BLOCK + j] |= (((m[k] >> (8 * j)) & 0xff) as u32) << (8 * dx);
                    }
                }
            }
        }
    }
    let mut field = [(NEAR_REACH + 1) as u8; BLOCK_CELLS];
    // seen[k·8 + j]: the cells of the block's row (j, k) given their distance already.
    let mut seen = [0u8; BLOCK * BLOCK];
    for r in 0..=NEAR_REACH {
        if r > 0 {
            let mut wide = [[0u32; SIDE]; SIDE];
            for z in 0..SIDE {
                for y in 0..SIDE {
                    let m = rows[z][y];
                    wide[z][y] = (m | m << 1 | m >> 1) & ROW;
                }
            }
            for z in 0..SIDE {
                for y in 0..SIDE {
                    rows[z][y] = wide[z][y] | wide[z][y.saturating_sub(1)] | wide[z][(y + 1).min(SIDE - 1)];
                }
            }
            for z in 0..SIDE {
                for y in 0..SIDE {
                    wide[z][y] = rows[z][y] | rows[z.saturating_sub(1)][y] | rows[(z + 1).min(SIDE - 1)][y];
                }
            }
            rows = wide;
        }
        let mut done = true;
        for k in 0..BLOCK {
            for j in 0..BLOCK {
                let row = k * BLOCK + j;
                let mut new = ((rows[BLOCK + k][BLOCK + j] >> BLOCK) & 0xff) as u8 & !seen[row];
                seen[row] |= new;
                while new != 0 {
                    let i = new.trailing_zeros() as usize;
                    field[row * BLOCK + i] = r as u8;
                    new &= new - 1;
                }
                done &= seen[row] == 0xff;
            }
        }
        if done {
            break;
        }
    }
    field
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The Chebyshev distance of each cell of the middle block to the nearest blocking cell of the
    /// 24³ neighbourhood, capped at `NEAR_REACH + 1`, cell by cell.
    fn brute_force(blocking: &[bool]) -> Vec<u8> {
        let side = 3 * BLOCK;
        let mut out = vec![(NEAR_REACH + 1) as u8; BLOCK_CELLS];
        for l in 0..BLOCK_CELLS {
            let c = [BLOCK + l % BLOCK, BLOCK + (l / BLOCK) % BLOCK, BLOCK + l / (BLOCK * BLOCK)];
            for (o, _) in blocking.iter().enumerate().filter(|(_, b)| **b) {
                let q = [o % side, (o / side) % side, o / (side * side)];
                let d = (0..3).map(|a| c[a].abs_diff(q[a])).max().unwrap_or(0);
                out[l] = out[l].min(d.min(NEAR_REACH + 1) as u8);
            }
        }
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 24,
            rng_seed: proptest::test_runner::RngSeed::Fixed(2031),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// A block's own field is the distance to the blocking cells of its neighbourhood, capped.
        #[test]
        fn near_clearance_is_the_capped_chebyshev_distance(seed in 0u64..u64::MAX, sparsity in 20u64..4000) {
            let side = 3 * BLOCK;
            let mut state = seed | 1;
            let blocking: Vec<bool> = (0..side * side * side)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    state % sparsity == 0
                })
                .collect();
            let mask_of = |d: [i64; 3]| {
                let mut m = [0u64; BLOCK];
                for l in 0..BLOCK_CELLS {
                    let c = [d[0] as usize * BLOCK + l % BLOCK, d[1] as usize * BLOCK + (l / BLOCK) % BLOCK, d[2] as usize * BLOCK + l / 64];
                    m[l / 64] |= (blocking[(c[2] * side + c[1]) * side + c[0]] as u64) << (l % 64);
                }
                m
            };
            prop_assert_eq!(near_clearance(mask_of).to_vec(), brute_force(&blocking));
        }
    }
}
