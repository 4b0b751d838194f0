//! Octrees too large to hold densely, described by boxes of keys and encoded without a dense map:
//! the sparse-storage check's city (200 m × 200 m × 20 m at 0.1 m, a few buildings known) and the
//! 3D maps benchmark's block of buildings.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::scene::Cell;
use crate::scene::map_files::octomap::{Format, KEY_CENTRE};
use crate::scene::map_files::octomap_encode::{Region, encode_octree};

/// Boxes of cells (`lo..hi`, relative to key 32768 on every axis), each in one state; a later box
/// covers an earlier one; what no box covers is unknown.
#[derive(Clone, Debug, Default)]
pub struct BoxWorld {
    pub boxes: Vec<([i64; 3], [i64; 3], Cell)>,
}

impl BoxWorld {
    /// Adds a box.
    pub fn add(&mut self, lo: [i64; 3], hi: [i64; 3], state: Cell) {
        self.boxes.push((lo, hi, state));
    }

    /// A hollow building: occupied walls, floor and roof `wall` cells thick around free space,
    /// with one inner wall across x at its middle holding a door `door` cells wide and high.
    pub fn building(&mut self, lo: [i64; 3], hi: [i64; 3], wall: i64, door: i64) {
        self.add(lo, hi, Cell::Occupied);
        self.add([lo[0] + wall, lo[1] + wall, lo[2] + wall], [hi[0] - wall, hi[1] - wall, hi[2] - wall], Cell::Free);
        let mid = (lo[0] + hi[0]) / 2;
        self.add([mid, lo[1] + wall, lo[2] + wall], [mid + wall, hi[1] - wall, hi[2] - wall], Cell::Occupied);
        let y = (lo[1] + hi[1]) / 2;
        self.add([mid, y, lo[2] + wall], [mid + wall, y + door, lo[2] + wall + door], Cell::Free);
    }

    /// What the cube of `span` keys from `key` holds: the state of the last box that meets it if
    /// that box holds it whole, mixed if it meets the cube only in part, unknown if none does.
    pub fn classify(&self, key: [u32; 3], span: u32) -> Region {
        let lo: [i64; 3] = std::array::from_fn(|a| key[a] as i64 - KEY_CENTRE);
        let hi: [i64; 3] = std::array::from_fn(|a| lo[a] + span as i64);
        for (b_lo, b_hi, state) in self.boxes.iter().rev() {
            let meets = (0..3).all(|a| b_lo[a] < hi[a] && lo[a] < b_hi[a]);
            if !meets {
                continue;
            }
            let holds = (0..3).all(|a| b_lo[a] <= lo[a] && hi[a] <= b_hi[a]);
            return if holds { Region::Uniform(*state) } else { Region::Mixed };
        }
        Region::Uniform(Cell::Unknown)
    }

    /// The `.bt` (or `.ot`) bytes of the world at `resolution`.
    pub fn encode(&self, format: Format, resolution: f64) -> Result<Vec<u8>> {
        encode_octree(format, resolution, |k, s| self.classify(k, s))
    }
}

/// The city: 200 m × 200 m × 20 m at 0.1 m (2000 × 2000 × 200 cells), of which only five
/// buildings 20 m a side (two in opposite corners, so the map's box is the whole city) are known.
pub fn city() -> BoxWorld {
    let mut w = BoxWorld::default();
    for (x, y) in [(0, 0), (1800, 1800), (900, 300), (300, 1200), (1500, 600)] {
        w.building([x, y, 0], [x + 200, y + 200, 200], 2, 20);
    }
    w
}

/// The resolution the 3D maps benchmark encodes its world at (m).
pub const BENCHMARK_RESOLUTION: f64 = 0.1;

/// The 3D maps benchmark's world: a 60 m × 60 m × 6 m block at 0.1 m (600 × 600 × 60 cells) of 49
/// buildings 6 m a side (walls, floor and roof 0.2 m thick, a door 1 m wide in the inner wall) on
/// a grid with 2.4 m of known free street between them, ten boxes of furniture inside each
/// (`seed` places them); some 0.9 million known leaves (`permap bench` logs the count).
pub fn benchmark_block(seed: u64) -> BoxWorld {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut w = BoxWorld::default();
    w.add([0, 0, 0], [600, 600, 60], Cell::Free);
    for bx in 0..7 {
        for by in 0..7 {
            let (x, y) = (10 + bx * 84, 10 + by * 84);
            w.building([x, y, 0], [x + 60, y + 60, 60], 2, 10);
            for _ in 0..10 {
                let fx = x + rng.random_range(3..50);
                let fy = y + rng.random_range(3..50);
                let (sx, sy, h) = (rng.random_range(2..8), rng.random_range(2..8), rng.random_range(3..20));
                w.add([fx, fy, 2], [fx + sx, fy + sy, 2 + h], Cell::Occupied);
            }
        }
    }
    w
}
