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
//! to the start and shortens the polyline where a straight segment touches only passable cells, so
//! its length never exceeds [`ReachField::distance`].

use std::sync::Arc;

use super::{OccupancyMap, Scene, Vec3};
use crate::error::PermapError;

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

/// A move between cell centres: its offset, its length in cells, and the cells (offsets) other than
/// its two ends that its segment touches.
#[derive(Clone, Debug)]
struct Move {
    offset: [i64; 3],
    length: f64,
    touches: Vec<[i64; 3]>,
}

/// The moves of the graph in `dims` dimensions: 2D the 8 neighbours and 8 knight moves, 3D the 26
/// neighbours.
fn moves(dims: usize) -> Vec<Move> {
    let mut out = Vec::new();
    let range = |a: usize| if a < dims { -2i64..=2 } else { 0..=0 };
    for dk in range(2) {
        for dj in range(1) {
            for di in range(0) {
                let o = [di, dj, dk];
                let big = o.iter().filter(|x| x.abs() == 2).count();
                let small = o.iter().filter(|x| x.abs() == 1).count();
                let keep = if dims == 2 { (big == 0 && small > 0) || (big == 1 && small == 1) } else { big == 0 && small > 0 };
                if !keep {
                    continue;
                }
                out.push(Move { offset: o, length: ((di * di + dj * dj + dk * dk) as f64).sqrt(), touches: touched(dims, o) });
            }
        }
    }
    out
}

/// The cells (offsets, other than `0` and `o`) whose closed box the segment between the centres of
/// cell `0` and cell `o` touches.
fn touched(dims: usize, o: [i64; 3]) -> Vec<[i64; 3]> {
    let mut out = Vec::new();
    let lo = |a: usize| o[a].min(0);
    let hi = |a: usize| o[a].max(0);
    for k in lo(2)..=hi(2) {
        for j in lo(1)..=hi(1) {
            for i in lo(0)..=hi(0) {
                let c = [i, j, k];
                if c == [0, 0, 0] || c == o {
                    continue;
                }
                // The segment 0.5 + t·o (cell units) against the closed box [c, c + 1] (slabs).
                let (mut t0, mut t1) = (0.0f64, 1.0f64);
                for a in 0..dims {
                    let (min, max) = (c[a] as f64, c[a] as f64 + 1.0);
                    let d = o[a] as f64;
                    if d == 0.0 {
                        if 0.5 < min || 0.5 > max {
                            t0 = 2.0;
                        }
                        continue;
                    }
                    let (ta, tb) = ((min - 0.5) / d, (max - 0.5) / d);
                    t0 = t0.max(ta.min(tb));
                    t1 = t1.min(ta.max(tb));
                }
                if t0 <= t1 + 1e-12 {
                    out.push(c);
                }
            }
        }
    }
    out
}

/// The cells of `map` a robot may pass through with `clearance`: free, with every cell whose box
/// lies within `clearance` of its centre free (and inside the map).
fn passable_cells(map: &OccupancyMap, clearance: f64) -> Vec<bool> {
    let [nx, ny, nz] = map.size;
    let free: Vec<bool> = map.cells.iter().map(|&c| c == super::Cell::Free).collect();
    if clearance <= 0.0 {
        return free;
    }
    // The stencil, row by row: for each (dj, dk), the largest |di| whose box is within the clearance.
    let reach = |d: i64| (d.abs() as f64 - 0.5).max(0.0) * map.resolution;
    let r = (clearance / map.resolution + 0.5).ceil() as i64 + 1;
    let layers = if map.dims == 3 { r } else { 0 };
    let mut rows: Vec<(i64, i64, i64)> = Vec::new();
    for dk in -layers..=layers {
        for dj in -r..=r {
            let base = reach(dj).powi(2) + reach(dk).powi(2);
            if base >= clearance * clearance {
                continue;
            }
            let mut w = 0;
            while reach(w + 1).powi(2) + base < clearance * clearance {
                w += 1;
            }
            rows.push((dj, dk, w));
        }
    }
    // Prefix counts of the cells that are not free, per row (x fastest).
    let mut prefix = vec![0u32; (nx + 1) * ny * nz];
    for row in 0..ny * nz {
        let p = &mut prefix[row * (nx + 1)..(row + 1) * (nx + 1)];
        for i in 0..nx {
            p[i + 1] = p[i] + u32::from(!free[row * nx + i]);
        }
    }
    let mut out = vec![false; free.len()];
    for k in 0..nz as i64 {
        for j in 0..ny as i64 {
            for i in 0..nx as i64 {
                let idx = map.index(i as usize, j as usize, k as usize);
                if !free[idx] {
                    continue;
                }
                out[idx] = rows.iter().all(|&(dj, dk, w)| {
                    let (jj, kk) = (j + dj, k + dk);
                    if jj < 0 || jj >= ny as i64 || kk < 0 || kk >= nz as i64 || i - w < 0 || i + w >= nx as i64 {
                        return false;
                    }
                    let p = &prefix[(kk as usize * ny + jj as usize) * (nx + 1)..];
                    p[(i + w + 1) as usize] == p[(i - w) as usize]
                });
            }
        }
    }
    out
}

/// The geodesic field of a map from a start, within a budget.
#[derive(Clone, Debug)]
struct GridField {
    map: Arc<OccupancyMap>,
    start_cell: usize,
    passable: Vec<bool>,
    /// Metres from the start to each cell's centre; infinite where not reached within the budget.
    distance: Vec<f64>,
    /// The move (index into `moves`) that reached each cell; `u8::MAX` at the start and unreached.
    parent: Vec<u8>,
    moves: Vec<Move>,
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
        Some(
            (0..g.distance.len())
                .filter(|&c| c == g.start_cell || (g.distance[c].is_finite() && g.distance[c] <= self.budget))
                .map(|c| (g.centre(c) - half, r))
                .collect(),
        )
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
        let start_cell = map.index(i, j, k);
        if map.cells[start_cell] != super::Cell::Free {
            return Err(reach_error(
                ReachInput::Pose,
                format!(
                    "the pose {} is in a cell of the map that is {} (cell [{i}, {j}{}]); a robot stands in a free cell",
                    describe(start),
                    if map.cells[start_cell] == super::Cell::Occupied { "occupied" } else { "unknown" },
                    if map.dims == 3 { format!(", {k}") } else { String::new() }
                ),
            ));
        }
        let mut passable = passable_cells(map, clearance);
        passable[start_cell] = true;
        let mut g = GridField {
            map: map.clone(),
            start_cell,
            passable,
            distance: vec![f64::INFINITY; map.cells.len()],
            parent: vec![u8::MAX; map.cells.len()],
            moves: moves(map.dims),
        };
        g.dijkstra(start, budget);
        Ok(g)
    }

    fn coords(&self, c: usize) -> [i64; 3] {
        let [nx, ny, _] = self.map.size;
        [(c % nx) as i64, ((c / nx) % ny) as i64, (c / (nx * ny)) as i64]
    }

    fn index_of(&self, c: [i64; 3]) -> Option<usize> {
        let s = self.map.size;
        (0..3).all(|a| c[a] >= 0 && (c[a] as usize) < s[a]).then(|| self.map.index(c[0] as usize, c[1] as usize, c[2] as usize))
    }

    fn centre(&self, c: usize) -> Vec3 {
        let [i, j, k] = self.coords(c);
        self.map.cell_center(i as usize, j as usize, k as usize)
    }

    /// The flat index offset of a cell offset.
    fn flat(&self, o: [i64; 3]) -> i64 {
        let [nx, ny, _] = self.map.size;
        (o[2] * ny as i64 + o[1]) * nx as i64 + o[0]
    }

    /// The cell move `m` reaches from cell `from` (flat index `c`), if it is allowed. The cells a
    /// move touches lie in the box between its ends, so they are inside the map when its end is.
    fn allowed(&self, from: [i64; 3], c: usize, m: &Move, flat: &(i64, Vec<i64>)) -> Option<usize> {
        let s = self.map.size;
        if !(0..3).all(|a| {
            let x = from[a] + m.offset[a];
            x >= 0 && (x as usize) < s[a]
        }) {
            return None;
        }
        let to = (c as i64 + flat.0) as usize;
        if !self.passable[to] {
            return None;
        }
        flat.1.iter().all(|&t| self.passable[(c as i64 + t) as usize]).then_some(to)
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
        let lengths: Vec<f64> = self.moves.iter().map(|m| m.length * res).collect();
        let flats: Vec<(i64, Vec<i64>)> =
            self.moves.iter().map(|m| (self.flat(m.offset), m.touches.iter().map(|&t| self.flat(t)).collect())).collect();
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
                for (m, mv) in self.moves.iter().enumerate() {
                    let Some(to) = self.allowed(from, c, mv, &flats[m]) else { continue };
                    let nd = d + lengths[m];
                    if settled[to] || nd >= self.distance[to] || nd > budget {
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
        let [i, j, k] = self.map.cell_of(p)?;
        let c = self.map.index(i, j, k);
        if c == self.start_cell {
            return Some((p - start).norm());
        }
        let d = self.distance[c];
        d.is_finite().then(|| d + (p - self.centre(c)).norm())
    }

    /// The moves back from `p`'s cell to the start, then shortened (greedy line of sight).
    fn path(&self, start: &Vec3, p: &Vec3) -> Vec<Vec3> {
        let [i, j, k] = self.map.cell_of(p).expect("a reached point lies in the map");
        let mut c = self.map.index(i, j, k);
        let mut chain = vec![*p];
        while c != self.start_cell {
            chain.push(self.centre(c));
            let m = &self.moves[self.parent[c] as usize];
            let [x, y, z] = self.coords(c);
            c = self.index_of([x - m.offset[0], y - m.offset[1], z - m.offset[2]]).expect("a parent lies in the map");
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

    /// Whether every cell the closed segment from `a` to `b` touches is passable (a traversal that,
    /// where the segment crosses a cell's edge or corner exactly, checks every cell there).
    fn segment_is_clear(&self, a: &Vec3, b: &Vec3) -> bool {
        let map = &self.map;
        let dims = map.dims;
        let res = map.resolution;
        let ok = |c: [i64; 3]| self.index_of(c).is_some_and(|i| self.passable[i]);
        let mut cell = [0i64; 3];
        let mut end = [0i64; 3];
        let mut step = [0i64; 3];
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for a_ in 0..dims {
            let pa = (a[a_] - map.origin[a_]) / res;
            let pb = (b[a_] - map.origin[a_]) / res;
            cell[a_] = pa.floor() as i64;
            end[a_] = pb.floor() as i64;
            let d = pb - pa;
            if d > 0.0 {
                step[a_] = 1;
                t_max[a_] = ((cell[a_] + 1) as f64 - pa) / d;
                t_delta[a_] = 1.0 / d;
            } else if d < 0.0 {
                step[a_] = -1;
                t_max[a_] = (pa - cell[a_] as f64) / -d;
                t_delta[a_] = -1.0 / d;
            }
        }
        if !ok(cell) || !ok(end) {
            return false;
        }
        let limit = (0..dims).map(|x| (end[x] - cell[x]).abs()).sum::<i64>() + 3;
        for _ in 0..limit {
            let t = t_max.iter().take(dims).copied().fold(f64::INFINITY, f64::min);
            if t > 1.0 + 1e-12 || cell == end {
                return true;
            }
            let tied: Vec<usize> = (0..dims).filter(|&x| t_max[x] <= t + 1e-9).collect();
            // Every cell reached by stepping a non-empty subset of the tied axes.
            for mask in 1u32..(1 << tied.len()) {
                let mut c = cell;
                for (bit, &x) in tied.iter().enumerate() {
                    if mask & (1 << bit) != 0 {
                        c[x] += step[x];
                    }
                }
                if !ok(c) {
                    return false;
                }
            }
            for &x in &tied {
                cell[x] += step[x];
                t_max[x] += t_delta[x];
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Cell;

    #[test]
    fn the_moves_touch_the_cells_between() {
        let m2 = moves(2);
        assert_eq!(m2.len(), 16);
        let diag = m2.iter().find(|m| m.offset == [1, 1, 0]).unwrap();
        assert_eq!(diag.touches.len(), 2);
        let knight = m2.iter().find(|m| m.offset == [1, 2, 0]).unwrap();
        let mut t = knight.touches.clone();
        t.sort();
        assert_eq!(t, vec![[0, 1, 0], [1, 1, 0]]);
        let m3 = moves(3);
        assert_eq!(m3.len(), 26);
        assert_eq!(m3.iter().find(|m| m.offset == [1, 1, 1]).unwrap().touches.len(), 6);
    }

    fn open_map(n: usize) -> Arc<OccupancyMap> {
        Arc::new(OccupancyMap::new(2, [n, n, 1], Vec3::zeros(), 0.1, vec![Cell::Free; n * n]).unwrap())
    }

    #[test]
    fn open_space_distances_are_close_to_straight() {
        let map = open_map(100);
        let start = Vec3::new(5.05, 5.05, 0.0);
        let g = GridField::compute(&map, &start, 0.0, f64::INFINITY).unwrap();
        for p in [Vec3::new(9.05, 5.05, 0.0), Vec3::new(8.05, 8.05, 0.0), Vec3::new(9.05, 6.55, 0.0), Vec3::new(1.05, 2.0, 0.0)] {
            let d = g.distance_to(&start, &p).unwrap();
            let e = (p - start).norm();
            assert!(d >= e - 1e-9 && d <= 1.03 * e + 0.1, "{d} vs {e}");
            let path = g.path(&start, &p);
            assert_eq!(path.len(), 2, "a straight line in open space: {path:?}");
        }
    }

    #[test]
    fn clearance_keeps_cells_near_walls_out() {
        let mut cells = vec![Cell::Free; 20 * 20];
        cells[10 * 20 + 10] = Cell::Occupied;
        let map = OccupancyMap::new(2, [20, 20, 1], Vec3::zeros(), 0.1, cells).unwrap();
        let p = passable_cells(&map, 0.12);
        for j in 0..20 {
            for i in 0..20 {
                let centre = map.cell_center(i, j, 0);
                assert_eq!(p[map.index(i, j, 0)], map.is_free_within(&centre, 0.12), "cell {i},{j}");
            }
        }
    }
}
