//! The `f32` scene shared by the fast CPU path and the GPU kernels, packed from a [`Scene`] in `f64`.
//!
//! Every position is made relative to an origin (the centre of the scene's bounds) *before* it is
//! rounded to `f32`, so that scenes far from the coordinate origin keep their precision.

use crate::error::{PermapError, Result};
use crate::eval::blocks::grid_block_cells;
use crate::eval::layout::*;
use crate::scene::{Grid, Light, Profile, Scene, Vec3, Viewpoint};
use crate::vocab::TargetSelection;

/// A scene in `f32`, relative to `origin`, with everything the kernels read.
#[derive(Clone, Debug)]
pub struct PackedScene {
    pub dims: usize,
    /// The origin (bounds centre) every position is relative to, in `f64`.
    pub origin: Vec3,
    /// The scene's bounds (for [`PackedScene::candidates_coherent`]).
    pub bounds_min: Vec3,
    pub bounds_max: Vec3,
    pub targets: Vec<Target>,
    pub parabolas: Vec<Parabola>,
    /// Sorted by x (the reach masks search them by x); empty when the redundancy family is off.
    pub poses: Vec<Pose>,
    /// `params.n_classes` entries per target (empty without beliefs).
    pub classes: Vec<ClassBelief>,
    /// The parameters shared by every dispatch (per-dispatch fields are filled in later).
    pub params: Params,
    /// The visibility factor's map, when the factor is active.
    pub map: Option<PackedMap>,
}

/// The scene's map as the kernels read it: its clearance field, x fastest, dense or (for a map
/// kept in blocks, `params.blocks` 1) in blocks as `block_packing` lays it out.
#[derive(Clone, Debug)]
pub struct PackedMap {
    pub params: MapParams,
    /// Per target of the scene.
    pub targets: Vec<MapTarget>,
    /// Per cell, a byte (four a word, cell `i` in byte `i % 4` of word `i / 4`): the Chebyshev
    /// distance in cells to the nearest blocking cell (or to the outside, where it blocks), at
    /// most 255. A ray in a cell at distance `D` passes only free cells for its next `D − 1`
    /// cells of travel along every axis, which the traversal skips.
    /// The words are shared with the cache of recent maps: the requests of a planner (a node of
    /// the horizon planner's tree each) pack the same map without copying them.
    pub clearance: std::sync::Arc<[u32]>,
}

/// The clearance field of `map` (see [`PackedMap`]), from a small cache of recent maps: a
/// planner packs the same map at every step (the horizon planner at every node of its tree), and
/// the field costs milliseconds. The same `Arc` is found without hashing its cells (the cache holds
/// a `Weak`, so the map cannot have changed in place: `Arc::get_mut` refuses while it exists);
/// another `Arc` by the hash of the cells.
/// Also gives the size of the box the field covers, in cells, and its min corner relative to the
/// map's, in cells (a blocked field starts at its block grid, before the map's first cell).
fn packed_cells(map: &std::sync::Arc<crate::scene::OccupancyMap>) -> (std::sync::Arc<[u32]>, [usize; 3], [usize; 3]) {
    use std::hash::{Hash, Hasher};
    use std::sync::{Arc, Mutex, Weak};
    type Field = (Arc<[u32]>, [usize; 3], [usize; 3]);
    type Entry = (u64, Weak<crate::scene::OccupancyMap>, Field);
    static RECENT: Mutex<Vec<Entry>> = Mutex::new(Vec::new());
    const KEEP: usize = 8;
    let same = |e: &Entry| Weak::ptr_eq(&e.1, &Arc::downgrade(map)) && e.1.strong_count() > 0;
    if let Some((_, _, c)) = RECENT.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|e| same(e)) {
        return c.clone();
    }
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (map.size, map.unknown, &map.cells).hash(&mut h);
    let key = h.finish();
    if let Some((_, _, c)) = RECENT.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|e| e.0 == key) {
        return c.clone();
    }
    let (clearance, size, offset) = match &map.cells {
        crate::scene::CellStore::Dense(cells) => {
            let field =
                super::clearance::clearance_field(map.size, |i| map.blocks(cells[i]), map.blocks(crate::scene::Cell::Unknown));
            let words = field.chunks(4).map(|b| b.iter().enumerate().fold(0u32, |w, (i, &v)| w | (v as u32) << (8 * i)));
            (words.collect(), map.size, [0; 3])
        }
        crate::scene::CellStore::Blocks(cells) => {
            let (words, size) = super::block_packing::blocked_clearance(map, cells);
            (words, size, cells.offset())
        }
    };
    let entry: Entry = (key, Arc::downgrade(map), (clearance.into(), size, offset));
    let mut recent = RECENT.lock().unwrap_or_else(|e| e.into_inner());
    if recent.len() >= KEEP {
        recent.remove(0);
    }
    recent.push(entry.clone());
    entry.2
}

impl PackedMap {
    /// A point relative to the scene's origin in the map's cells, in `f64` (as the kernels place
    /// it in `f32`).
    pub fn cells_of(&self, q: [f64; 3]) -> [f64; 3] {
        let mp = &self.params;
        std::array::from_fn(|a| (q[a] - (mp.origin[a] as f64 + mp.origin_lo[a] as f64)) * mp.inv_res as f64)
    }

    /// The largest target radius, in cells.
    pub fn largest_radius(&self) -> f32 {
        self.targets.iter().map(|t| t.radius).fold(0.0, f32::max)
    }

    /// Packs the map of `scene` (whose visibility factor is active), relative to `origin`.
    fn new(scene: &Scene, origin: &Vec3) -> Result<PackedMap> {
        let map = scene.map.as_ref().expect("an active visibility factor has a map");
        check_delta("visibility", scene.factors.visibility.delta)?;
        if map.size.iter().any(|&n| n >= i32::MAX as usize / 2) {
            return Err(PermapError::InvalidRequest(format!(
                "the map has {:?} cells along x, y, z; the f32 paths take fewer than 2^30 along each",
                map.size
            )));
        }
        let outside_blocks = map.blocks(crate::scene::Cell::Unknown);
        let (clearance, size, offset) = packed_cells(map);
        if clearance.len() >= 1 << 30 {
            return Err(PermapError::DoesNotFit(format!(
                "the map's clearance field takes {} words; the f32 paths index fewer than 2^30",
                clearance.len()
            )));
        }
        let res = map.resolution;
        let corner = map.origin - Vec3::new(offset[0] as f64, offset[1] as f64, offset[2] as f64) * res;
        let (o, o_lo) = rel_split(&corner, origin);
        let targets = scene
            .targets
            .iter()
            .map(|t| {
                let p = (t.position - corner) / res;
                MapTarget { position: [p.x as f32, p.y as f32, p.z as f32], radius: (t.radius / res) as f32 }
            })
            .collect();
        let params = MapParams {
            origin: o,
            inv_res: (1.0 / res) as f32,
            origin_lo: o_lo,
            delta: scene.factors.visibility.delta as f32,
            size: [size[0] as u32, size[1] as u32, size[2] as u32],
            rays: scene.visibility_rays() as u32,
            outside_blocks: outside_blocks as u32,
            range_cells: (scene.sensor.range / res) as f32,
            reach_extra: ((scene.dims as f64).sqrt() / 2.0) as f32,
            blocks: matches!(map.cells, crate::scene::CellStore::Blocks(_)) as u32,
        };
        Ok(PackedMap { params, targets, clearance })
    }
}

fn rel(p: &Vec3, origin: &Vec3) -> [f32; 3] {
    let d = p - origin;
    [d.x as f32, d.y as f32, d.z as f32]
}

/// `x` as a double-`f32`: `hi = x as f32`, `lo = (x - hi) as f32`.
pub fn split(x: f64) -> (f32, f32) {
    let hi = x as f32;
    (hi, (x - hi as f64) as f32)
}

/// `p - origin` as a double-`f32` (hi, lo) per component.
pub fn rel_split(p: &Vec3, origin: &Vec3) -> ([f32; 3], [f32; 3]) {
    let d = p - origin;
    let (x, y, z) = (split(d.x), split(d.y), split(d.z));
    ([x.0, y.0, z.0], [x.1, y.1, z.1])
}

/// `x` as (hi, lo) with `hi` rounded to 11 significant bits (so `i·hi` is exact for `i < 2^13`).
fn split_short(x: f64) -> (f32, f32) {
    let hi = f32::from_bits((x as f32).to_bits() & 0xFFFF_E000);
    (hi, (x - hi as f64) as f32)
}

fn unit(v: &Vec3) -> [f32; 3] {
    let u = v.normalize();
    [u.x as f32, u.y as f32, u.z as f32]
}

fn check_delta(name: &str, delta: f64) -> Result<()> {
    if delta > MAX_DELTA {
        return Err(PermapError::InvalidRequest(format!(
            "factors.{name}.delta = {delta:e} is above {MAX_DELTA:e}, the largest strength the f32 paths accept"
        )));
    }
    Ok(())
}

/// The packed parabola of vertex `v`, axis `u`, width `w`, strength `delta`.
fn parabola(v: &Vec3, u: &Vec3, w: f64, delta: f64, profile: Profile, origin: &Vec3) -> Parabola {
    let w2 = w * w;
    // Beyond w² = 20 the smooth profile differs from the paper's by less than δ·2e-9.
    let (scale, smooth) = match profile {
        Profile::Smooth if w2 <= SMOOTH_AS_PAPER_W2 => (delta / w2.exp_m1(), 1),
        _ => (delta, 0),
    };
    let (vertex, vertex_lo) = rel_split(v, origin);
    Parabola {
        vertex,
        inv_w2: (1.0 / w2) as f32,
        axis: unit(u),
        scale: scale as f32,
        vertex_lo,
        w2: w2 as f32,
        is_smooth: smooth,
        _pad: [0; 3],
    }
}

impl PackedScene {
    /// Packs `scene` (it must be valid).
    pub fn new(scene: &Scene) -> Result<PackedScene> {
        let f = &scene.factors;
        check_delta("occlusion", f.occlusion.delta)?;
        check_delta("light", f.light.delta)?;
        check_delta("redundancy", f.redundancy.delta)?;
        let origin = (scene.bounds.min + scene.bounds.max) * 0.5;
        let n_classes = scene.class_count().unwrap_or(0);
        let mut targets = Vec::with_capacity(scene.targets.len());
        let mut parabolas = Vec::new();
        let mut classes = Vec::new();
        for (k, t) in scene.targets.iter().enumerate() {
            let first = parabolas.len();
            if f.occlusion.enabled {
                for (j, o) in scene.occluders.iter().enumerate() {
                    let axis = o.position - t.position;
                    parabolas.push(parabola(
                        &o.position,
                        &axis,
                        scene.occlusion_width(k, j),
                        f.occlusion.delta,
                        f.profile,
                        &origin,
                    ));
                }
            }
            if f.light.enabled {
                for light in &scene.lights {
                    let axis = match light {
                        Light::Point { position } => t.position - position,
                        Light::Directional { direction } => *direction,
                    };
                    parabolas.push(parabola(&t.position, &axis, f.light.width, f.light.delta, f.profile, &origin));
                }
            }
            let p = &t.covariance;
            let det = if scene.dims == 2 { p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)] } else { p.determinant() };
            let mut entropy = 0.0;
            let first_class = classes.len();
            if let Some(probs) = &t.class_probs {
                for &x in probs {
                    let xlx = if x > 0.0 { x * x.ln() } else { 0.0 };
                    entropy -= xlx;
                    classes.push(ClassBelief { x: x as f32, x_ln_x: xlx as f32 });
                }
            }
            targets.push(Target {
                position: rel(&t.position, &origin),
                first_parabola: first as u32,
                parabola_count: (parabolas.len() - first) as u32,
                first_class: first_class as u32,
                _pad: [0; 2],
                cov_a: [p[(0, 0)] as f32, p[(0, 1)] as f32, p[(0, 2)] as f32, p[(1, 1)] as f32],
                cov_b: [p[(1, 2)] as f32, p[(2, 2)] as f32, det as f32, entropy as f32],
            });
        }
        let mut poses: Vec<Pose> = if f.redundancy.enabled {
            scene.previous_poses.iter().map(|p| Pose { position: rel(&p.position, &origin), _pad: 0.0 }).collect()
        } else {
            Vec::new()
        };
        poses.sort_by(|a, b| a.position[0].total_cmp(&b.position[0]));
        let s = &scene.sensor;
        let half_fov = (s.fov_deg / 2.0).to_radians();
        let half_vfov = (s.vfov_deg / 2.0).to_radians();
        let tan_or_inf = |h: f64| {
            if h >= std::f64::consts::FRAC_PI_2 { 3e38 } else { h.tan() as f32 }
        };
        let sigma = f.redundancy.sigma;
        let params = Params {
            n_targets: targets.len() as u32,
            n_poses: poses.len() as u32,
            dims: scene.dims as u32,
            redundancy_scale: f.redundancy.delta as f32,
            redundancy_inv_two_sigma2: (1.0 / (2.0 * sigma * sigma)) as f32,
            redundancy_cutoff: redundancy_cutoff(f.redundancy.delta, poses.len()),
            n_classes: n_classes as u32,
            range: s.range as f32,
            min_range: s.min_range as f32,
            cos_half_fov: if half_fov >= std::f64::consts::PI { -2.0 } else { half_fov.cos() as f32 },
            tan_half_hfov: tan_or_inf(half_fov),
            tan_half_vfov: tan_or_inf(half_vfov),
            inv_var_range: (1.0 / (s.sigma_range * s.sigma_range)) as f32,
            inv_var_bearing: (1.0 / (s.sigma_bearing * s.sigma_bearing)) as f32,
            confidence_near: s.confidence_near as f32,
            confidence_far: s.confidence_far as f32,
            psi_power: f.psi_power as f32,
            ..Params::default()
        };
        let map = if scene.visibility_active() { Some(PackedMap::new(scene, &origin)?) } else { None };
        Ok(PackedScene {
            map,
            dims: scene.dims,
            origin,
            bounds_min: scene.bounds.min,
            bounds_max: scene.bounds.max,
            targets,
            parabolas,
            poses,
            classes,
            params,
        })
    }

    /// The parameters of a grid over `grid` for `sel` (all cells; chunks set `n_items`/`item_offset`).
    pub fn grid_params(&self, grid: &Grid, sel: TargetSelection) -> Params {
        let h = grid.spacing();
        let c0 = grid.cell_centre(0);
        let mut p = self.params;
        (p.grid_origin, p.grid_origin_lo) = rel_split(&c0, &self.origin);
        let (hx, hy, hz) = (split_short(h.x), split_short(h.y), split_short(h.z));
        p.grid_spacing = [hx.0, hy.0, hz.0];
        p.grid_spacing_lo = [hx.1, hy.1, hz.1];
        p.nx = grid.nx as u32;
        p.ny = grid.ny as u32;
        p.nz = grid.nz as u32;
        p.n_items = grid.cell_count() as u32;
        p.block_cells = grid_block_cells([grid.nx, grid.ny, grid.nz]);
        (p.selection, p.reduction) = selection_codes(sel);
        p
    }

    /// Candidate `i` of a request, packed.
    pub(crate) fn candidate(&self, i: usize, c: &Viewpoint) -> Candidate {
        let (position, position_lo) = rel_split(&c.position, &self.origin);
        Candidate { position, yaw: crate::geometry::wrap_yaw(c.yaw) as f32, position_lo, index: i as u32 }
    }
}
