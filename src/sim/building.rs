//! A floor plan's exact geometry: the walls, furniture, doors and rooms as rectangles, the discs
//! that cover them for the paper's occlusion factor, and their occupancy map. The generator that
//! draws plans is `floorplan`.

use std::sync::Arc;

use crate::error::Result;
use crate::geometry::Rect;
use crate::scene::{Cell, Occluder, OccupancyMap, Vec3};

/// The parameters of the floor-plan generator (lengths in metres). The building's side, the
/// targets, lights and classes come from [`WorldConfig`] (its occluder fields are not used).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FloorPlanConfig {
    /// Cell size of the map; every wall and block lies on this grid.
    pub resolution: f64,
    pub wall_thickness: f64,
    /// A room is never split into parts narrower than this.
    pub min_room: f64,
    /// A room longer than this along a side is split.
    pub max_room: f64,
    pub door_width: f64,
    /// Doors keep this far from the ends of their wall, and new walls this far from doors.
    pub door_margin: f64,
    /// The number of furniture blocks per room, inclusive range.
    pub furniture_per_room: (usize, usize),
    /// The sides of a furniture block, inclusive range.
    pub furniture_size: (f64, f64),
    /// Free space kept between blocks, between a block and a wall it does not touch, and in front
    /// of a door.
    pub passage: f64,
    /// Free space between a target's edge and every wall and block.
    pub target_clearance: f64,
    /// A robot position keeps this far from every wall and block (axis-aligned: the boxes grown by it).
    pub robot_clearance: f64,
    /// The planner's discs cover each rectangle in pieces no longer than this along a side.
    pub disc_pitch: f64,
}

impl Default for FloorPlanConfig {
    fn default() -> Self {
        FloorPlanConfig {
            resolution: 0.05,
            wall_thickness: 0.1,
            min_room: 2.2,
            max_room: 5.0,
            door_width: 0.9,
            door_margin: 0.3,
            furniture_per_room: (0, 2),
            furniture_size: (0.4, 1.2),
            passage: 0.6,
            target_clearance: 0.3,
            robot_clearance: 0.2,
            disc_pitch: 0.5,
        }
    }
}

/// One generated floor plan: its exact geometry, the planner's discs and the occupancy map.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorPlan {
    pub config: FloorPlanConfig,
    /// Outer and inner walls (non-overlapping pieces; a door splits a wall in two).
    pub walls: Vec<Rect>,
    pub furniture: Vec<Rect>,
    /// The door gaps (free; for the pictures).
    pub doors: Vec<Rect>,
    /// The rooms' free insides.
    pub rooms: Vec<Rect>,
    /// Discs covering every wall and block: each rectangle cut into a grid of pieces no longer than
    /// `disc_pitch` a side, one disc through each piece's corners. The planner's occluders, so that
    /// the paper's occlusion factor sees the walls as a user without a map factor would give them.
    pub discs: Vec<Occluder>,
    /// The walls and blocks rasterised (a cell is occupied when its centre lies in one); every cell
    /// is known. Space outside it is unknown, which hides (MAPS.md).
    pub map: Arc<OccupancyMap>,
}

impl FloorPlan {
    /// A plan of the square `[0, side]²` from its rectangles: the discs and the map are derived.
    pub fn from_rects(
        config: FloorPlanConfig,
        side: f64,
        walls: Vec<Rect>,
        furniture: Vec<Rect>,
        doors: Vec<Rect>,
    ) -> Result<Self> {
        let res = config.resolution;
        let n = (side / res).round() as usize;
        let mut cells = vec![Cell::Free; n * n];
        for r in walls.iter().chain(&furniture) {
            // Cells whose centres (i + 0.5)·res lie in [min, max].
            let first = |v: f64| ((v / res - 0.5).ceil().max(0.0)) as usize;
            let last = |v: f64| ((v / res - 0.5).floor() + 1.0).clamp(0.0, n as f64) as usize;
            for j in first(r.min[1])..last(r.max[1]) {
                for i in first(r.min[0])..last(r.max[0]) {
                    cells[j * n + i] = Cell::Occupied;
                }
            }
        }
        let map = OccupancyMap::new(2, [n, n, 1], Vec3::zeros(), res, cells)?;
        let discs = walls.iter().chain(&furniture).flat_map(|r| covering_discs(r, config.disc_pitch)).collect();
        Ok(FloorPlan { config, walls, furniture, doors, rooms: Vec::new(), discs, map: Arc::new(map) })
    }

    /// The walls, then the furniture (the order of the truth's per-obstacle fractions).
    pub fn obstacles(&self) -> impl Iterator<Item = &Rect> {
        self.walls.iter().chain(&self.furniture)
    }

    /// Whether `p` is inside the building's map and outside every wall and block grown by `clearance`.
    pub fn is_free(&self, p: &Vec3, clearance: f64) -> bool {
        let e = self.map.extent();
        (0..2).all(|a| p[a] >= e.min[a] && p[a] <= e.max[a]) && self.obstacles().all(|r| !r.grown(clearance).contains(p))
    }

    /// Whether the segment `a → b` keeps clear of every wall and block grown by the robot's clearance.
    pub fn segment_is_clear(&self, a: &Vec3, b: &Vec3) -> bool {
        let d = b - a;
        self.obstacles().all(|r| r.grown(self.config.robot_clearance).entry(a, &d, 1.0).is_none())
    }
}

/// Discs covering `r`: a grid of pieces at most `pitch` a side, one disc through each piece's corners.
pub(super) fn covering_discs(r: &Rect, pitch: f64) -> Vec<Occluder> {
    let (w, h) = (r.max[0] - r.min[0], r.max[1] - r.min[1]);
    let (nx, ny) = ((w / pitch).ceil().max(1.0) as usize, (h / pitch).ceil().max(1.0) as usize);
    let (pw, ph) = (w / nx as f64, h / ny as f64);
    let radius = 0.5 * pw.hypot(ph);
    let mut out = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            let position = Vec3::new(r.min[0] + (i as f64 + 0.5) * pw, r.min[1] + (j as f64 + 0.5) * ph, 0.0);
            out.push(Occluder { position, radius });
        }
    }
    out
}
