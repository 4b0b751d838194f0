//! Which factors can reach a region: the conservative culling of the fast CPU path.
//!
//! A parabola factor is exactly 1 outside its parabola and a redundancy factor is exactly 1 beyond
//! its cut-off, so the fast path evaluates, for a tile of nearby points, only the factors that
//! some point of the tile's bounding ball can feel. The tests here are conservative: a factor is
//! dropped only when every point of the ball is outside it by a margin far larger than the
//! rounding of the `f32` kernels, so culling never changes a value.

use crate::eval::layout::CULL_MARGIN;
use crate::eval::packing::PackedScene;
use crate::geometry::{Ball, ball_around_points, distance};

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
    /// Per group, the targets within the sensor's range of some point of its ball (with a map:
    /// the (point, target) pairs an invocation may cast visibility rays for; else 0).
    pub targets_in_range: Vec<u32>,
}

impl ReachMasks {
    /// The most loop iterations an invocation of `points` points spends on its group's masks (a
    /// word each and a factor each marked bit, over every target and the poses) and on the
    /// visibility rays to the targets in range, at most `pair_iterations` a (point, target) pair
    /// (an upper bound).
    pub fn most_iterations(&self, points: u64, pair_iterations: u64) -> u64 {
        let visits = |g: &[u32]| (g.len() + g.iter().map(|w| w.count_ones() as usize).sum::<usize>()) as u64;
        if self.stride == 0 {
            return 0;
        }
        self.words
            .chunks(self.stride)
            .zip(&self.targets_in_range)
            .map(|(g, &t)| visits(g) + points * t as u64 * pair_iterations)
            .max()
            .unwrap_or(0)
    }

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
        self.targets_in_range.clear();
        self.targets_in_range.resize(groups, 0);
        let in_range = |ball: &Ball| match &scene.map {
            None => 0,
            Some(map) => {
                let mp = &map.params;
                let centre = map.cells_of(ball.centre);
                let reach = mp.range_cells as f64 + ball.radius * mp.inv_res as f64 + 1.0;
                let planar = scene.dims == 2;
                map.targets
                    .iter()
                    .filter(|t| {
                        let dz = if planar { 0.0 } else { t.position[2] as f64 - centre[2] };
                        (t.position[0] as f64 - centre[0]).powi(2) + (t.position[1] as f64 - centre[1]).powi(2) + dz * dz
                            <= reach * reach
                    })
                    .count() as u32
            }
        };
        let groups_out = self.words.par_chunks_mut(stride).zip(self.targets_in_range.par_iter_mut());
        groups_out.with_min_len(16).enumerate().for_each(|(g, (words, targets_in_range))| {
            let ball = ball(g);
            *targets_in_range = in_range(&ball);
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
    use crate::eval::tiling::{TiledPoint, ball_around};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A culled parabola is exactly 1 at every point of the ball: sample points in random balls
    /// and check each dropped parabola with the model's own inside-test (in `f64`). (The poses'
    /// culling is checked end to end by tests/culling.rs.)
    #[test]
    fn culled_factors_are_one_everywhere_in_the_ball() {
        let scene = crate::testkit::workloads::standard_scene(2, 7);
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
        let scene = crate::testkit::workloads::standard_scene(2, 5);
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
    fn no_culling_keeps_every_factor() {
        let scene = crate::testkit::workloads::standard_scene(3, 1);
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
