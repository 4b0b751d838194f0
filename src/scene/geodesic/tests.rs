//! Unit tests of the geodesic field's private parts: the moves, the grid distances and paths, the
//! clearance mask.

use super::grid_cells::{Window, moves, passable_cells};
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
    let p = passable_cells(&map, 0.12, &Window { lo: [0, 0, 0], size: [20, 20, 1] });
    for j in 0..20 {
        for i in 0..20 {
            let centre = map.cell_center(i, j, 0);
            assert_eq!(p[map.index(i, j, 0)], map.is_free_within(&centre, 0.12), "cell {i},{j}");
        }
    }
}

#[test]
fn the_box_test_of_a_segment_agrees_with_the_traversal() {
    use rand::{Rng, SeedableRng};
    let n = 60;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let cells: Vec<Cell> = (0..n * n).map(|_| if rng.random::<f64>() < 0.02 { Cell::Occupied } else { Cell::Free }).collect();
    let map = Arc::new(OccupancyMap::new(2, [n, n, 1], Vec3::zeros(), 0.1, cells).unwrap());
    let start = (0..)
        .map(|_| Vec3::new(rng.random_range(2.0..4.0), rng.random_range(2.0..4.0), 0.0))
        .find(|p| map.is_free_at(p))
        .unwrap();
    let g = GridField::compute(&map, &start, 0.0, 1.5).unwrap();
    let (mut clear, mut blocked) = (0, 0);
    for _ in 0..4000 {
        let a = Vec3::new(rng.random_range(1.0..5.0), rng.random_range(1.0..5.0), 0.0);
        let b = a + Vec3::new(rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8), 0.0);
        // Some ends exactly on cell edges, where the closed boxes meet.
        let b = if rng.random::<f64>() < 0.2 { Vec3::new((b.x * 10.0).round() / 10.0, b.y, 0.0) } else { b };
        let by_box = g.segment_is_clear(&a, &b);
        assert_eq!(by_box, g.segment_traversal_is_clear(&a, &b), "{a:?} to {b:?}");
        if by_box { clear += 1 } else { blocked += 1 }
    }
    assert!(clear > 100 && blocked > 100, "both kinds of segment: {clear} clear, {blocked} blocked");
}

#[test]
fn the_room_of_a_cell_is_its_chebyshev_distance_to_the_nearest_impassable_one() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for size in [[23usize, 17, 1], [9, 8, 7]] {
        let n = size.iter().product::<usize>();
        let passable: Vec<bool> = (0..n).map(|_| rng.random::<f64>() > 0.04).collect();
        let room = super::grid_cells::room_cells(&passable, size);
        let s = size.map(|x| x as i64);
        let flat = |c: [i64; 3]| ((c[2] * s[1] + c[1]) * s[0] + c[0]) as usize;
        let dims = if size[2] > 1 { 3 } else { 2 };
        for c in 0..n {
            let c3 = [(c % size[0]) as i64, ((c / size[0]) % size[1]) as i64, (c / (size[0] * size[1])) as i64];
            // The brute force: the smallest Chebyshev ring holding an impassable cell or the outside.
            let expect = (0..=255i64)
                .find(|&r| {
                    let ring = |a: usize| if a < dims { -r..=r } else { 0..=0 };
                    ring(2).any(|dk| {
                        ring(1).any(|dj| {
                            ring(0).any(|di| {
                                let o = [c3[0] + di, c3[1] + dj, c3[2] + dk];
                                (0..3).any(|a| o[a] < 0 || o[a] >= s[a]) || !passable[flat(o)]
                            })
                        })
                    })
                })
                .unwrap();
            assert_eq!(room[c] as i64, expect, "cell {c3:?} of {size:?}");
        }
    }
}

#[test]
fn straight_moves_agree_with_the_field_and_with_the_plain_traversal() {
    use rand::{Rng, SeedableRng};
    let n = 80;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    // Scattered occupied cells and two walls with a door, so that segments are both clear and not.
    let mut cells: Vec<Cell> =
        (0..n * n).map(|_| if rng.random::<f64>() < 0.005 { Cell::Occupied } else { Cell::Free }).collect();
    for j in 0..n {
        if !(30..34).contains(&j) {
            cells[j * n + 40] = Cell::Occupied;
        }
        cells[55 * n + j] = if j % 17 == 0 { Cell::Unknown } else { Cell::Occupied };
    }
    let map = Arc::new(OccupancyMap::new(2, [n, n, 1], Vec3::zeros(), 0.1, cells).unwrap());
    for clearance in [0.0, 0.12] {
        let (mut clear, mut blocked) = (0, 0);
        for _ in 0..40 {
            let start = (0..)
                .map(|_| Vec3::new(rng.random_range(2.0..6.0), rng.random_range(2.0..6.0), 0.0))
                .find(|p| map.is_free_at(p))
                .unwrap();
            let g = GridField::compute(&map, &start, clearance, 2.0).unwrap();
            let moves = StraightMoves::around(&map, clearance, &start, 2.0).unwrap();
            for _ in 0..100 {
                let phi = rng.random_range(0.0..std::f64::consts::TAU);
                let r = 2.0 * rng.random::<f64>().sqrt();
                let p = start + Vec3::new(r * phi.cos(), r * phi.sin(), 0.0);
                let p = if rng.random::<f64>() < 0.2 { Vec3::new((p.x * 10.0).round() / 10.0, p.y, 0.0) } else { p };
                let by_moves = moves.segment_is_clear(&start, &p);
                assert_eq!(by_moves, g.segment_is_clear(&start, &p), "{start:?} to {p:?}, clearance {clearance}");
                assert_eq!(by_moves, g.segment_traversal_is_clear(&start, &p), "{start:?} to {p:?}");
                if by_moves { clear += 1 } else { blocked += 1 }
            }
        }
        assert!(clear > 500 && blocked > 500, "both kinds of segment: {clear} clear, {blocked} blocked");
    }
}
