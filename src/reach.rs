//! Which factors can reach a region: the conservative culling of the fast CPU path.
//!
//! A parabola factor is exactly 1 outside its parabola and a redundancy factor is exactly 1 beyond
//! its cut-off, so the fast path evaluates, for a tile of nearby points, only the factors that
//! some point of the tile's bounding ball can feel. The tests here are conservative: a factor is
//! dropped only when every point of the ball is outside it by a margin far larger than the
//! rounding of the `f32` kernels, so culling never changes a value.

use crate::packed::{CULL_MARGIN, PackedScene};
use crate::scatter::{SortScratch, counting_sort};

/// The ball around a tile of points (positions relative to the scene's origin, as in
/// [`PackedScene`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    pub centre: [f64; 3],
    pub radius: f64,
}

impl Ball {
    /// The ball around the box `lo..=hi`.
    pub fn around_box(lo: [f64; 3], hi: [f64; 3]) -> Ball {
        let centre = std::array::from_fn(|i| 0.5 * (lo[i] + hi[i]));
        let radius = (0..3).map(|i| (0.5 * (hi[i] - lo[i])).powi(2)).sum::<f64>().sqrt();
        Ball { centre, radius }
    }
}

/// The factors that reach one tile: per target the indices of its parabolas (into
/// [`PackedScene::parabolas`]), and the indices of the previous poses.
#[derive(Clone, Debug, Default)]
pub struct Reach {
    /// Target `k`'s parabolas are `parabolas[starts[k]..starts[k + 1]]`.
    starts: Vec<usize>,
    parabolas: Vec<u32>,
    poses: Vec<u32>,
}

/// Slack added to the ball's radius: relative to the distances involved, ≈ 10⁴ times the `f32`
/// rounding of the kernels' inside-tests ([`CULL_MARGIN`]).
fn margin(distance: f64) -> f64 {
    CULL_MARGIN as f64 * (1.0 + distance)
}

impl Reach {
    /// Fills `self` with the factors of `scene` that some point of `ball` can feel (reusing the
    /// allocations).
    pub fn fill(&mut self, scene: &PackedScene, ball: &Ball) {
        self.starts.clear();
        self.parabolas.clear();
        self.poses.clear();
        self.starts.push(0);
        for t in &scene.targets {
            let first = t.first_parabola as usize;
            for i in first..first + t.parabola_count as usize {
                if parabola_reaches(scene, i, ball) {
                    self.parabolas.push(i as u32);
                }
            }
            self.starts.push(self.parabolas.len());
        }
        for i in 0..scene.poses.len() {
            if pose_reaches(scene, i, ball) {
                self.poses.push(i as u32);
            }
        }
    }

    /// Every factor of `scene` (no culling).
    pub fn all(scene: &PackedScene) -> Reach {
        let mut starts = vec![0];
        let mut parabolas = Vec::with_capacity(scene.parabolas.len());
        for t in &scene.targets {
            let first = t.first_parabola;
            parabolas.extend(first..first + t.parabola_count);
            starts.push(parabolas.len());
        }
        Reach { starts, parabolas, poses: (0..scene.poses.len() as u32).collect() }
    }

    /// The parabolas of target `k` that reach the tile.
    #[inline(always)]
    pub fn parabolas(&self, k: usize) -> &[u32] {
        &self.parabolas[self.starts[k]..self.starts[k + 1]]
    }

    /// The previous poses that reach the tile.
    #[inline(always)]
    pub fn poses(&self) -> &[u32] {
        &self.poses
    }
}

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

/// Per group of points (a workgroup's candidates or block of grid cells), which factors can reach
/// the group's ball, as bit masks: every GPU kernel reads them (`shaders/masks.wgsl`) instead of
/// testing the factors itself.
/// Group `g` has [`ReachMasks::stride`] words from `g·stride`: per target `words_per_target`
/// words (bit `b` of word `w`: the target's parabola `32w + b`), then the previous poses'
/// words (bit `b` of word `w`: pose `32w + b`); at least one word of each kind.
#[derive(Clone, Debug, Default)]
pub struct ReachMasks {
    pub words: Vec<u32>,
    pub words_per_target: usize,
    pub stride: usize,
}

impl ReachMasks {
    /// The masks of the groups of `group` consecutive points of the `n` points `point(i)`
    /// (positions relative to the scene's origin), each group's ball around its points, in
    /// parallel (reusing the memory).
    pub fn fill(&mut self, scene: &PackedScene, n: usize, point: impl Fn(usize) -> [f64; 3] + Sync, group: usize) {
        let ball = |g: usize| ball_around_points((g * group..((g + 1) * group).min(n)).map(&point));
        self.fill_balls(scene, n.div_ceil(group), ball, None);
    }

    /// The words per target and per group of the masks of `scene`: at least one word of each
    /// kind (empty if need be: the kernels' word loops test at their end).
    pub fn layout(scene: &PackedScene) -> (usize, usize) {
        let most_parabolas = scene.targets.iter().map(|t| t.parabola_count as usize).max().unwrap_or(0);
        let words_per_target = most_parabolas.div_ceil(32).max(1);
        let pose_words = scene.poses.len().div_ceil(32).max(1);
        (words_per_target, scene.targets.len() * words_per_target + pose_words)
    }

    /// The masks of `groups` groups, group `g` in `ball(g)`, in parallel (reusing the memory).
    /// With `only_target = Some(k)` only target `k`'s parabolas are marked (the other targets'
    /// words stay empty).
    pub fn fill_balls(
        &mut self,
        scene: &PackedScene,
        groups: usize,
        ball: impl Fn(usize) -> Ball + Sync,
        only_target: Option<usize>,
    ) {
        use rayon::prelude::*;
        let n_targets = scene.targets.len();
        (self.words_per_target, self.stride) = ReachMasks::layout(scene);
        let (wpt, stride) = (self.words_per_target, self.stride);
        let marked = only_target.map_or(0..n_targets, |k| k..k + 1);
        let params = &scene.params;
        // A pose farther than this along x from a ball's centre, beyond its radius, is beyond the
        // cut-off that pose_reaches applies (with its margin) at every distance.
        let reach = (params.redundancy_cutoff as f64 / params.redundancy_inv_two_sigma2 as f64).sqrt();
        let window = |radius: f64| (reach + radius + margin(0.0)) / (1.0 - CULL_MARGIN as f64) * (1.0 + 1e-9);
        self.words.clear();
        self.words.resize(groups * stride, 0);
        self.words.par_chunks_mut(stride).with_min_len(16).enumerate().for_each(|(g, words)| {
            let ball = ball(g);
            for k in marked.clone() {
                let t = &scene.targets[k];
                for bit in 0..t.parabola_count as usize {
                    if parabola_reaches(scene, t.first_parabola as usize + bit, &ball) {
                        words[k * wpt + bit / 32] |= 1 << (bit % 32);
                    }
                }
            }
            // The poses are sorted by x: only those within the window along x can reach.
            let (cx, w) = (ball.centre[0], window(ball.radius));
            let from = scene.poses.partition_point(|p| (p.position[0] as f64) < cx - w);
            let to = scene.poses.partition_point(|p| (p.position[0] as f64) <= cx + w);
            for i in from..to {
                if pose_reaches(scene, i, &ball) {
                    words[n_targets * wpt + i / 32] |= 1 << (i % 32);
                }
            }
        });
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
    /// in `f64`, then truncated (the clamp makes the unchecked conversion exact; the saturating
    /// `as i64` casts and integer clamps took 9-12 ms for 10⁶ points here, this 5.5-6).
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
/// few parts per thread (compare-and-select, which vectorises), then the parts' boxes merged. (A
/// reduction of one box per point took 9 ms for 10⁶ points, this one 1 ms.)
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

/// The ball around some points (that of their bounding box).
pub fn ball_around_points(points: impl Iterator<Item = [f64; 3]>) -> Ball {
    let (mut lo, mut hi) = EMPTY_BOX;
    for p in points {
        widen(&mut lo, &mut hi, p);
    }
    Ball::around_box(lo, hi)
}

/// The box that holds nothing (`+inf..-inf`): widening it by a point gives that point's box.
pub const EMPTY_BOX: ([f64; 3], [f64; 3]) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);

/// The smallest box holding the boxes `a` and `b` (either may be [`EMPTY_BOX`]).
pub fn merge_boxes(a: ([f64; 3], [f64; 3]), b: ([f64; 3], [f64; 3])) -> ([f64; 3], [f64; 3]) {
    (std::array::from_fn(|j| a.0[j].min(b.0[j])), std::array::from_fn(|j| a.1[j].max(b.1[j])))
}

/// Widens the box `lo..=hi` to hold `p`, by compare and select (vectorises, unlike `f64::min`).
#[inline(always)]
pub fn widen(lo: &mut [f64; 3], hi: &mut [f64; 3], p: [f64; 3]) {
    for j in 0..3 {
        lo[j] = if p[j] < lo[j] { p[j] } else { lo[j] };
        hi[j] = if p[j] > hi[j] { p[j] } else { hi[j] };
    }
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// Whether some point of `ball` may be inside parabola `i` (`c² / w² < a`). For `q` in the ball,
/// `a(q) ≤ a(centre) + radius` and `c(q) ≥ c(centre) - radius` (both are 1-Lipschitz), so the
/// parabola is out of reach when `(c(centre) - radius)² / w² ≥ a(centre) + radius`.
fn parabola_reaches(scene: &PackedScene, i: usize, ball: &Ball) -> bool {
    let p = &scene.parabolas[i];
    let d: [f64; 3] = std::array::from_fn(|j| ball.centre[j] - (p.vertex[j] as f64 + p.vertex_lo[j] as f64));
    let u = p.axis.map(f64::from);
    let a = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
    let off: [f64; 3] = std::array::from_fn(|j| d[j] - a * u[j]);
    let c = (off[0] * off[0] + off[1] * off[1] + off[2] * off[2]).sqrt();
    let radius = ball.radius + margin((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
    let a_max = a + radius;
    if a_max <= 0.0 {
        return false;
    }
    let c_min = c - radius;
    !(c_min > 0.0 && c_min * c_min * p.inv_w2 as f64 >= a_max)
}

/// Whether previous pose `i` may be within its factor's cut-off of some point of `ball`.
fn pose_reaches(scene: &PackedScene, i: usize, ball: &Ball) -> bool {
    let params = &scene.params;
    let dist = distance(ball.centre, scene.poses[i].position.map(f64::from));
    let nearest = (dist - ball.radius - margin(dist)).max(0.0);
    nearest * nearest * params.redundancy_inv_two_sigma2 as f64 <= params.redundancy_cutoff as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A culled parabola is exactly 1 at every point of the ball: sample points in random balls
    /// and check each dropped parabola with the model's own inside-test (in `f64`). (The poses'
    /// culling is checked end to end by tests/culling.rs.)
    #[test]
    fn culled_factors_are_one_everywhere_in_the_ball() {
        let scene = crate::bench::standard_scene(2, 7);
        let packed = PackedScene::new(&scene).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut reach = Reach::default();
        let (mut dropped, mut kept) = (0usize, 0usize);
        for _ in 0..400 {
            let centre = [rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0), 0.0];
            let radius = rng.random_range(0.01..2.0);
            let ball = Ball { centre, radius };
            reach.fill(&packed, &ball);
            for k in 0..packed.targets.len() {
                let t = &packed.targets[k];
                let first = t.first_parabola as usize;
                for i in first..first + t.parabola_count as usize {
                    if reach.parabolas(k).contains(&(i as u32)) {
                        kept += 1;
                        continue;
                    }
                    dropped += 1;
                    let p = &packed.parabolas[i];
                    for _ in 0..50 {
                        let (r, phi) = (radius * rng.random::<f64>().sqrt(), rng.random_range(0.0..std::f64::consts::TAU));
                        let q = [centre[0] + r * phi.cos(), centre[1] + r * phi.sin(), 0.0];
                        let d: [f64; 3] = std::array::from_fn(|j| q[j] - (p.vertex[j] as f64 + p.vertex_lo[j] as f64));
                        let a: f64 = (0..3).map(|j| d[j] * p.axis[j] as f64).sum();
                        let c2 = (0..3).map(|j| d[j] * d[j]).sum::<f64>() - a * a;
                        assert!(c2 * (p.inv_w2 as f64) >= a, "parabola {i} dropped but {q:?} is inside it");
                    }
                }
            }
        }
        assert!(dropped > kept / 10, "culling should drop a good share of the parabolas ({dropped} dropped, {kept} kept)");
    }

    /// Each group's masks mark exactly the factors [`Reach::fill`] keeps for the group's ball.
    #[test]
    fn reach_masks_mark_what_reaches_each_group() {
        let scene = crate::bench::standard_scene(2, 5);
        let packed = PackedScene::new(&scene).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let points: Vec<[f64; 3]> = (0..3000).map(|_| [rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0), 0.0]).collect();
        let mut masks = ReachMasks::default();
        masks.fill(&packed, points.len(), |i| points[i], 64);
        assert_eq!(masks.words.len(), points.len().div_ceil(64) * masks.stride);
        let mut reach = Reach::default();
        for (g, group) in points.chunks(64).enumerate() {
            let tiled: Vec<TiledPoint> = group.iter().map(|&position| TiledPoint { position, index: 0 }).collect();
            reach.fill(&packed, &ball_around(&tiled));
            let words = &masks.words[g * masks.stride..(g + 1) * masks.stride];
            for (k, t) in packed.targets.iter().enumerate() {
                let marked: Vec<u32> = (0..t.parabola_count)
                    .filter(|&b| words[k * masks.words_per_target + b as usize / 32] & (1 << (b % 32)) != 0)
                    .map(|b| t.first_parabola + b)
                    .collect();
                assert_eq!(marked, reach.parabolas(k), "group {g}, target {k}");
            }
            let pose_words = &words[packed.targets.len() * masks.words_per_target..];
            let marked: Vec<u32> =
                (0..packed.poses.len() as u32).filter(|&i| pose_words[i as usize / 32] & (1 << (i % 32)) != 0).collect();
            assert_eq!(marked, reach.poses(), "group {g}, poses");
        }
    }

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

    #[test]
    fn no_culling_keeps_every_factor() {
        let scene = crate::bench::standard_scene(3, 1);
        let packed = PackedScene::new(&scene).unwrap();
        let all = Reach::all(&packed);
        let total: usize = (0..packed.targets.len()).map(|k| all.parabolas(k).len()).sum();
        assert_eq!(total, packed.parabolas.len());
        assert_eq!(all.poses().len(), packed.poses.len());
        let mut huge = Reach::default();
        huge.fill(&packed, &Ball { centre: [0.0; 3], radius: 1e6 });
        assert_eq!(huge.parabolas, all.parabolas);
        assert_eq!(huge.poses, all.poses);
    }
}
