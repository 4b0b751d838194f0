//! The grid kernel's workgroups: blocks of cells as close to cubes as the grid allows, the balls
//! around them (for the reach masks), and the blocks a chunk of cells touches.

use crate::eval::layout::{Params, WORKGROUP_SIZE};
use crate::geometry::Ball;

/// The block of cells one workgroup of the grid kernel covers, along x, y and z, for a grid of
/// `n` cells along each: [`WORKGROUP_SIZE`] rows of 8 cells, as close to a cube in cells as the
/// grid allows (8 × 8 × 8 in 3D, 32 × 16 in 2D), so that the block's ball, which the workgroup
/// culls the factors against, stays small.
pub fn grid_block_cells(n: [usize; 3]) -> [u32; 3] {
    let fit = |n: usize, most: u32| (n.max(1).next_power_of_two() as u32).min(most);
    let z = fit(n[2], 8);
    let y = fit(n[1], if z <= 2 { 16 } else { 8 });
    let runs = WORKGROUP_SIZE / (y * z);
    [8 * runs, y, z]
}

impl Params {
    /// The centre of grid cell `c` (along x, y, z) relative to the scene's origin, in `f64`: the
    /// kernels' double-`f32` `origin + c·spacing`.
    pub fn cell_position(&self, c: [u64; 3]) -> [f64; 3] {
        std::array::from_fn(|j| {
            let origin = self.grid_origin[j] as f64 + self.grid_origin_lo[j] as f64;
            origin + c[j] as f64 * (self.grid_spacing[j] as f64 + self.grid_spacing_lo[j] as f64)
        })
    }

    /// The ball around grid block `b` (`grid_block_cells`; along x, y, z) clipped to the grid.
    pub fn block_ball(&self, b: [u32; 3]) -> Ball {
        let dims = [self.nx, self.ny, self.nz];
        let lo: [u64; 3] = std::array::from_fn(|j| b[j] as u64 * self.block_cells[j] as u64);
        let hi = std::array::from_fn(|j| (lo[j] + self.block_cells[j] as u64 - 1).min(dims[j] as u64 - 1));
        Ball::around_box(self.cell_position(lo), self.cell_position(hi))
    }
}

/// The blocks (`grid_block_cells`) that hold the cells `start..start + n` (x fastest) of the grid
/// of `params`: the first block along x, y and z and the counts along each (every block the
/// chunk's rows touch: whole rows of blocks once it spans two rows, whole planes once it spans two
/// planes).
pub fn chunk_blocks(params: &Params, start: u64, n: u64) -> ([u32; 3], [u32; 3]) {
    let dims = [params.nx as u64, params.ny as u64, params.nz as u64];
    let cell = |i: u64| [i % dims[0], (i / dims[0]) % dims[1], i / (dims[0] * dims[1])];
    let (a, b) = (cell(start), cell(start + n.max(1) - 1));
    let mut first = [0u32; 3];
    let mut counts = [0u32; 3];
    for j in 0..3 {
        let size = params.block_cells[j] as u64;
        // Along x (y) the chunk covers everything once it spans two rows (planes).
        let whole = (j + 1..3).any(|k| a[k] != b[k]);
        let (lo, hi) = if whole { (0, dims[j] - 1) } else { (a[j], b[j]) };
        first[j] = (lo / size) as u32;
        counts[j] = (hi / size - lo / size + 1) as u32;
    }
    (first, counts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // Seeded: the same cases every run (and no regression files written).
        #![proptest_config(ProptestConfig {
            cases: 512,
            rng_seed: proptest::test_runner::RngSeed::Fixed(2024),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// A grid kernel workgroup is WORKGROUP_SIZE rows of 8 cells, and the blocks of a chunk hold
        /// every cell of it (the kernel stores only the cells of the chunk it meets in them).
        #[test]
        fn chunk_blocks_hold_every_cell_of_the_chunk(
            nx in 1usize..70, ny in 1usize..40, nz in 1usize..12, a in 0.0f64..1.0, b in 0.0f64..1.0,
        ) {
            let cells = grid_block_cells([nx, ny, nz]);
            prop_assert_eq!(cells[0] % 8, 0);
            prop_assert_eq!(cells[0] / 8 * cells[1] * cells[2], WORKGROUP_SIZE);
            let params = Params { nx: nx as u32, ny: ny as u32, nz: nz as u32, block_cells: cells, ..Params::default() };
            let total = (nx * ny * nz) as u64;
            let start = ((a * total as f64) as u64).min(total - 1);
            let n = (((b * (total - start) as f64) as u64).max(1)).min(total - start);
            let (first, counts) = chunk_blocks(&params, start, n);
            for i in start..start + n {
                let c = [i % nx as u64, (i / nx as u64) % ny as u64, i / (nx * ny) as u64];
                for j in 0..3 {
                    let block = c[j] / cells[j] as u64;
                    prop_assert!(block >= first[j] as u64 && block < (first[j] + counts[j]) as u64, "cell {} axis {}", i, j);
                }
            }
            // No block lies wholly outside the grid.
            let dims = [nx, ny, nz];
            for j in 0..3 {
                prop_assert!(((first[j] + counts[j] - 1) * cells[j]) < dims[j] as u32);
            }
        }
    }
}
