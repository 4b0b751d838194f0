//! The clearance field of a grid of cells: the Chebyshev distance of every cell to the nearest
//! blocking one, which the traversals use to jump over free cells (`packing` packs it densely,
//! `block_packing` in blocks).

/// The Chebyshev distance of every cell to the nearest blocking cell (two chamfer passes over the
/// 8- or 26-neighbourhood, exact for that metric), capped at 255; the outside counts as blocking
/// when `outside_blocks`.
pub(super) fn clearance_field(size: [usize; 3], blocks: impl Fn(usize) -> bool, outside_blocks: bool) -> Vec<u8> {
    let [nx, ny, nz] = size;
    let n = nx * ny * nz;
    let mut d = vec![255u8; n];
    let idx = |i: usize, j: usize, k: usize| (k * ny + j) * nx + i;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let c = idx(i, j, k);
                if blocks(c) {
                    d[c] = 0;
                } else if outside_blocks {
                    let mut edge = (i + 1).min(nx - i).min(j + 1).min(ny - j);
                    if nz > 1 {
                        edge = edge.min(k + 1).min(nz - k);
                    }
                    d[c] = edge.min(255) as u8;
                }
            }
        }
    }
    let offsets: Vec<[i64; 3]> = (-1..=1i64)
        .flat_map(|dk| (-1..=1i64).flat_map(move |dj| (-1..=1i64).map(move |di| [di, dj, dk])))
        .filter(|o| *o != [0, 0, 0] && (nz > 1 || o[2] == 0))
        .collect();
    // Forward: neighbours earlier in memory order; backward: later ones.
    let earlier = |o: &[i64; 3]| (o[2], o[1], o[0]) < (0, 0, 0);
    for pass in 0..2 {
        let forward = pass == 0;
        let order: Box<dyn Iterator<Item = usize>> = if forward { Box::new(0..n) } else { Box::new((0..n).rev()) };
        for c in order {
            if d[c] == 0 {
                continue;
            }
            let (i, j, k) = ((c % nx) as i64, ((c / nx) % ny) as i64, (c / (nx * ny)) as i64);
            let mut best = d[c];
            for o in offsets.iter().filter(|o| earlier(o) == forward) {
                let (a, b, e) = (i + o[0], j + o[1], k + o[2]);
                if a < 0 || b < 0 || e < 0 || a >= nx as i64 || b >= ny as i64 || e >= nz as i64 {
                    continue;
                }
                best = best.min(d[idx(a as usize, b as usize, e as usize)].saturating_add(1));
            }
            d[c] = best;
        }
    }
    d
}
