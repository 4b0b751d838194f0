//! Tiles of nearby points: the candidate and cell orders that culling works on (a counting sort
//! over a uniform grid of tiles).

use crate::eval::scatter::{SortScratch, counting_sort};
use crate::geometry::{Ball, EMPTY_BOX, ball_around_points, merge_boxes, widen};

/// Points sorted into tiles of about [`POINTS_PER_TILE`] nearby points: `points` holds them
/// tile by tile, each with its index in the input, tile `t` being
/// `points[starts[t]..starts[t + 1]]` (tiles may be empty).
#[derive(Clone, Debug, Default)]
pub struct Tiling {
    pub points: Vec<TiledPoint>,
    pub starts: Vec<u32>,
}

/// A point of a [`Tiling`] and its index in the input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TiledPoint {
    pub position: [f64; 3],
    pub index: u32,
}

/// The tile size [`Tiling::new`] aims at: large enough that culling costs little next to the
/// evaluation, small enough that the tiles' balls stay small.
pub const POINTS_PER_TILE: usize = 256;

impl Tiling {
    /// Tiles over the bounding box of the `n` points `point(i)` (a [`TileGrid`] of about
    /// [`POINTS_PER_TILE`] points a tile), by a parallel counting sort.
    pub fn new(n: usize, point: impl Fn(usize) -> [f64; 3] + Sync) -> Tiling {
        let grid = TileGrid::over(n, &point, POINTS_PER_TILE);
        let mut tiling = Tiling::default();
        let item = |i: usize| TiledPoint { position: point(i), index: i as u32 };
        counting_sort(
            n,
            grid.tile_count(),
            |i| grid.tile_of(point(i)),
            item,
            &mut SortScratch::default(),
            &mut tiling.points,
            &mut tiling.starts,
        );
        tiling
    }

    /// The points of every non-empty tile.
    pub fn tiles(&self) -> impl Iterator<Item = &[TiledPoint]> {
        self.starts.windows(2).map(|w| &self.points[w[0] as usize..w[1] as usize]).filter(|t| !t.is_empty())
    }
}

/// A uniform grid of equal-sided cells (tiles) over the bounding box of some points, over the axes
/// they spread along, sized so that each tile would hold about `per_tile` of them were they
/// uniform (at most 1024 tiles an axis). Tiles are numbered x fastest.
#[derive(Clone, Copy, Debug)]
pub struct TileGrid {
    lo: [f64; 3],
    inv_side: f64,
    cells: [usize; 3],
    /// The last cell along each axis (`cells - 1`), and the tile index's stride along each.
    last: [f64; 3],
    stride: [u32; 3],
}

impl TileGrid {
    /// The grid over the `n` points `point(i)` (their bounding box by a parallel reduction).
    pub fn over(n: usize, point: &(impl Fn(usize) -> [f64; 3] + Sync), per_tile: usize) -> TileGrid {
        let (lo, hi) = bounding_box(n, point);
        let extent: [f64; 3] = std::array::from_fn(|j| if n == 0 { 0.0 } else { hi[j] - lo[j] });
        let spread: Vec<f64> = extent.iter().copied().filter(|&e| e > 1e-9).collect();
        let tiles_wanted = (n / per_tile.max(1)).max(1) as f64;
        let side =
            if spread.is_empty() { 1.0 } else { (spread.iter().product::<f64>() / tiles_wanted).powf(1.0 / spread.len() as f64) };
        let cells = std::array::from_fn(|j| ((extent[j] / side).ceil() as usize).clamp(1, 1024));
        let lo = if n == 0 { [0.0; 3] } else { lo };
        let last = std::array::from_fn(|j| (cells[j] - 1) as f64);
        let stride = [1, cells[0] as u32, (cells[0] * cells[1]) as u32];
        TileGrid { lo, inv_side: 1.0 / side, cells, last, stride }
    }

    /// How many tiles the grid has.
    pub fn tile_count(&self) -> usize {
        self.cells[0] * self.cells[1] * self.cells[2]
    }

    /// The tile of point `p` (points outside the box go to the nearest tile; NaN to 0): clamped
    /// in `f64`, then truncated (the clamp makes the unchecked conversion exact and cheaper than
    /// saturating casts: BENCHMARKS.md#parallel-branch-free-host-packing).
    #[inline]
    pub fn tile_of(&self, p: [f64; 3]) -> u32 {
        let c: [u32; 3] = std::array::from_fn(|j| {
            // `f64::max` returns 0 for NaN.
            let x = ((p[j] - self.lo[j]) * self.inv_side).max(0.0).min(self.last[j]);
            // SAFETY: `x` is in 0..=cells - 1 (at most 1023), so it converts exactly.
            unsafe { x.to_int_unchecked::<u32>() }
        });
        c[2] * self.stride[2] + c[1] * self.stride[1] + c[0]
    }
}

/// The bounding box (lo, hi) of the `n` points `point(i)`, in parallel: a plain loop over each of a
/// few parts per thread (compare-and-select, which vectorises), then the parts' boxes merged
/// (BENCHMARKS.md#parallel-branch-free-host-packing).
fn bounding_box(n: usize, point: &(impl Fn(usize) -> [f64; 3] + Sync)) -> ([f64; 3], [f64; 3]) {
    use rayon::prelude::*;
    let part = n.div_ceil(4 * rayon::current_num_threads()).max(4096);
    (0..n.div_ceil(part))
        .into_par_iter()
        .map(|c| {
            let (mut lo, mut hi) = EMPTY_BOX;
            for i in c * part..((c + 1) * part).min(n) {
                widen(&mut lo, &mut hi, point(i));
            }
            (lo, hi)
        })
        .reduce(|| EMPTY_BOX, merge_boxes)
}

/// The ball around the points of a tile.
pub fn ball_around(tile: &[TiledPoint]) -> Ball {
    ball_around_points(tile.iter().map(|p| p.position))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::distance;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn tiling_is_a_permutation_of_nearby_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for n in [0usize, 1, 7, 1000, 20_000] {
            let points: Vec<[f64; 3]> = (0..n).map(|_| [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), 0.0]).collect();
            let tiling = Tiling::new(n, |i| points[i]);
            let mut seen = vec![false; n];
            let mut tiles = 0;
            for tile in tiling.tiles() {
                tiles += 1;
                let ball = ball_around(tile);
                for p in tile {
                    let i = p.index as usize;
                    assert!(!std::mem::replace(&mut seen[i], true), "point {i} in two tiles");
                    assert_eq!(p.position, points[i]);
                    assert!(distance(points[i], ball.centre) <= ball.radius + 1e-12);
                }
            }
            assert!(seen.iter().all(|&s| s), "every point is in a tile (n = {n})");
            if n == 20_000 {
                assert!(tiles >= n / POINTS_PER_TILE / 2, "20 000 points make many tiles ({tiles})");
            }
        }
    }

    /// A point's tile is its cell of the grid, x fastest; points outside the box (and NaN, and
    /// infinities) go to the nearest tile along each axis.
    #[test]
    fn tile_of_is_the_clamped_cell() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let points: Vec<[f64; 3]> = (0..5000).map(|_| std::array::from_fn(|j| rng.random_range(-4.0..4.0 + j as f64))).collect();
        let grid = TileGrid::over(points.len(), &|i| points[i], 64);
        let cell = |p: [f64; 3], j: usize| {
            let x = ((p[j] - grid.lo[j]) * grid.inv_side).floor();
            if x.is_nan() { 0 } else { x.clamp(0.0, (grid.cells[j] - 1) as f64) as usize }
        };
        let mut probes = points.clone();
        probes.extend([
            [-100.0, 0.0, 0.0],
            [100.0, 100.0, 100.0],
            [f64::NAN, 1.0, f64::INFINITY],
            [f64::NEG_INFINITY, 0.5, -0.5],
        ]);
        for p in probes {
            let expected = (cell(p, 2) * grid.cells[1] + cell(p, 1)) * grid.cells[0] + cell(p, 0);
            assert_eq!(grid.tile_of(p) as usize, expected, "point {p:?}");
        }
        assert!(grid.tile_count() >= 5000 / 64 / 2, "about one tile per 64 points ({})", grid.tile_count());
    }

    #[test]
    fn bounding_box_is_the_points_box() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for n in [0usize, 1, 4095, 4097, 30_001] {
            let points: Vec<[f64; 3]> = (0..n).map(|_| std::array::from_fn(|_| rng.random_range(-9.0..9.0))).collect();
            let (lo, hi) = bounding_box(n, &|i| points[i]);
            for j in 0..3 {
                let (l, h) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| (l.min(p[j]), h.max(p[j])));
                assert_eq!((lo[j], hi[j]), (l, h), "n = {n}, axis {j}");
            }
        }
    }
}
