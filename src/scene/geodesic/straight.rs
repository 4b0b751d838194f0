//! Straight moves over a map: whether the straight segment from a start to a place touches only
//! cells a robot may pass with a clearance (the geodesic field's passable cells, the start's own
//! cell needing only to be free). Such a place is reachable, and its path length is exactly the
//! straight distance (no path is shorter), without a field. The horizon planner draws the
//! candidates of the nodes below its root this way (MODEL.md "The horizon planner").

use std::sync::{Arc, Mutex, Weak};

use super::grid_cells::{Window, passable_cells, room_cells, stencil_radius};
use super::segment::{self, Lattice};
use super::{ReachError, ReachInput, reach_error};
use crate::scene::{Cell, OccupancyMap, Vec3};

/// Maps of at most this many cells get one set of straight moves over all of them, kept for the
/// next request (a planner asks at every node of its tree); larger ones a window per start.
const WHOLE_MAP_CELLS: usize = 1 << 22;

/// The passable cells of a map (or of a window of it) with a clearance, and how far each is from
/// one that is not.
#[derive(Debug)]
pub struct StraightMoves {
    lattice: Lattice,
    window: Window,
    /// Per cell of the window (x fastest): free, and passable (free with the clearance's cells).
    free: Vec<bool>,
    passable: Vec<bool>,
    /// [`room_cells`] of `passable`: how far a segment may skip ahead without looking.
    room: Vec<u8>,
}

impl StraightMoves {
    /// The straight moves of `map` with `clearance` for segments of at most `budget` metres from
    /// `start`: over the whole map when it has at most [`WHOLE_MAP_CELLS`] cells (the same `Arc`
    /// for the same map and clearance while the map lives), otherwise over the cells within the
    /// budget of `start` (and of the clearance's stencil). Errors for a clearance or budget that is
    /// not a finite distance `>= 0`.
    pub fn around(map: &Arc<OccupancyMap>, clearance: f64, start: &Vec3, budget: f64) -> Result<Arc<StraightMoves>, ReachError> {
        if !(clearance.is_finite() && clearance >= 0.0) {
            return Err(reach_error(
                ReachInput::Clearance,
                format!("the clearance {clearance} is not a finite distance >= 0 (metres)"),
            ));
        }
        if !(budget.is_finite() && budget >= 0.0) {
            return Err(reach_error(ReachInput::Budget, format!("the budget {budget} is not a finite distance >= 0 (metres)")));
        }
        let cells = map.size.iter().product::<usize>();
        if cells <= WHOLE_MAP_CELLS {
            return Ok(whole_map(map, clearance));
        }
        let Some(c) = map.cell_of(start) else {
            // No cell of the map holds the start: nothing is reachable from it.
            return Ok(Arc::new(StraightMoves::of(map, clearance, Window { lo: [0; 3], size: [0, 0, 0] })));
        };
        let half = ((budget / map.resolution).ceil() as usize).saturating_add(stencil_radius(clearance, map.resolution) + 2);
        Ok(Arc::new(StraightMoves::of(map, clearance, Window::around(map, c, half))))
    }

    /// The bytes the straight moves of `map` take at their peak, for a memory estimate: eight a
    /// cell (the three kept, free, passable and room, and while the table is built a copy of the
    /// free cells and a four-byte prefix count) of the whole map, counted up to [`WHOLE_MAP_CELLS`] cells (a larger map's
    /// tables cover the budget's window around each pose instead: with a 2 m budget at 5 cm about
    /// 0.7 million cells in 3D, a few tables at a time within that count).
    pub fn most_bytes(map: &OccupancyMap) -> u128 {
        8 * map.size.iter().product::<usize>().min(WHOLE_MAP_CELLS) as u128
    }

    fn of(map: &OccupancyMap, clearance: f64, window: Window) -> StraightMoves {
        let [nx, ny, nz] = window.size;
        let mut free = vec![false; nx * ny * nz];
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    free[(k * ny + j) * nx + i] = map.cell(window.lo[0] + i, window.lo[1] + j, window.lo[2] + k) == Cell::Free;
                }
            }
        }
        let passable = if clearance > 0.0 && !free.is_empty() { passable_cells(map, clearance, &window) } else { free.clone() };
        let room = room_cells(&passable, window.size);
        StraightMoves { lattice: Lattice::of(map), window, free, passable, room }
    }

    /// Whether the closed segment from `start` to `p` touches only passable cells, the start's
    /// own cell needing only to be free (so that a robot close to a wall can leave it), as the
    /// geodesic field's paths test it, by a traversal of the cells the segment touches that jumps
    /// across the room around each cell (where a segment is clear it takes a few steps). Cells
    /// outside the map (or the window) are never passable.
    pub fn segment_is_clear(&self, start: &Vec3, p: &Vec3) -> bool {
        let lo = self.window.lo.map(|x| x as i64);
        let size = self.window.size.map(|x| x as i64);
        let index = |c: [i64; 3]| {
            let w: [i64; 3] = std::array::from_fn(|a| c[a] - lo[a]);
            (0..3).all(|a| w[a] >= 0 && w[a] < size[a]).then(|| ((w[2] * size[1] + w[1]) * size[0] + w[0]) as usize)
        };
        let l = &self.lattice;
        let start_cell: [i64; 3] =
            std::array::from_fn(|a| if a < l.dims { segment::floor((start[a] - l.origin[a]) / l.resolution) } else { 0 });
        segment::traversal_is_clear(
            l,
            start,
            p,
            |c| index(c).is_some_and(|i| self.passable[i] || (c == start_cell && self.free[i])),
            |c| index(c).map_or(0, |i| u32::from(self.room[i])),
        )
    }
}

/// [`StraightMoves`] over the whole of `map`, from a small cache of recent maps (a `Weak` to the
/// map, so that an entry is found for the same `Arc` only while it lives and cannot have changed
/// in place: `Arc::get_mut` refuses while another reference exists).
fn whole_map(map: &Arc<OccupancyMap>, clearance: f64) -> Arc<StraightMoves> {
    type Entry = (Weak<OccupancyMap>, u64, Arc<StraightMoves>);
    static RECENT: Mutex<Vec<Entry>> = Mutex::new(Vec::new());
    const KEEP: usize = 4;
    let key = clearance.to_bits();
    let same = |e: &Entry| e.1 == key && e.0.strong_count() > 0 && Weak::ptr_eq(&e.0, &Arc::downgrade(map));
    if let Some(e) = RECENT.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|e| same(e)) {
        return e.2.clone();
    }
    let moves = Arc::new(StraightMoves::of(map, clearance, Window { lo: [0; 3], size: map.size }));
    let mut recent = RECENT.lock().unwrap_or_else(|e| e.into_inner());
    // Nodes drawn side by side may have built the same table meanwhile: keep the first one.
    if let Some(e) = recent.iter().find(|e| same(e)) {
        return e.2.clone();
    }
    recent.retain(|e| e.0.strong_count() > 0);
    if recent.len() >= KEEP {
        recent.remove(0);
    }
    recent.push((Arc::downgrade(map), key, moves.clone()));
    moves
}
