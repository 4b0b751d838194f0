//! How a map keeps its cells: densely (a byte per cell of the box) or in blocks of `8³` cells
//! allocated only where the map holds more than one state (the layout voxblox and nvblox use), so
//! that a 3D map's memory grows with what it knows rather than with its bounding box.

use std::hash::{Hash, Hasher};
use std::ops::Index;

/// What one cell of a map holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, bytemuck::NoUninit)]
#[repr(u8)]
pub enum Cell {
    Free = 0,
    Occupied = 1,
    Unknown = 2,
}

/// Cells along each axis of a block.
pub const BLOCK: usize = 8;
/// Cells in a block.
pub const BLOCK_CELLS: usize = BLOCK * BLOCK * BLOCK;

/// A block table entry with this bit set is a uniform block, its state in the low bits; any other
/// entry is the index of the block's cells in the pool.
const UNIFORM: u32 = 1 << 31;

/// The cells of a map, x fastest (`(k·ny + j)·nx + i`).
#[derive(Clone, Debug)]
pub enum CellStore {
    /// A byte per cell of the box.
    Dense(Vec<Cell>),
    /// Blocks of `8³` cells, uniform ones kept as one entry.
    Blocks(BlockCells),
}

/// Cells in blocks: `table` holds one entry per block (x fastest over the block grid), either a
/// uniform state or the index of `BLOCK_CELLS` cells in `pool` (x fastest within the block).
///
/// The block grid starts `offset` cells before the map's first cell along each axis (so that a
/// file's own alignment, an octree's, makes its large leaves whole blocks); the cells of that
/// margin are unknown, as space outside a map is.
#[derive(Clone, Debug)]
pub struct BlockCells {
    size: [usize; 3],
    offset: [usize; 3],
    blocks: [usize; 3],
    table: Vec<u32>,
    pool: Vec<Cell>,
}

/// A block's contents, as [`BlockCells::block`] gives them.
pub enum BlockView<'a> {
    Uniform(Cell),
    Cells(&'a [Cell]),
}

const STATES: [Cell; 3] = [Cell::Free, Cell::Occupied, Cell::Unknown];

impl BlockCells {
    /// A box of `size` cells, every one `fill`, its block grid starting `offset` (each below
    /// [`BLOCK`]) cells before it.
    pub fn uniform(size: [usize; 3], offset: [usize; 3], fill: Cell) -> BlockCells {
        let offset = offset.map(|o| o % BLOCK);
        let blocks: [usize; 3] = std::array::from_fn(|a| (size[a] + offset[a]).div_ceil(BLOCK));
        let n = blocks.iter().product();
        let mut cells = BlockCells { size, offset, blocks, table: vec![UNIFORM | fill as u32; n], pool: Vec::new() };
        if fill != Cell::Unknown && offset != [0; 3] {
            // The margin before the map is unknown.
            let whole: [usize; 3] = std::array::from_fn(|a| size[a] + offset[a]);
            for a in 0..3 {
                let mut hi = whole;
                hi[a] = offset[a];
                cells.fill_padded([0; 3], hi, Cell::Unknown);
            }
        }
        cells
    }

    /// The number of blocks a box of `size` cells takes with this `offset`.
    pub fn blocks_for(size: [usize; 3], offset: [usize; 3]) -> u128 {
        (0..3).map(|a| (size[a] + offset[a] % BLOCK).div_ceil(BLOCK) as u128).product()
    }

    /// Whether this store's box is `size`.
    pub fn covers(&self, size: [usize; 3]) -> bool {
        self.size == size
    }

    /// The cells between the block grid's start and the map's first cell, along x, y, z.
    pub fn offset(&self) -> [usize; 3] {
        self.offset
    }

    /// The number of blocks along x, y, z.
    pub fn block_grid(&self) -> [usize; 3] {
        self.blocks
    }

    /// The number of blocks whose cells are stored one by one.
    pub fn allocated_blocks(&self) -> usize {
        self.pool.len() / BLOCK_CELLS
    }

    /// The bytes the cells take.
    pub fn bytes(&self) -> usize {
        self.table.len() * 4 + self.pool.len()
    }

    /// Block `b` (its flat index in the block grid), in-block index `(k·8 + j)·8 + i`.
    pub fn block(&self, b: usize) -> BlockView<'_> {
        let e = self.table[b];
        if e & UNIFORM != 0 {
            BlockView::Uniform(STATES[(e & 3) as usize])
        } else {
            let at = e as usize * BLOCK_CELLS;
            BlockView::Cells(&self.pool[at..at + BLOCK_CELLS])
        }
    }

    /// The cell `(i, j, k)` of the map.
    pub fn get(&self, i: usize, j: usize, k: usize) -> &Cell {
        let [i, j, k] = [i + self.offset[0], j + self.offset[1], k + self.offset[2]];
        let b = ((k / BLOCK) * self.blocks[1] + j / BLOCK) * self.blocks[0] + i / BLOCK;
        let e = self.table[b];
        if e & UNIFORM != 0 {
            &STATES[(e & 3) as usize]
        } else {
            &self.pool[e as usize * BLOCK_CELLS + ((k % BLOCK) * BLOCK + j % BLOCK) * BLOCK + i % BLOCK]
        }
    }

    /// Sets the map's cells of the box `lo..hi` (`hi` exclusive, inside the map) to `state`: the
    /// blocks it covers whole become uniform, the others are allocated as needed.
    pub fn fill_box(&mut self, lo: [usize; 3], hi: [usize; 3], state: Cell) {
        let lo: [usize; 3] = std::array::from_fn(|a| lo[a] + self.offset[a]);
        let hi: [usize; 3] = std::array::from_fn(|a| hi[a].min(self.size[a]) + self.offset[a]);
        self.fill_padded(lo, hi, state);
    }

    /// [`BlockCells::fill_box`] in the block grid's coordinates.
    fn fill_padded(&mut self, lo: [usize; 3], hi: [usize; 3], state: Cell) {
        if (0..3).any(|a| lo[a] >= hi[a]) {
            return;
        }
        let end: [usize; 3] = std::array::from_fn(|a| self.size[a] + self.offset[a]);
        let b_lo = lo.map(|x| x / BLOCK);
        let b_hi: [usize; 3] = std::array::from_fn(|a| hi[a].div_ceil(BLOCK));
        for bk in b_lo[2]..b_hi[2] {
            for bj in b_lo[1]..b_hi[1] {
                for bi in b_lo[0]..b_hi[0] {
                    let bc = [bi, bj, bk];
                    let c_lo: [usize; 3] = std::array::from_fn(|a| (bc[a] * BLOCK).max(lo[a]));
                    let c_hi: [usize; 3] = std::array::from_fn(|a| ((bc[a] + 1) * BLOCK).min(hi[a]));
                    let b = (bk * self.blocks[1] + bj) * self.blocks[0] + bi;
                    // A block whose every stored cell is covered becomes uniform.
                    let whole = (0..3).all(|a| c_lo[a] == bc[a] * BLOCK && c_hi[a] == ((bc[a] + 1) * BLOCK).min(end[a]));
                    if whole {
                        self.table[b] = UNIFORM | state as u32;
                        continue;
                    }
                    let e = self.table[b];
                    if e == UNIFORM | state as u32 {
                        continue;
                    }
                    let at = if e & UNIFORM != 0 {
                        let at = self.pool.len();
                        self.pool.resize(at + BLOCK_CELLS, STATES[(e & 3) as usize]);
                        self.table[b] = (at / BLOCK_CELLS) as u32;
                        at
                    } else {
                        e as usize * BLOCK_CELLS
                    };
                    for k in c_lo[2]..c_hi[2] {
                        for j in c_lo[1]..c_hi[1] {
                            let row = at + ((k % BLOCK) * BLOCK + j % BLOCK) * BLOCK;
                            self.pool[row + c_lo[0] % BLOCK..row + (c_hi[0] - 1) % BLOCK + 1].fill(state);
                        }
                    }
                }
            }
        }
    }

    /// Sets the blocks `b_lo..b_hi` (block grid coordinates, `b_hi` exclusive and clipped to the
    /// grid) to the uniform `state`.
    pub fn fill_blocks(&mut self, b_lo: [usize; 3], b_hi: [usize; 3], state: Cell) {
        let b_hi: [usize; 3] = std::array::from_fn(|a| b_hi[a].min(self.blocks[a]));
        for bk in b_lo[2]..b_hi[2] {
            for bj in b_lo[1]..b_hi[1] {
                let row = (bk * self.blocks[1] + bj) * self.blocks[0];
                if b_lo[0] < b_hi[0] {
                    self.table[row + b_lo[0]..row + b_hi[0]].fill(UNIFORM | state as u32);
                }
            }
        }
    }

    /// Sets block `bc` (block grid coordinates) to `cells` (in-block index `(k·8 + j)·8 + i`): one
    /// entry when its stored cells hold one state, else a new block of the pool.
    pub fn set_block(&mut self, bc: [usize; 3], cells: &[Cell; BLOCK_CELLS]) {
        let b = (bc[2] * self.blocks[1] + bc[1]) * self.blocks[0] + bc[0];
        let inner = (0..3).all(|a| (bc[a] + 1) * BLOCK <= self.size[a] + self.offset[a]);
        let first = cells[0];
        let uniform = if inner { cells.iter().all(|&c| c == first) } else { self.stored_cells(b).all(|l| cells[l] == first) };
        if uniform {
            self.table[b] = UNIFORM | first as u32;
        } else {
            self.table[b] = (self.pool.len() / BLOCK_CELLS) as u32;
            self.pool.extend_from_slice(cells);
        }
    }

    /// A box of `size` cells, every block unknown, whose pool is `pool` (its blocks placed with
    /// [`BlockCells::set_pooled`]).
    pub fn with_pool(size: [usize; 3], offset: [usize; 3], pool: Vec<Cell>) -> BlockCells {
        BlockCells { pool, ..BlockCells::uniform(size, offset, Cell::Unknown) }
    }

    /// Block `bc` (block grid coordinates) holds the pool's block `index`.
    pub fn set_pooled(&mut self, bc: [usize; 3], index: usize) {
        let b = (bc[2] * self.blocks[1] + bc[1]) * self.blocks[0] + bc[0];
        self.table[b] = index as u32;
    }

    /// Turns the allocated blocks at the box's far edges whose stored cells (only part of their
    /// cells) hold one state into uniform ones, moving the pool's last blocks into the freed places.
    pub fn settle_edges(&mut self) {
        let end: [usize; 3] = std::array::from_fn(|a| self.size[a] + self.offset[a]);
        let cut: [bool; 3] = std::array::from_fn(|a| end[a] % BLOCK != 0);
        let mut freed = Vec::new();
        let [nx, ny, nz] = self.blocks;
        // The edge blocks in table order: whole rows in the last layer (z) or the last row (y)
        // where those are cut, else the last block of each row where x is.
        let edge_blocks = (0..nz).flat_map(move |bk| {
            (0..ny).flat_map(move |bj| {
                let whole = cut[2] && bk + 1 == nz || cut[1] && bj + 1 == ny;
                let first = if whole {
                    0
                } else if cut[0] {
                    nx - 1
                } else {
                    nx
                };
                (first..nx).map(move |bi| ([bi, bj, bk], (bk * ny + bj) * nx + bi))
            })
        });
        for (bc, b) in edge_blocks {
            let e = self.table[b];
            if e & UNIFORM != 0 {
                continue;
            }
            let cells = &self.pool[e as usize * BLOCK_CELLS..][..BLOCK_CELLS];
            // The stored cells (`stored_cells`): the margin before the map included, up to its end.
            let n: [usize; 3] = std::array::from_fn(|a| (end[a] - bc[a] * BLOCK).min(BLOCK));
            if let Some(state) = block_state(cells, n) {
                self.table[b] = UNIFORM | state as u32;
                freed.push(e as usize);
            }
        }
        if freed.is_empty() {
            return;
        }
        // The pool's blocks from the last: each freed place below the new end takes a kept block.
        let mut owner = vec![usize::MAX; self.pool.len() / BLOCK_CELLS];
        for (b, &e) in self.table.iter().enumerate() {
            if e & UNIFORM == 0 {
                owner[e as usize] = b;
            }
        }
        let kept = owner.len() - freed.len();
        let mut movers = (kept..owner.len()).filter(|&i| owner[i] != usize::MAX);
        for place in freed.into_iter().filter(|&i| i < kept) {
            let from = movers.next().expect("as many kept blocks past the end as freed places before it");
            self.pool.copy_within(from * BLOCK_CELLS..(from + 1) * BLOCK_CELLS, place * BLOCK_CELLS);
            self.table[owner[from]] = place as u32;
        }
        self.pool.truncate(kept * BLOCK_CELLS);
    }

    /// Turns allocated blocks whose stored cells all hold one state into uniform ones and drops
    /// their cells from the pool.
    pub fn compact(&mut self) {
        let mut pool = Vec::new();
        for b in 0..self.table.len() {
            let e = self.table[b];
            if e & UNIFORM != 0 {
                continue;
            }
            let cells = &self.pool[e as usize * BLOCK_CELLS..][..BLOCK_CELLS];
            let mut stored = self.stored_cells(b);
            let first = cells[stored.next().expect("a block holds at least one cell")];
            if stored.all(|l| cells[l] == first) {
                self.table[b] = UNIFORM | first as u32;
            } else {
                self.table[b] = (pool.len() / BLOCK_CELLS) as u32;
                pool.extend_from_slice(cells);
            }
        }
        self.pool = pool;
    }

    /// The in-block indices of block `b`'s cells that the grid holds (the margin before the map
    /// included; a block at the far edge may stick out of the map, and those cells are not).
    pub fn stored_cells(&self, b: usize) -> impl Iterator<Item = usize> + use<> {
        let bc = [b % self.blocks[0], (b / self.blocks[0]) % self.blocks[1], b / (self.blocks[0] * self.blocks[1])];
        let n: [usize; 3] = std::array::from_fn(|a| (self.size[a] + self.offset[a] - bc[a] * BLOCK).min(BLOCK));
        (0..n[2]).flat_map(move |k| (0..n[1]).flat_map(move |j| (0..n[0]).map(move |i| (k * BLOCK + j) * BLOCK + i)))
    }
}

impl CellStore {
    /// The number of cells of the box the map covers.
    pub fn len(&self) -> usize {
        match self {
            CellStore::Dense(v) => v.len(),
            CellStore::Blocks(b) => b.size.iter().product(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The bytes the cells take in memory.
    pub fn bytes(&self) -> usize {
        match self {
            CellStore::Dense(v) => v.len(),
            CellStore::Blocks(b) => b.bytes(),
        }
    }

    /// Every cell in memory order (x fastest).
    pub fn iter(&self) -> impl Iterator<Item = &Cell> + '_ {
        (0..self.len()).map(move |n| &self[n])
    }

    /// The cells as one vector, x fastest (a byte per cell of the box).
    pub fn to_dense(&self) -> Vec<Cell> {
        match self {
            CellStore::Dense(v) => v.clone(),
            CellStore::Blocks(_) => self.iter().copied().collect(),
        }
    }

    fn size(&self) -> Option<[usize; 3]> {
        match self {
            CellStore::Dense(_) => None,
            CellStore::Blocks(b) => Some(b.size),
        }
    }
}

impl Index<usize> for CellStore {
    type Output = Cell;
    fn index(&self, n: usize) -> &Cell {
        match self {
            CellStore::Dense(v) => &v[n],
            CellStore::Blocks(b) => {
                let [nx, ny, _] = b.size;
                b.get(n % nx, (n / nx) % ny, n / (nx * ny))
            }
        }
    }
}

/// Two stores are equal when they hold the same cells, however they keep them.
impl PartialEq for CellStore {
    fn eq(&self, other: &CellStore) -> bool {
        match (self, other) {
            (CellStore::Dense(a), CellStore::Dense(b)) => a == b,
            _ => {
                let shapes_agree = match (self.size(), other.size()) {
                    (Some(a), Some(b)) => a == b,
                    _ => true,
                };
                shapes_agree && self.len() == other.len() && self.iter().eq(other.iter())
            }
        }
    }
}

impl PartialEq<Vec<Cell>> for CellStore {
    fn eq(&self, other: &Vec<Cell>) -> bool {
        self.len() == other.len() && self.iter().eq(other.iter())
    }
}

/// Hashes what the store keeps (the same cells kept densely and in blocks hash differently); the
/// cells go to the hasher as one run of bytes, not one call per cell (a map's packing cache hashes
/// its map at every evaluation).
impl Hash for CellStore {
    fn hash<H: Hasher>(&self, h: &mut H) {
        match self {
            CellStore::Dense(v) => cell_bytes(v).hash(h),
            CellStore::Blocks(b) => (b.size, b.offset, &b.table, cell_bytes(&b.pool)).hash(h),
        }
    }
}

/// The one state of the first `n` cells along each axis of a block's `cells`, if they hold one
/// (row by row, 8 cells at once: a row's first `n[0]` bytes against the first cell's).
pub(crate) fn block_state(cells: &[Cell], n: [usize; 3]) -> Option<Cell> {
    let bytes = cell_bytes(cells);
    let first = bytes[0];
    let mask = if n[0] == BLOCK { u64::MAX } else { (1u64 << (8 * n[0])) - 1 };
    let want = u64::from_le_bytes([first; 8]) & mask;
    let row = |k: usize, j: usize| u64::from_le_bytes(bytes[(k * BLOCK + j) * BLOCK..][..BLOCK].try_into().expect("a row"));
    (0..n[2]).all(|k| (0..n[1]).all(|j| row(k, j) & mask == want)).then(|| STATES[first as usize])
}

/// The cells as their bytes (`Cell` is one byte).
fn cell_bytes(v: &[Cell]) -> &[u8] {
    bytemuck::cast_slice(v)
}
