//! The `.bt` reader against a reference decoder kept here: a plain recursive walk of the node
//! stream into a list of leaves, then a dense box of cells. Both must agree on whether a stream is
//! a map and, where it is, on its size, origin and every cell: on the 3D maps benchmark's world,
//! on every kept fuzz input and on random streams. The reader's blocks are the same
//! whatever the thread count.

mod common;

use std::hash::{Hash, Hasher};
use std::path::Path;

use permap::scene::map_files::octomap::{Format, octomap_from_bytes};
use permap::scene::{Cell, OccupancyMap};
use permap::testkit::octree_worlds::{BENCHMARK_RESOLUTION, benchmark_block};

/// A map as the reference decodes it: its size, its first key and its cells (x fastest).
#[derive(Debug, PartialEq)]
struct Dense {
    size: [usize; 3],
    first_key: [u32; 3],
    cells: Vec<Cell>,
}

/// The largest box the reference fills (a stream whose box is larger is left out of the check).
const MAX_REFERENCE_CELLS: u64 = 1 << 26;

/// The reference's outcome: not a map, a map too large for it to fill, or the map.
#[derive(Debug, PartialEq)]
enum Reference {
    Refused,
    TooLarge,
    Map(Dense),
}

/// Decodes a `.bt` file's bytes as the format defines them, one leaf at a time.
fn reference_decode(bytes: &[u8]) -> Reference {
    let Some(data) = bytes.windows(5).position(|w| w == b"data\n").map(|i| i + 5) else { return Reference::Refused };
    let header = String::from_utf8_lossy(&bytes[..data]);
    let Some(size) = header.lines().find_map(|l| l.strip_prefix("size ")).and_then(|v| v.trim().parse::<u64>().ok()) else {
        return Reference::Refused;
    };
    let mut leaves = Vec::new();
    let (mut at, mut nodes) = (data, 0u64);
    if !(size == 0 && at == bytes.len()) {
        nodes = 1;
        if walk(bytes, &mut at, &mut nodes, [0; 3], 0, &mut leaves).is_none() {
            return Reference::Refused;
        }
    }
    if nodes != size || at != bytes.len() {
        return Reference::Refused;
    }
    let known: Vec<_> = leaves.iter().filter(|l| l.2 != Cell::Unknown).collect();
    if known.is_empty() {
        return Reference::Refused;
    }
    let lo: [u32; 3] = std::array::from_fn(|a| known.iter().map(|l| l.0[a]).min().unwrap());
    let hi: [u32; 3] = std::array::from_fn(|a| known.iter().map(|l| l.0[a] + l.1).max().unwrap());
    let n: [usize; 3] = std::array::from_fn(|a| (hi[a] - lo[a]) as usize);
    if n.iter().map(|&s| s as u64).product::<u64>() > MAX_REFERENCE_CELLS {
        return Reference::TooLarge;
    }
    let mut cells = vec![Cell::Unknown; n.iter().product()];
    for &(key, span, state) in &known {
        for k in key[2]..key[2] + span {
            for j in key[1]..key[1] + span {
                for i in key[0]..key[0] + span {
                    let [i, j, k] = [(i - lo[0]) as usize, (j - lo[1]) as usize, (k - lo[2]) as usize];
                    cells[(k * n[1] + j) * n[0] + i] = *state;
                }
            }
        }
    }
    Reference::Map(Dense { size: n, first_key: lo, cells })
}

/// The inner node at `key` and `depth` whose two bytes come next: its leaves (key, span, state)
/// into `leaves`, in pre-order; `None` when the stream ends early or nests deeper than 16.
fn walk(
    bytes: &[u8],
    at: &mut usize,
    nodes: &mut u64,
    key: [u32; 3],
    depth: u32,
    leaves: &mut Vec<([u32; 3], u32, Cell)>,
) -> Option<()> {
    let codes = u16::from_le_bytes(bytes.get(*at..*at + 2)?.try_into().unwrap());
    *at += 2;
    let half = 1u32 << (16 - depth - 1);
    for i in 0..8 {
        let child: [u32; 3] = std::array::from_fn(|a| key[a] + ((i >> a) & 1) as u32 * half);
        let code = (codes >> (2 * i)) & 3;
        if code != 0 {
            *nodes += 1;
        }
        match code {
            0 => leaves.push((child, half, Cell::Unknown)),
            1 => leaves.push((child, half, Cell::Free)),
            2 => leaves.push((child, half, Cell::Occupied)),
            _ if depth + 1 >= 16 => return None,
            _ => {}
        }
    }
    for i in 0..8 {
        let child: [u32; 3] = std::array::from_fn(|a| key[a] + ((i >> a) & 1) as u32 * half);
        if (codes >> (2 * i)) & 3 == 3 {
            walk(bytes, at, nodes, child, depth + 1, leaves)?;
        }
    }
    Some(())
}

/// The reader's map as the reference would hold it.
fn dense_of(map: &OccupancyMap, resolution: f64) -> Dense {
    let first_key = [map.origin.x, map.origin.y, map.origin.z].map(|o| ((o / resolution).round() as i64 + 32768) as u32);
    Dense { size: map.size, first_key, cells: map.cells.to_dense() }
}

/// Reads `bytes` with the reader and the reference; panics, naming `what`, where they disagree.
fn check_agrees(bytes: &[u8], what: &str) {
    let read = octomap_from_bytes(bytes, Path::new("ref.bt"), None);
    match (reference_decode(bytes), read) {
        (Reference::Map(want), Ok(map)) => {
            let got = dense_of(&map, map.resolution);
            assert_eq!(got.size, want.size, "{what}: size");
            assert_eq!(got.first_key, want.first_key, "{what}: first key");
            assert!(got.cells == want.cells, "{what}: the cells differ");
        }
        (Reference::Refused, Err(_)) | (Reference::TooLarge, _) => {}
        (want, got) => panic!("{what}: the reference gives {want:?}, the reader {:?}", got.map(|m| m.size)),
    }
}

#[test]
fn the_benchmark_world_reads_as_the_reference_decodes_it() {
    let bytes = benchmark_block(2027).encode(Format::Binary, BENCHMARK_RESOLUTION).unwrap();
    check_agrees(&bytes, "the benchmark world");
}

/// A `.bt` file as the `octomap_bt` fuzz target makes it from its input.
fn fuzz_bt(data: &[u8]) -> Option<Vec<u8>> {
    let (size, stream) = data.split_first_chunk::<2>()?;
    let size = u16::from_le_bytes(*size);
    let mut bytes = format!("# Octomap OcTree binary file\nid OcTree\nsize {size}\nres 0.1\ndata\n").into_bytes();
    bytes.extend_from_slice(stream);
    Some(bytes)
}

#[test]
fn every_kept_fuzz_input_reads_as_the_reference_decodes_it() {
    let files = common::fuzz_inputs("octomap_bt");
    assert!(!files.is_empty(), "fuzz/corpus/octomap_bt holds the fuzzer's corpus");
    let mut maps = 0;
    for f in &files {
        let Some(bytes) = fuzz_bt(&std::fs::read(f).unwrap()) else { continue };
        check_agrees(&bytes, &f.display().to_string());
        maps += matches!(reference_decode(&bytes), Reference::Map(_)) as usize;
    }
    assert!(maps > 0, "some kept inputs are maps");
}

/// A random tree as a `.bt` stream: a chain of inner nodes from the root to depth 10, then a
/// random subtree to depth 16 (inner children likelier near the blocks, the other codes random).
fn random_tree(seed: u64) -> Vec<u8> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut stream = Vec::new();
    let mut nodes = 1u64;
    fn node(rng: &mut rand_chacha::ChaCha8Rng, depth: u32, stream: &mut Vec<u8>, nodes: &mut u64) {
        let mut codes = 0u16;
        for i in 0..8 {
            let code = if depth < 10 {
                if i == depth as usize % 8 { 3 } else { 0 }
            } else if depth < 15 && rng.random_bool(if depth < 12 { 0.35 } else { 0.5 }) {
                3
            } else {
                rng.random_range(0..3)
            };
            codes |= code << (2 * i);
            *nodes += (code != 0) as u64;
        }
        stream.extend_from_slice(&codes.to_le_bytes());
        for i in 0..8 {
            if (codes >> (2 * i)) & 3 == 3 {
                node(rng, depth + 1, stream, nodes);
            }
        }
    }
    node(&mut rng, 0, &mut stream, &mut nodes);
    let mut bytes = format!("# Octomap OcTree binary file\nid OcTree\nsize {nodes}\nres 0.05\ndata\n").into_bytes();
    bytes.extend(stream);
    bytes
}

#[test]
fn random_trees_and_their_damaged_copies_read_as_the_reference_decodes_them() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut checked = 0;
    for seed in 0..100 {
        let bytes = random_tree(seed);
        if matches!(reference_decode(&bytes), Reference::TooLarge) {
            continue;
        }
        checked += 1;
        check_agrees(&bytes, &format!("random tree {seed}"));
        // A byte of the stream changed, the stream cut short or lengthened.
        let data = bytes.windows(5).position(|w| w == b"data\n").unwrap() + 5;
        let mut changed = bytes.clone();
        let at = rng.random_range(data..bytes.len());
        changed[at] = rng.random();
        check_agrees(&changed, &format!("random tree {seed}, byte {at} changed"));
        check_agrees(&bytes[..rng.random_range(data..bytes.len())], &format!("random tree {seed}, cut"));
        let mut long = bytes.clone();
        long.extend_from_slice(&[0, 0]);
        check_agrees(&long, &format!("random tree {seed}, lengthened"));
    }
    assert_eq!(checked, 100, "every random tree is small enough to check");
}

fn blocks_hash(map: &OccupancyMap) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    map.cells.hash(&mut h);
    h.finish()
}

#[test]
fn the_map_is_the_same_whatever_the_thread_count() {
    let bytes = benchmark_block(2027).encode(Format::Binary, BENCHMARK_RESOLUTION).unwrap();
    let read = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| octomap_from_bytes(&bytes, Path::new("block.bt"), None).unwrap())
    };
    let one = read(1);
    for threads in [2, 3, 5] {
        let many = read(threads);
        // The same blocks, table and pool, not only the same cells.
        assert_eq!(blocks_hash(&many), blocks_hash(&one), "{threads} threads");
        assert!(many.cells == one.cells && many.size == one.size && many.origin == one.origin, "{threads} threads");
    }
}
