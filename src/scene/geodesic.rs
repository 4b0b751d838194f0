//! How far a robot travels to every place it can reach: the geodesic distance field over a map's
//! free cells from a start, and the collision-free paths along it (open space: straight lines).
//!
//! The field is a Dijkstra over the cells' centres, on the moves of [`moves`] (2D: the 8
//! neighbours and the 8 knight moves, whose 16 directions keep the graph distance within 2.7% of
//! the straight line in open space; 3D: the 26 neighbours). A cell is *passable* when it is free
//! and every cell within the clearance of its centre is free too (a cell outside the map is
//! unknown, so never free); the start's own cell needs only to be free, so that a robot close to a
//! wall can leave it. A move is allowed when every cell its segment touches (closed boxes) is
//! passable, so a path never cuts a wall's corner. Edge lengths are at least one cell, so a bucket
//! queue of cell-wide buckets settles the cells exactly in Dijkstra's order in `O(cells)`.
//!
//! A point `p` in a reached cell `c` is at `distance(c) + |p − centre(c)|` (the straight piece inside
//! its own cell; in the start's cell, `|p − start|`). [`ReachField::path_to`] follows the moves back
//! to the start and shortens the polyline: the straight segment when it touches only passable
//! cells, otherwise greedily from the start where a straight segment does, so its length never
//! exceeds [`ReachField::distance`].

use std::sync::Arc;

use self::grid_cells::{BlockedRows, Move, Window, moves, passable_cells, stencil_radius};
use super::{OccupancyMap, Scene, Vec3};
use crate::error::PermapError;

mod grid_cells;
mod segment;
mod straight;

pub use straight::StraightMoves;

/// Which input of a reach request is wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReachInput {
    /// The start: outside the map, or in a cell that is not free.
    Pose,
    /// The travel budget: not a distance, or too short to leave the start's cell.
    Budget,
    /// The clearance: not a finite distance `>= 0`.
    Clearance,
}

/// A reach request that cannot be answered, with the input to blame (so that a command line can
/// name its option).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct ReachError {
    pub input: ReachInput,
    pub message: String,
}

impl From<ReachError> for PermapError {
    fn from(e: ReachError) -> PermapError {
        PermapError::InvalidRequest(e.message)
    }
}

type Result<T> = std::result::Result<T, ReachError>;

fn reach_error(input: ReachInput, message: String) -> ReachError {
    ReachError { input, message }
}

/// A [`Move`] on one window: its offset, its length in metres, and its end and the (at most 6)
/// cells it touches as flat index offsets.
#[derive(Clone, Copy, Debug)]
struct FlatMove {
    offset: [i64; 3],
    length: f64,
    to: i64,
    touches: [i64; 6],
    count: usize,
}

impl FlatMove {
    fn of(m: &Move, resolution: f64, flat: impl Fn([i64; 3]) -> i64) -> FlatMove {
        assert!(m.touches.len() <= 6, "a move touches at most 6 cells");
        let mut touches = [0i64; 6];
        for (t, &o) in touches.iter_mut().zip(&m.touches) {
            *t = flat(o);
        }
        FlatMove { offset: m.offset, length: m.length * resolution, to: flat(m.offset), touches, count: m.touches.len() }
    }
}

/// The geodesic field of a map from a start, within a budget.
#[derive(Clone, Debug)]
struct GridField {
    map: Arc<OccupancyMap>,
    /// The cells the field covers (with a finite budget, those within reach of the start and of
    /// the clearance's stencil: a field costs the budget's area, not the map's); the vectors below
    /// and the cell indices of the field are the window's.
    window: Window,
    start_cell: usize,
    passable: Vec<bool>,
    /// `passable`'s prefix counts, for asking whether a box of cells is passable (made on the
    /// first path query, so that a field nobody asks a path of does not pay for them).
    blocked: std::sync::OnceLock<BlockedRows>,
    /// Metres from the start to each cell's centre; infinite where not reached within the budget.
    distance: Vec<f64>,
    /// The move (index into `moves`) that reached each cell; `u8::MAX` at the start and unreached.
    parent: Vec<u8>,
    moves: &'static [Move],
}

/// Where a robot at a start can go within a travel budget, how far each place is, and how to get
/// there: over a map's free cells when the scene has a map, in straight lines otherwise.
#[derive(Clone, Debug)]
pub struct ReachField {
    start: Vec3,
    dims: usize,
    budget: f64,
    clearance: f64,
    grid: Option<GridField>,
}

impl ReachField {
    /// The field of `scene` from `start` up to `budget` metres (`f64::INFINITY`: the whole map),
    /// keeping `clearance` metres of free space. Errors for a budget or clearance that is not a
    /// distance `>= 0` (the budget may be infinite), and with a map for a start outside the map or
    /// not in a free cell.
    pub fn compute(scene: &Scene, start: &Vec3, clearance: f64, budget: f64) -> Result<ReachField> {
        if budget.is_nan() || budget < 0.0 {
            return Err(reach_error(ReachInput::Budget, format!("the budget {budget} is not a distance >= 0 (metres)")));
        }
        if !(clearance.is_finite() && clearance >= 0.0) {
            return Err(reach_error(
                ReachInput::Clearance,
                format!("the clearance {clearance} is not a finite distance >= 0 (metres)"),
            ));
        }
        let mut start = *start;
        if scene.dims == 2 {
            start.z = 0.0;
        }
        let grid = match &scene.map {
            None => None,
            Some(map) => Some(GridField::compute(map, &start, clearance, budget)?),
        };
        Ok(ReachField { start, dims: scene.dims, budget, clearance, grid })
    }

    /// The start.
    pub fn start(&self) -> Vec3 {
        self.start
    }

    /// The budget the field was computed to (m).
    pub fn budget(&self) -> f64 {
        self.budget
    }

    /// The clearance its paths keep (m).
    pub fn clearance(&self) -> f64 {
        self.clearance
    }

    /// An error when, with a map, no cell but the start's own is reachable within the budget (the
    /// robot cannot leave its cell: the budget is too short, or the clearance walls it in).
    pub fn check_room(&self) -> Result<()> {
        let Some(g) = &self.grid else { return Ok(()) };
        if g.distance.iter().enumerate().any(|(c, d)| c != g.start_cell && d.is_finite() && *d <= self.budget) {
            return Ok(());
        }
        Err(reach_error(
            ReachInput::Budget,
            format!(
                "no free cell of the map is reachable from the pose {:?} within the budget {} m (clearance {} m): the robot cannot leave its cell",
                self.start.iter().take(self.dims).collect::<Vec<_>>(),
                self.budget,
                self.clearance
            ),
        ))
    }

    /// Whether the field follows a map (otherwise every path is a straight line).
    pub fn has_map(&self) -> bool {
        self.grid.is_some()
    }

    /// The travel distance from the start to `p` (m), or `None` where `p` cannot be reached within
    /// the budget. Open space: the straight-line distance.
    pub fn distance(&self, p: &Vec3) -> Option<f64> {
        let p = self.planar(p);
        let d = match &self.grid {
            None => (p - self.start).norm(),
            Some(g) => g.distance_to(&self.start, &p)?,
        };
        (d <= self.budget).then_some(d)
    }

    /// A collision-free polyline from the start to `p` (both included): with a map no longer than
    /// [`ReachField::distance`], or `None` where `p` cannot be reached within the budget; in open
    /// space the straight segment, whatever its length (nothing blocks it).
    pub fn path_to(&self, p: &Vec3) -> Option<Vec<Vec3>> {
        let p = self.planar(p);
        match &self.grid {
            None => Some(vec![self.start, p]),
            Some(g) => {
                self.distance(&p)?;
                Some(g.path(&self.start, &p))
            }
        }
    }

    /// The cells reached within the budget (and the start's own, part of which always is), as
    /// (min corner, side) boxes in index order, or `None` in open space.
    pub fn reached_cells(&self) -> Option<Vec<(Vec3, f64)>> {
        let g = self.grid.as_ref()?;
        let r = g.map.resolution;
        let half = Vec3::new(0.5 * r, 0.5 * r, if self.dims == 3 { 0.5 * r } else { 0.0 });
        let [nx, ny, nz] = g.window.size;
        let lo = g.window.lo;
        let mut out = Vec::new();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = (k * ny + j) * nx + i;
                    if c == g.start_cell || (g.distance[c].is_finite() && g.distance[c] <= self.budget) {
                        out.push((g.map.cell_center(lo[0] + i, lo[1] + j, lo[2] + k) - half, r));
                    }
                }
            }
        }
        Some(out)
    }

    /// Whether the straight segment from `a` to `b` touches only cells a path may use (open
    /// space: always).
    pub fn segment_is_clear(&self, a: &Vec3, b: &Vec3) -> bool {
        self.grid.as_ref().is_none_or(|g| g.segment_is_clear(&self.planar(a), &self.planar(b)))
    }

    fn planar(&self, p: &Vec3) -> Vec3 {
        if self.dims == 2 { Vec3::new(p.x, p.y, 0.0) } else { *p }
    }
}

/// The length of a polyline.
pub fn path_length(path: &[Vec3]) -> f64 {
    path.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

impl GridField {
    fn compute(map: &Arc<OccupancyMap>, start: &Vec3, clearance: f64, budget: f64) -> Result<GridField> {
        let describe = |p: &Vec3| format!("{:?}", p.iter().take(map.dims).collect::<Vec<_>>());
        let Some([i, j, k]) = map.cell_of(start) else {
            let e = map.extent();
            return Err(reach_error(
                ReachInput::Pose,
                format!(
                    "the pose {} is outside the map (which covers {} to {})",
                    describe(start),
                    describe(&e.min),
                    describe(&e.max)
                ),
            ));
        };
        let state = map.cells[map.index(i, j, k)];
        if state != super::Cell::Free {
            return Err(reach_error(
                ReachInput::Pose,
                format!(
                    "the pose {} is in a cell of the map that is {} (cell [{i}, {j}{}]); a robot stands in a free cell",
                    describe(start),
                    if state == super::Cell::Occupied { "occupied" } else { "unknown" },
                    if map.dims == 3 { format!(", {k}") } else { String::new() }
                ),
            ));
        }
        // A reached cell's centre is within the budget of the start (a path is never shorter than
        // the straight line), so within budget/resolution + 1 cells of the start's cell; a move
        // reaches 2 cells further, and its cells' clearance reads the stencil's radius beyond.
        let half = if budget.is_finite() {
            ((budget / map.resolution).ceil() as usize).saturating_add(stencil_radius(clearance, map.resolution) + 4)
        } else {
            usize::MAX
        };
        let window = Window::around(map, [i, j, k], half);
        let start_cell = ((k - window.lo[2]) * window.size[1] + (j - window.lo[1])) * window.size[0] + (i - window.lo[0]);
        let mut passable = passable_cells(map, clearance, &window);
        passable[start_cell] = true;
        let cells = passable.len();
        let mut g = GridField {
            map: map.clone(),
            window,
            start_cell,
            blocked: std::sync::OnceLock::new(),
            passable,
            distance: vec![f64::INFINITY; cells],
            parent: vec![u8::MAX; cells],
            moves: moves(map.dims),
        };
        g.dijkstra(start, budget);
        Ok(g)
    }

    /// The window coordinates of the field's cell `c`.
    fn coords(&self, c: usize) -> [i64; 3] {
        let [nx, ny, _] = self.window.size;
        [(c % nx) as i64, ((c / nx) % ny) as i64, (c / (nx * ny)) as i64]
    }

    /// The field's cell at window coordinates `c`, if inside the window.
    fn index_of(&self, c: [i64; 3]) -> Option<usize> {
        let s = self.window.size;
        (0..3).all(|a| c[a] >= 0 && (c[a] as usize) < s[a]).then(|| (c[2] as usize * s[1] + c[1] as usize) * s[0] + c[0] as usize)
    }

    /// The field's cell holding `p`, if inside the window.
    fn cell_of(&self, p: &Vec3) -> Option<usize> {
        let c = self.map.cell_of(p)?;
        self.index_of(std::array::from_fn(|a| c[a] as i64 - self.window.lo[a] as i64))
    }

    fn centre(&self, c: usize) -> Vec3 {
        let [i, j, k] = self.coords(c);
        let lo = self.window.lo;
        self.map.cell_center(lo[0] + i as usize, lo[1] + j as usize, lo[2] + k as usize)
    }

    /// The flat index offset of a cell offset.
    fn flat(&self, o: [i64; 3]) -> i64 {
        let [nx, ny, _] = self.window.size;
        (o[2] * ny as i64 + o[1]) * nx as i64 + o[0]
    }

    /// Dijkstra with a circular queue of cell-wide buckets: every edge is at least one cell long,
    /// so the cells of one bucket cannot improve each other and are settled in any order.
    fn dijkstra(&mut self, start: &Vec3, budget: f64) {
        let res = self.map.resolution;
        let longest = self.moves.iter().map(|m| m.length).fold(0.0, f64::max);
        let n_buckets = longest.ceil() as usize + 2;
        let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); n_buckets];
        let mut settled = vec![false; self.distance.len()];
        let bucket_of = |d: f64| (d / res) as u64;
        let d0 = (start - self.centre(self.start_cell)).norm();
        self.distance[self.start_cell] = d0;
        let mut current = bucket_of(d0);
        buckets[current as usize % n_buckets].push(self.start_cell as u32);
        let mut pending = 1usize;
        let flats: Vec<FlatMove> = self.moves.iter().map(|m| FlatMove::of(m, res, |o| self.flat(o))).collect();
        // A cell at least two cells (the longest move's reach) inside the window on every axis
        // needs no bounds check of its moves' ends; the cells a move touches lie in the box
        // between its ends, so they are inside the window when its end is.
        let size = self.window.size.map(|n| n as i64);
        let dims = self.map.dims;
        let inner = |from: [i64; 3]| (0..dims).all(|a| from[a] >= 2 && from[a] < size[a] - 2);
        while pending > 0 {
            if current as f64 * res > budget {
                break;
            }
            let slot = current as usize % n_buckets;
            while let Some(c) = buckets[slot].pop() {
                pending -= 1;
                let c = c as usize;
                if settled[c] {
                    continue;
                }
                let d = self.distance[c];
                if bucket_of(d).max(current) != current {
                    continue; // a stale entry: the cell was reached by a shorter way since
                }
                if d > budget {
                    continue;
                }
                settled[c] = true;
                let from = self.coords(c);
                let checked = !inner(from);
                for (m, mv) in flats.iter().enumerate() {
                    if checked && !(0..3).all(|a| (0..size[a]).contains(&(from[a] + mv.offset[a]))) {
                        continue;
                    }
                    let to = (c as i64 + mv.to) as usize;
                    let nd = d + mv.length;
                    if nd > budget || settled[to] || nd >= self.distance[to] || !self.passable[to] {
                        continue;
                    }
                    if !mv.touches[..mv.count].iter().all(|&t| self.passable[(c as i64 + t) as usize]) {
                        continue;
                    }
                    self.distance[to] = nd;
                    self.parent[to] = m as u8;
                    // Rounding may put the sum at the current bucket's end: keep it in this one.
                    let b = bucket_of(nd).max(current);
                    buckets[b as usize % n_buckets].push(to as u32);
                    pending += 1;
                }
            }
            current += 1;
        }
        for (c, s) in settled.iter().enumerate() {
            if !s {
                self.distance[c] = f64::INFINITY;
                self.parent[c] = u8::MAX;
            }
        }
    }

    fn distance_to(&self, start: &Vec3, p: &Vec3) -> Option<f64> {
        let c = self.cell_of(p)?;
        if c == self.start_cell {
            return Some((p - start).norm());
        }
        let d = self.distance[c];
        d.is_finite().then(|| d + (p - self.centre(c)).norm())
    }

    /// The moves back from `p`'s cell to the start, then shortened (the straight segment where it
    /// is clear, else greedy line of sight).
    fn path(&self, start: &Vec3, p: &Vec3) -> Vec<Vec3> {
        if self.segment_is_clear(start, p) {
            return if start == p { vec![*start] } else { vec![*start, *p] };
        }
        let mut c = self.cell_of(p).expect("a reached point lies in the window");
        let mut chain = vec![*p];
        while c != self.start_cell {
            chain.push(self.centre(c));
            let m = &self.moves[self.parent[c] as usize];
            let [x, y, z] = self.coords(c);
            c = self.index_of([x - m.offset[0], y - m.offset[1], z - m.offset[2]]).expect("a parent lies in the window");
        }
        chain.push(*start);
        chain.reverse();
        let mut out = vec![chain[0]];
        let mut anchor = 0;
        for next in 1..chain.len() - 1 {
            if !self.segment_is_clear(&chain[anchor], &chain[next + 1]) {
                out.push(chain[next]);
                anchor = next;
            }
        }
        out.push(chain[chain.len() - 1]);
        out.dedup();
        out
    }

    /// Whether every cell the closed segment from `a` to `b` touches is passable; cells outside
    /// the window are not ([`segment::box_is_clear`] first, then the traversal).
    fn segment_is_clear(&self, a: &Vec3, b: &Vec3) -> bool {
        let blocked = self.blocked.get_or_init(|| BlockedRows::of(&self.passable, self.window.size));
        segment::box_is_clear(&segment::Lattice::of(&self.map), blocked, &self.window, a, b)
            || self.segment_traversal_is_clear(a, b)
    }

    /// [`GridField::segment_is_clear`] by a traversal of the cells the segment touches.
    fn segment_traversal_is_clear(&self, a: &Vec3, b: &Vec3) -> bool {
        let lo = self.window.lo.map(|x| x as i64);
        segment::traversal_is_clear(
            &segment::Lattice::of(&self.map),
            a,
            b,
            |c| self.index_of([c[0] - lo[0], c[1] - lo[1], c[2] - lo[2]]).is_some_and(|i| self.passable[i]),
            |_| 0,
        )
    }
}

#[cfg(test)]
mod tests;
