//! Random floor plans for `permap experiment --world maps`: rooms from a recursive subdivision of a
//! square building, walls with a door in each, furniture blocks, targets in free space, lights on the
//! outer walls, and the occupancy map of it all.
//!
//! The geometry is kept exactly ([`Rect`]s, on a grid of `resolution` so that the map holds it without
//! loss): the ground truth ([`crate::sim::truth`]) measures occlusion against these rectangles, the
//! planner reads the rasterised [`OccupancyMap`] (the visibility factor) and, for the paper's
//! occlusion factor, discs that cover every rectangle ([`FloorPlan::discs`]).
//!
//! How a plan is drawn (all from one seed, in this order):
//! * **Rooms**: the inside of the outer walls is split, recursively, across its longer side while
//!   that side is longer than `max_room`, at a uniform position that leaves both parts at least
//!   `min_room` and keeps the new wall `door_margin` away from every existing door; the new wall gets
//!   one door of `door_width`, at least `door_margin` from its ends. A subdivision tree with one door
//!   per split connects every room.
//! * **Furniture**: per room a uniform count in `furniture_per_room`, each an axis-aligned block with
//!   sides uniform in `furniture_size`, either against one wall or free-standing, keeping `passage`
//!   from the room's other walls, from the other blocks and from the doors (so no room is cut off).
//! * **Targets** (counts and sizes from [`WorldConfig`]): uniform in the building, kept
//!   `target_clearance` from every wall and block, apart from each other as in the circle worlds, and
//!   outside the planner's discs.
//! * **Lights** as the circle worlds have them: on distinct outer walls (their inner faces). As there,
//!   walls do not shadow the lights (back-lighting is the same formula in the truth and the planner).
//! * **Start**: uniform, free with the robot's clearance.

use std::f64::consts::PI;
use std::sync::Arc;

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{PermapError, Result};
use crate::geometry::Rect;
use crate::scene::{Bounds, Vec3, Viewpoint};
use crate::seeds::mix_seed;
use crate::sim::building::{FloorPlan, FloorPlanConfig};
use crate::sim::world::{World, WorldConfig, border_lights, true_target};

impl FloorPlanConfig {
    /// Rejects parameters the generator cannot use, naming the field.
    pub fn check(&self, world: &WorldConfig) -> Result<()> {
        let bad = |field: &str, m: String| Err(PermapError::InvalidRequest(format!("floor plan: {field} {m}")));
        for (field, v) in [
            ("resolution", self.resolution),
            ("wall_thickness", self.wall_thickness),
            ("min_room", self.min_room),
            ("max_room", self.max_room),
            ("door_width", self.door_width),
            ("disc_pitch", self.disc_pitch),
            ("world.size", world.size),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("is {v}; expected a finite length > 0"));
            }
        }
        for (field, v) in [
            ("door_margin", self.door_margin),
            ("passage", self.passage),
            ("target_clearance", self.target_clearance),
            ("robot_clearance", self.robot_clearance),
            ("world.target_radius", world.target_radius),
            ("world.clearance", world.clearance),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("is {v}; expected a finite length >= 0"));
            }
        }
        let (s0, s1) = self.furniture_size;
        if !(s0.is_finite() && s0 > 0.0 && s1 >= s0 && s1.is_finite()) {
            return bad("furniture_size", format!("is ({s0}, {s1}); expected 0 < min <= max"));
        }
        if self.furniture_per_room.0 > self.furniture_per_room.1 {
            return bad("furniture_per_room", format!("is {:?}; expected min <= max", self.furniture_per_room));
        }
        let cells = world.size / self.resolution;
        if (cells - cells.round()).abs() > 1e-6 || cells.round() < 1.0 {
            return bad("resolution", format!("{} does not divide the building's side {} m", self.resolution, world.size));
        }
        if cells.round() > 20_000.0 {
            return bad("resolution", format!("{} gives {} cells a side; at most 20000", self.resolution, cells.round()));
        }
        if self.wall_thickness < self.resolution {
            return bad("wall_thickness", format!("{} is thinner than one cell ({} m)", self.wall_thickness, self.resolution));
        }
        if self.min_room < self.door_width + 2.0 * self.door_margin {
            return bad(
                "min_room",
                format!(
                    "{} cannot hold a door ({} m) and its margins ({} m each)",
                    self.min_room, self.door_width, self.door_margin
                ),
            );
        }
        if world.size < 2.0 * self.wall_thickness + self.min_room {
            return bad("world.size", format!("{} m leaves no room inside walls of {} m", world.size, self.wall_thickness));
        }
        if world.classes < 3 {
            return bad("world.classes", format!("is {}; the simulator needs at least 3", world.classes));
        }
        if world.lights > 4 {
            return bad("world.lights", format!("is {}; at most 4 (one per outer wall)", world.lights));
        }
        if 2.0 * world.border_margin >= world.size {
            return bad("world.border_margin", format!("{} leaves no room for the lights", world.border_margin));
        }
        Ok(())
    }
}

/// A rectangle in whole cells, half-open: `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct CellRect {
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
}

impl CellRect {
    fn overlaps(&self, o: &CellRect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }

    fn grown(&self, m: i64) -> CellRect {
        CellRect { x0: self.x0 - m, y0: self.y0 - m, x1: self.x1 + m, y1: self.y1 + m }
    }

    fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    fn metres(&self, res: f64) -> Rect {
        Rect::new(self.x0 as f64 * res, self.y0 as f64 * res, self.x1 as f64 * res, self.y1 as f64 * res)
    }
}

const MAX_TRIES: usize = 100_000;
const SPLIT_TRIES: usize = 64;
const FURNITURE_TRIES: usize = 200;
pub(crate) const FLOORPLAN: u64 = 0x0046_4c4f_4f52;

/// A uniform integer in `lo..=hi`, or `None` when the range is empty.
fn pick(rng: &mut ChaCha8Rng, lo: i64, hi: i64) -> Option<i64> {
    (lo <= hi).then(|| rng.random_range(lo..=hi))
}

/// Draws one floor-plan world from `seed`.
pub fn generate(world: &WorldConfig, config: &FloorPlanConfig, seed: u64) -> Result<World> {
    config.check(world)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let res = config.resolution;
    let cells = |v: f64| (v / res).round() as i64;
    let n = cells(world.size);
    let t = cells(config.wall_thickness).max(1);
    let (min_room, max_room) = (cells(config.min_room), cells(config.max_room));
    let (door, margin) = (cells(config.door_width), cells(config.door_margin));
    let mut walls = vec![
        CellRect { x0: 0, y0: 0, x1: n, y1: t },
        CellRect { x0: 0, y0: n - t, x1: n, y1: n },
        CellRect { x0: 0, y0: t, x1: t, y1: n - t },
        CellRect { x0: n - t, y0: t, x1: n, y1: n - t },
    ];
    let mut doors: Vec<CellRect> = Vec::new();
    let mut rooms: Vec<CellRect> = Vec::new();
    let mut todo = vec![CellRect { x0: t, y0: t, x1: n - t, y1: n - t }];
    while let Some(r) = todo.pop() {
        let (w, h) = (r.x1 - r.x0, r.y1 - r.y0);
        let vertical = w >= h;
        let (long, lo, across_lo, across_hi) = if vertical { (w, r.x0, r.y0, r.y1) } else { (h, r.y0, r.x0, r.x1) };
        let mut split = None;
        if long > max_room {
            for _ in 0..SPLIT_TRIES {
                let Some(s) = pick(&mut rng, lo + min_room, lo + long - min_room - t) else { break };
                let wall = if vertical {
                    CellRect { x0: s, y0: across_lo, x1: s + t, y1: across_hi }
                } else {
                    CellRect { x0: across_lo, y0: s, x1: across_hi, y1: s + t }
                };
                if doors.iter().all(|d| !wall.grown(margin + t).overlaps(d)) {
                    split = Some((s, wall));
                    break;
                }
            }
        }
        let Some((s, wall)) = split else {
            rooms.push(r);
            continue;
        };
        let Some(d) = pick(&mut rng, across_lo + margin, across_hi - margin - door) else {
            rooms.push(r);
            continue;
        };
        let (gap, before, after, first, second) = if vertical {
            (
                CellRect { x0: s, y0: d, x1: s + t, y1: d + door },
                CellRect { y1: d, ..wall },
                CellRect { y0: d + door, ..wall },
                CellRect { x1: s, ..r },
                CellRect { x0: s + t, ..r },
            )
        } else {
            (
                CellRect { x0: d, y0: s, x1: d + door, y1: s + t },
                CellRect { x1: d, ..wall },
                CellRect { x0: d + door, ..wall },
                CellRect { y1: s, ..r },
                CellRect { y0: s + t, ..r },
            )
        };
        doors.push(gap);
        walls.extend([before, after].into_iter().filter(|p| !p.is_empty()));
        todo.push(second);
        todo.push(first);
    }
    let furniture = place_furniture(&mut rng, config, &rooms, &doors);
    let mut plan = FloorPlan::from_rects(
        *config,
        world.size,
        walls.iter().map(|r| r.metres(res)).collect(),
        furniture.iter().map(|r| r.metres(res)).collect(),
        doors.iter().map(|r| r.metres(res)).collect(),
    )?;
    plan.rooms = rooms.iter().map(|r| r.metres(res)).collect();

    let inner = (t as f64 * res, (n - t) as f64 * res);
    let radius = world.target_radius;
    let mut targets = Vec::with_capacity(world.targets);
    for _ in 0..world.targets {
        let mut found = None;
        for _ in 0..MAX_TRIES {
            let p = Vec3::new(rng.random_range(inner.0..inner.1), rng.random_range(inner.0..inner.1), 0.0);
            let clear = plan.obstacles().all(|r| r.distance(&p) >= radius + config.target_clearance)
                && plan.discs.iter().all(|o| (p - o.position).norm() >= o.radius + radius)
                && targets
                    .iter()
                    .all(|o: &crate::sim::world::TrueTarget| (p - o.position).norm() >= 2.0 * radius + world.clearance);
            if clear {
                found = Some(p);
                break;
            }
        }
        let p = found.ok_or_else(|| {
            PermapError::InvalidRequest(format!(
                "could not place {} targets in the free space of a {} m floor plan (seed {seed})",
                world.targets, world.size
            ))
        })?;
        targets.push(true_target(&mut rng, world, p));
    }
    let lights = border_lights(&mut rng, world.lights, inner, (world.border_margin, world.size - world.border_margin));
    let mut start = None;
    for _ in 0..MAX_TRIES {
        let p = Vec3::new(rng.random_range(inner.0..inner.1), rng.random_range(inner.0..inner.1), 0.0);
        if plan.is_free(&p, config.robot_clearance)
            && plan.discs.iter().all(|o| (p - o.position).norm() > o.radius)
            && targets.iter().all(|o| (p - o.position).norm() >= radius + world.clearance)
        {
            start = Some(Viewpoint { position: p, yaw: rng.random_range(-PI..PI), pitch: 0.0 });
            break;
        }
    }
    let start = start.ok_or_else(|| PermapError::InvalidRequest(format!("no free start position in floor plan seed {seed}")))?;
    Ok(World {
        bounds: Bounds { min: Vec3::zeros(), max: Vec3::new(world.size, world.size, 0.0) },
        targets,
        occluders: Vec::new(),
        lights,
        start,
        classes: world.classes,
        plan: Some(Arc::new(plan)),
    })
}

/// The furniture of every room, in room order.
fn place_furniture(rng: &mut ChaCha8Rng, config: &FloorPlanConfig, rooms: &[CellRect], doors: &[CellRect]) -> Vec<CellRect> {
    let cells = |v: f64| (v / config.resolution).round() as i64;
    let (s0, s1) = (cells(config.furniture_size.0).max(1), cells(config.furniture_size.1).max(1));
    let pass = cells(config.passage);
    let mut placed: Vec<CellRect> = Vec::new();
    for room in rooms {
        let (c0, c1) = config.furniture_per_room;
        let count = rng.random_range(c0..=c1);
        for _ in 0..count {
            for _ in 0..FURNITURE_TRIES {
                let (a, b) = (rng.random_range(s0..=s1), rng.random_range(s0..=s1));
                let against: bool = rng.random_bool(0.5);
                let side = rng.random_range(0..4);
                let xs = (room.x0, room.x1 - a);
                let ys = (room.y0, room.y1 - b);
                let corner = if against {
                    match side {
                        0 => pick(rng, ys.0, ys.1).map(|y| (xs.0, y)),
                        1 => pick(rng, ys.0, ys.1).map(|y| (xs.1, y)),
                        2 => pick(rng, xs.0, xs.1).map(|x| (x, ys.0)),
                        _ => pick(rng, xs.0, xs.1).map(|x| (x, ys.1)),
                    }
                } else {
                    pick(rng, xs.0 + pass, xs.1 - pass).and_then(|x| pick(rng, ys.0 + pass, ys.1 - pass).map(|y| (x, y)))
                };
                let Some((x, y)) = corner else { continue };
                let block = CellRect { x0: x, y0: y, x1: x + a, y1: y + b };
                // Each gap to the room's walls is either closed or wide enough to pass.
                let gaps = [block.x0 - room.x0, room.x1 - block.x1, block.y0 - room.y0, room.y1 - block.y1];
                let fits = gaps.iter().all(|&g| g == 0 || g >= pass)
                    && gaps.iter().all(|&g| g >= 0)
                    && doors.iter().all(|d| !block.grown(pass).overlaps(d))
                    && placed.iter().all(|o| !block.grown(pass).overlaps(o));
                if fits {
                    placed.push(block);
                    break;
                }
            }
        }
    }
    placed
}

/// Draws `count` floor-plan worlds; world `i` uses the seed `mix_seed(seed, [FLOORPLAN, i])`.
pub fn generate_many(world: &WorldConfig, config: &FloorPlanConfig, seed: u64, count: usize) -> Result<Vec<World>> {
    (0..count).map(|i| generate(world, config, mix_seed(seed, &[FLOORPLAN, i as u64]))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Cell;
    use crate::sim::building::covering_discs;

    #[test]
    fn rect_entry_and_distance() {
        let r = Rect::new(1.0, 1.0, 2.0, 3.0);
        let q = Vec3::new(0.0, 2.0, 0.0);
        assert_eq!(r.entry(&q, &Vec3::new(1.0, 0.0, 0.0), f64::INFINITY), Some(1.0));
        assert_eq!(r.entry(&q, &Vec3::new(-1.0, 0.0, 0.0), f64::INFINITY), None);
        assert_eq!(r.entry(&q, &Vec3::new(0.5, 0.0, 0.0), 1.0), None, "the segment ends before the rectangle");
        assert!((r.distance(&Vec3::new(0.0, 0.0, 0.0)) - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(r.distance(&Vec3::new(1.5, 2.0, 0.0)), 0.0);
    }

    #[test]
    fn covering_discs_cover_the_rectangle() {
        let r = Rect::new(0.0, 0.0, 1.2, 0.1);
        let discs = covering_discs(&r, 0.5);
        assert_eq!(discs.len(), 3);
        for i in 0..=24 {
            for j in 0..=4 {
                let p = Vec3::new(1.2 * i as f64 / 24.0, 0.1 * j as f64 / 4.0, 0.0);
                assert!(discs.iter().any(|o| (p - o.position).norm() <= o.radius + 1e-12), "{p:?} uncovered");
            }
        }
    }

    #[test]
    fn map_cells_are_the_rectangles() {
        let cfg = FloorPlanConfig::default();
        let plan = FloorPlan::from_rects(cfg, 1.0, vec![Rect::new(0.2, 0.3, 0.4, 0.35)], vec![], vec![]).unwrap();
        let occupied: Vec<usize> = (0..plan.map.cells.len()).filter(|&i| plan.map.cells[i] == Cell::Occupied).collect();
        // Columns 4..8 of row 6: the rectangle is 4 cells by 1.
        assert_eq!(occupied, (4..8).map(|i| 6 * 20 + i).collect::<Vec<_>>());
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let world = WorldConfig::default();
        let bad = FloorPlanConfig { resolution: 0.03, ..FloorPlanConfig::default() };
        let e = bad.check(&world).unwrap_err().to_string();
        assert!(e.contains("resolution"), "{e}");
        let bad = FloorPlanConfig { min_room: 1.0, ..FloorPlanConfig::default() };
        assert!(bad.check(&world).unwrap_err().to_string().contains("min_room"));
    }
}
