//! The `f64` reference of the visibility factor (MAPS.md): `f_v = 1 + δ_v·h`, `h` the fraction of
//! `K` rays from the viewpoint to points across the target's silhouette that an exact grid traversal
//! (Amanatides & Woo) finds blocked by the scene's map.
//!
//! Written from MAPS.md alone, in the scene's coordinates; it shares no code with the fast paths.

use crate::scene::{OccupancyMap, Scene, Vec3};

/// The points `s_i` the rays aim at on target `k`'s silhouette seen from `q` (MAPS.md), or `None`
/// where `h = 0` by definition: inside the target (`L ≤ r`) or beyond the sensor's range.
pub fn ray_targets(scene: &Scene, k: usize, q: &Vec3) -> Option<Vec<Vec3>> {
    let t = &scene.targets[k];
    let d = t.position - q;
    let l = d.norm();
    if l <= t.radius || l > scene.sensor.range {
        return None;
    }
    let u = d / l;
    let rays = scene.visibility_rays();
    let r = t.radius;
    let points = if scene.dims == 2 {
        let n = Vec3::new(-u.y, u.x, 0.0);
        (0..rays).map(|i| t.position + n * (r * ((2 * i + 1) as f64 / rays as f64 - 1.0))).collect()
    } else {
        let z = Vec3::new(0.0, 0.0, 1.0);
        let c = u.cross(&z);
        // MAPS.md: x̂ itself when the view is vertical.
        let n1 = if c.norm() < 1e-6 { Vec3::new(1.0, 0.0, 0.0) } else { c.normalize() };
        let n2 = u.cross(&n1);
        let mut out = vec![t.position];
        for i in 1..rays {
            let phi = std::f64::consts::TAU * (i - 1) as f64 / (rays - 1) as f64;
            out.push(t.position + (n1 * phi.cos() + n2 * phi.sin()) * (0.7 * r));
        }
        out
    };
    Some(points)
}

/// Whether a map cell (integer indices, possibly outside the map) hides a target: occupied, or
/// unknown (outside the map is unknown) when unknown counts as occupied.
fn cell_blocks(map: &OccupancyMap, c: [i64; 3]) -> bool {
    let inside = (0..3).all(|a| c[a] >= 0 && (c[a] as usize) < map.size[a]);
    if inside {
        map.blocks(map.cell(c[0] as usize, c[1] as usize, c[2] as usize))
    } else {
        map.blocks(crate::scene::Cell::Unknown)
    }
}

/// Whether the cell `c` belongs to target `k`: its centre within `r + res·√D/2` of the target.
fn belongs_to_target(scene: &Scene, map: &OccupancyMap, k: usize, c: [i64; 3]) -> bool {
    let t = &scene.targets[k];
    let res = map.resolution;
    let mut d2 = 0.0;
    for (a, &ca) in c.iter().enumerate().take(scene.dims) {
        let centre = map.origin[a] + (ca as f64 + 0.5) * res;
        d2 += (centre - t.position[a]).powi(2);
    }
    let reach = t.radius + res * (scene.dims as f64).sqrt() / 2.0;
    d2 <= reach * reach
}

/// The cells whose interior the segment from `a` to `b` passes through, in order (Amanatides & Woo),
/// the cell holding `a` first; `visit` returns `true` to stop.
pub fn traverse(map: &OccupancyMap, a: &Vec3, b: &Vec3, mut visit: impl FnMut([i64; 3]) -> bool) {
    let dims = map.dims;
    let res = map.resolution;
    let mut cell = [0i64; 3];
    let mut step = [0i64; 3];
    let mut t_max = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    let mut remaining = 0i64;
    for i in 0..dims {
        let pa = (a[i] - map.origin[i]) / res;
        let pb = (b[i] - map.origin[i]) / res;
        cell[i] = pa.floor() as i64;
        let end = pb.floor() as i64;
        let d = pb - pa;
        if d > 0.0 {
            step[i] = 1;
            t_max[i] = ((cell[i] + 1) as f64 - pa) / d;
            t_delta[i] = 1.0 / d;
        } else if d < 0.0 {
            step[i] = -1;
            t_max[i] = (pa - cell[i] as f64) / -d;
            t_delta[i] = -1.0 / d;
        }
        remaining += (end - cell[i]).abs();
    }
    if visit(cell) {
        return;
    }
    for _ in 0..remaining {
        let axis = (0..dims).min_by(|&x, &y| t_max[x].total_cmp(&t_max[y])).expect("dims ≥ 2");
        cell[axis] += step[axis];
        t_max[axis] += t_delta[axis];
        if visit(cell) {
            return;
        }
    }
}

/// Whether the ray from `q` to `s` is blocked for target `k`: it passes through a blocking cell
/// that does not belong to the target.
pub fn ray_blocked(scene: &Scene, map: &OccupancyMap, k: usize, q: &Vec3, s: &Vec3) -> bool {
    let mut blocked = false;
    traverse(map, q, s, |c| {
        blocked = cell_blocks(map, c) && !belongs_to_target(scene, map, k, c);
        blocked
    });
    blocked
}

/// The hidden fraction `h` of target `k` seen from `q` (0 without a map, or where MAPS.md says).
pub fn hidden_fraction(scene: &Scene, k: usize, q: &Vec3) -> f64 {
    let Some(map) = &scene.map else {
        return 0.0;
    };
    let Some(points) = ray_targets(scene, k, q) else {
        return 0.0;
    };
    let blocked = points.iter().filter(|s| ray_blocked(scene, map, k, q, s)).count();
    blocked as f64 / points.len() as f64
}

/// The visibility factor `f_v = 1 + δ_v·h` of target `k` at `q` (1 when the factor is off).
pub fn visibility_factor(scene: &Scene, k: usize, q: &Vec3) -> f64 {
    if !scene.visibility_active() {
        return 1.0;
    }
    1.0 + scene.factors.visibility.delta * hidden_fraction(scene, k, q)
}

/// Whether target `k` is fully hidden from `q` (`h = 1`): no gain, no measurement.
pub fn fully_hidden(scene: &Scene, k: usize, q: &Vec3) -> bool {
    scene.visibility_active() && hidden_fraction(scene, k, q) >= 1.0
}

/// Whether the visibility of target `k` from `q` is near a traversal discontinuity: some ray's
/// verdict changes when its endpoints (the viewpoint and the target) move by `eps` (MAPS.md's
/// equivalence rule; such pairs are excluded from equivalence checks and counted).
pub fn near_traversal_boundary(scene: &Scene, k: usize, q: &Vec3, eps: f64) -> bool {
    let Some(map) = &scene.map else {
        return false;
    };
    if !scene.visibility_active() {
        return false;
    }
    let base = verdicts(scene, map, k, q, &scene.targets[k].position);
    let axes: Vec<Vec3> = (0..scene.dims).map(|a| Vec3::ith(a, eps)).collect();
    for e in &axes {
        for sign in [1.0, -1.0] {
            let e = e * sign;
            let t = scene.targets[k].position;
            if verdicts(scene, map, k, &(q + e), &t) != base
                || verdicts(scene, map, k, q, &(t + e)) != base
                || verdicts(scene, map, k, &(q + e), &(t + e)) != base
            {
                return true;
            }
        }
    }
    false
}

/// The verdict of every ray of target `k` from `q` when the target is at `t` (`None`: no rays).
fn verdicts(scene: &Scene, map: &OccupancyMap, k: usize, q: &Vec3, t: &Vec3) -> Option<Vec<bool>> {
    let mut moved = scene.clone();
    moved.map = None;
    moved.targets[k].position = *t;
    let points = ray_targets(&moved, k, q)?;
    Some(points.iter().map(|s| ray_blocked(&moved, map, k, q, s)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Cell;

    fn wall_map() -> OccupancyMap {
        // 10 × 10 cells of 1 m, a wall at x ∈ [5, 6), y ∈ [0, 8).
        let mut cells = vec![Cell::Free; 100];
        for j in 0..8 {
            cells[j * 10 + 5] = Cell::Occupied;
        }
        OccupancyMap::new(2, [10, 10, 1], Vec3::zeros(), 1.0, cells).unwrap()
    }

    #[test]
    fn traversal_visits_the_cells_a_segment_crosses() {
        let map = wall_map();
        let mut seen = Vec::new();
        traverse(&map, &Vec3::new(0.5, 0.5, 0.0), &Vec3::new(2.5, 1.5, 0.0), |c| {
            seen.push([c[0], c[1]]);
            false
        });
        assert_eq!(seen, vec![[0, 0], [1, 0], [1, 1], [2, 1]]);
    }

    #[test]
    fn wall_blocks_and_open_space_does_not() {
        let map = wall_map();
        let scene = Scene::from_json_str(
            r#"{"dims": 2, "bounds": {"min": [0, 0], "max": [10, 10]},
                "targets": [{"position": [8.5, 4.5], "radius": 0.3}], "sensor": {"range": 20}}"#,
            "<test>",
        )
        .unwrap();
        let mut scene = scene;
        scene.map = Some(std::sync::Arc::new(map));
        scene.factors.visibility.enabled = true;
        assert_eq!(hidden_fraction(&scene, 0, &Vec3::new(2.5, 4.5, 0.0)), 1.0);
        assert_eq!(hidden_fraction(&scene, 0, &Vec3::new(8.5, 9.5, 0.0)), 0.0);
        assert!(fully_hidden(&scene, 0, &Vec3::new(2.5, 4.5, 0.0)));
        assert_eq!(visibility_factor(&scene, 0, &Vec3::new(2.5, 4.5, 0.0)), 4.0);
    }
}
