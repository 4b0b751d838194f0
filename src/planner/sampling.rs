//! Seeded candidate sampling: views drawn uniformly in a region around the pose, in parallel
//! chunks of [`SAMPLING_CHUNK`] draws (chunk `i` from ChaCha8 stream `i` of the seed, so the draws
//! do not depend on the thread count), and the feasibility of a candidate's position. Both the
//! open-space planner and the reachable candidates ([`super::reach`]) draw through it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::scene::{Scene, Vec3, Viewpoint};

/// Candidates drawn per parallel chunk; chunk `i` draws from ChaCha8 stream `i` of the seed, so the
/// output depends on the seed and `n` only, not on the number of threads.
pub const SAMPLING_CHUNK: usize = 4096;
/// A draw that is rejected this many times in a row ends its chunk (the feasible region is empty
/// or nearly so).
pub const MAX_REJECTIONS: usize = 10_000;

/// Whether a candidate position is allowed: inside the bounds, not strictly inside an occluder,
/// no closer to a target's estimated position than its radius or the sensor's `min_range` (a view
/// that close could not measure the target), and with a map in a free cell: a camera cannot stand
/// inside an object.
pub fn is_feasible(scene: &Scene, p: &Vec3) -> bool {
    is_feasible_with(scene, p, 0.0)
}

/// [`is_feasible`], with every map cell within `clearance` of `p` free too.
pub fn is_feasible_with(scene: &Scene, p: &Vec3, clearance: f64) -> bool {
    let outside = |centre: &Vec3, radius: f64| (p - centre).norm_squared() >= radius * radius;
    let stand_off = |t: &crate::scene::Target| t.radius.max(scene.sensor.min_range);
    scene.bounds.contains(p, scene.dims)
        && scene.occluders.iter().all(|o| outside(&o.position, o.radius))
        && scene.targets.iter().all(|t| outside(&t.position, stand_off(t)))
        && scene.map.as_ref().is_none_or(|m| m.is_free_within(p, clearance))
}

/// A view drawn uniformly in the disc (2D) or ball (3D) of radius `budget` around `pose`, its
/// direction by [`directed`].
pub(super) fn draw(scene: &Scene, pose: &Viewpoint, budget: f64, rng: &mut ChaCha8Rng) -> Viewpoint {
    use std::f64::consts::TAU;
    if scene.dims == 2 {
        let r = budget * rng.random::<f64>().sqrt();
        let phi = TAU * rng.random::<f64>();
        let p = pose.position + Vec3::new(r * phi.cos(), r * phi.sin(), 0.0);
        directed(2, Vec3::new(p.x, p.y, 0.0), rng)
    } else {
        let unit = |rng: &mut ChaCha8Rng| {
            let z: f64 = 2.0 * rng.random::<f64>() - 1.0;
            let phi = TAU * rng.random::<f64>();
            let s = (1.0 - z * z).max(0.0).sqrt();
            Vec3::new(s * phi.cos(), s * phi.sin(), z)
        };
        let r = budget * rng.random::<f64>().cbrt();
        let p = pose.position + unit(rng) * r;
        directed(3, p, rng)
    }
}

/// A view at `p` in a direction drawn uniformly: 2D a heading in `[0, 2π)`; 3D uniform on the
/// sphere (yaw uniform, sin(pitch) uniform in [−1, 1]).
pub(super) fn directed(dims: usize, p: Vec3, rng: &mut ChaCha8Rng) -> Viewpoint {
    use std::f64::consts::TAU;
    let yaw = TAU * rng.random::<f64>();
    if dims == 2 {
        return Viewpoint { position: p, yaw, pitch: 0.0 };
    }
    let pitch = (2.0 * rng.random::<f64>() - 1.0).clamp(-1.0, 1.0).asin();
    Viewpoint { position: p, yaw, pitch }
}

/// `n` candidates drawn uniformly in the disc (2D) or ball (3D) of radius `budget` around `pose`,
/// inside `scene.bounds`, not inside an occluder nor within the minimum range of a target ([`is_feasible`]; rejected draws are redrawn), with view
/// directions uniform (2D: heading in `[0, 2π)`; 3D: uniform on the sphere). Deterministic for a
/// seed (and independent of the thread count); parallel, so `n` in the millions is fine.
///
/// If the feasible region is empty or almost so, a draw that is rejected [`MAX_REJECTIONS`] times
/// in a row ends its chunk, and fewer than `n` candidates come back (none if the region is empty);
/// [`super::sample_candidates_checked`] makes that an error.
pub fn sample_candidates(scene: &Scene, pose: &Viewpoint, budget: f64, n: usize, seed: u64) -> Vec<Viewpoint> {
    sample_chunks(scene, pose, budget, 0.0, n, seed, 0..n.div_ceil(SAMPLING_CHUNK))
}

/// The sampling chunks `chunks` of [`sample_candidates`]`(scene, pose, budget, n, seed)`, in order:
/// the candidates of a request drawn part by part are those of the whole request.
pub(super) fn sample_chunks(
    scene: &Scene,
    pose: &Viewpoint,
    budget: f64,
    clearance: f64,
    n: usize,
    seed: u64,
    chunks: std::ops::Range<usize>,
) -> Vec<Viewpoint> {
    sample_chunks_where(scene, pose, budget, n, seed, chunks, |p| is_feasible_with(scene, p, clearance))
}

/// The sampling chunks `chunks` of `n` views drawn around `pose` within `budget` as
/// [`sample_candidates`] draws them, each kept where `keep` accepts its position.
pub(super) fn sample_chunks_where(
    scene: &Scene,
    pose: &Viewpoint,
    budget: f64,
    n: usize,
    seed: u64,
    chunks: std::ops::Range<usize>,
    keep: impl Fn(&Vec3) -> bool + Sync,
) -> Vec<Viewpoint> {
    let budget = if budget.is_finite() { budget.max(0.0) } else { 0.0 };
    draw_chunks(n, seed, chunks, |rng| {
        let v = draw(scene, pose, budget, rng);
        keep(&v.position).then_some(v)
    })
}

/// The chunks `chunks` of `n` candidates drawn by `attempt` (`None`: a rejected draw, redrawn up
/// to [`MAX_REJECTIONS`] times in a row), chunk `i` from ChaCha8 stream `i` of `seed`.
pub(super) fn draw_chunks(
    n: usize,
    seed: u64,
    chunks: std::ops::Range<usize>,
    attempt: impl Fn(&mut ChaCha8Rng) -> Option<Viewpoint> + Sync,
) -> Vec<Viewpoint> {
    let parts: Vec<Vec<Viewpoint>> = chunks
        .into_par_iter()
        .map(|chunk| {
            let len = SAMPLING_CHUNK.min(n - chunk * SAMPLING_CHUNK);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(chunk as u64);
            let mut out = Vec::with_capacity(len);
            'draws: while out.len() < len {
                for _ in 0..MAX_REJECTIONS {
                    if let Some(v) = attempt(&mut rng) {
                        out.push(v);
                        continue 'draws;
                    }
                }
                break;
            }
            out
        })
        .collect();
    parts.concat()
}
