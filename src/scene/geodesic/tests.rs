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
