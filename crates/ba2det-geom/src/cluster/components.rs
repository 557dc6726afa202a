//! Connected components of a point set under a distance radius (single-linkage clustering).
//!
//! Neighbours are found through a hash grid with cells one radius wide, so each point is compared only with the
//! points of its 27 surrounding cells; components are joined with petgraph's union-find.

use std::collections::HashMap;

use nalgebra::Point3;
use petgraph::unionfind::UnionFind;

/// Groups `points` into components: two points are linked when they are at most `radius` metres apart, and a
/// component is everything reachable through links.
///
/// Returns the components as lists of indices into `points`, largest first (ties by smallest first index), each
/// list sorted. A non-finite or non-positive `radius` links nothing (every point is its own component).
pub fn radius_components(points: &[Point3<f64>], radius: f64) -> Vec<Vec<usize>> {
    let n = points.len();
    let mut union_find = UnionFind::<usize>::new(n);
    if radius.is_finite() && radius > 0.0 {
        let cell_of = |p: &Point3<f64>| -> (i64, i64, i64) {
            (
                (p.x / radius).floor() as i64,
                (p.y / radius).floor() as i64,
                (p.z / radius).floor() as i64,
            )
        };
        let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            if p.coords.iter().all(|v| v.is_finite()) {
                grid.entry(cell_of(p)).or_default().push(i);
            }
        }
        let radius_squared = radius * radius;
        for (&(cx, cy, cz), members) in &grid {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(neighbours) = grid.get(&(cx + dx, cy + dy, cz + dz)) else {
                            continue;
                        };
                        for &i in members {
                            for &j in neighbours {
                                if i < j && (points[i] - points[j]).norm_squared() <= radius_squared {
                                    union_find.union(i, j);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    let labels = union_find.into_labeling();
    let mut by_root: HashMap<usize, Vec<usize>> = HashMap::new();
    for (i, root) in labels.into_iter().enumerate() {
        by_root.entry(root).or_default().push(i);
    }
    let mut components: Vec<Vec<usize>> = by_root.into_values().collect();
    components.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    components
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(start: Point3<f64>, step: f64, count: usize) -> Vec<Point3<f64>> {
        (0..count)
            .map(|k| start + nalgebra::Vector3::new(step * k as f64, 0.0, 0.0))
            .collect()
    }

    #[test]
    fn chains_link_through_neighbours_and_gaps_split() {
        // Two chains of 0.5 m steps, 1.0 m apart: under a 0.6 m radius they are two components.
        let mut points = line(Point3::new(0.0, 0.0, 0.0), 0.5, 10);
        points.extend(line(Point3::new(5.5, 0.0, 0.0), 0.5, 4));
        let components = radius_components(&points, 0.6);
        assert_eq!(components.len(), 2, "{components:?}");
        assert_eq!(components[0], (0..10).collect::<Vec<_>>());
        assert_eq!(components[1], (10..14).collect::<Vec<_>>());
        // Under a 1.1 m radius the gap is bridged.
        assert_eq!(radius_components(&points, 1.1).len(), 1);
    }

    #[test]
    fn matches_brute_force_on_a_random_cloud() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let points: Vec<Point3<f64>> = (0..400)
            .map(|_| {
                Point3::new(
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-5.0..5.0),
                )
            })
            .collect();
        let radius = 0.7;
        let components = radius_components(&points, radius);
        let mut label = vec![usize::MAX; points.len()];
        for (c, members) in components.iter().enumerate() {
            for &i in members {
                label[i] = c;
            }
        }
        for i in 0..points.len() {
            for j in 0..points.len() {
                if (points[i] - points[j]).norm() <= radius {
                    assert_eq!(
                        label[i], label[j],
                        "points {i} and {j} are linked but in different components"
                    );
                }
            }
        }
        // Every component is connected: each member has a neighbour in it (unless it is alone).
        for members in &components {
            if members.len() > 1 {
                for &i in members {
                    assert!(
                        members
                            .iter()
                            .any(|&j| j != i && (points[i] - points[j]).norm() <= radius)
                    );
                }
            }
        }
    }

    #[test]
    fn a_non_positive_radius_links_nothing() {
        let points = line(Point3::origin(), 0.1, 5);
        assert_eq!(radius_components(&points, 0.0).len(), 5);
        assert_eq!(radius_components(&points, f64::NAN).len(), 5);
        assert!(radius_components(&[], 0.6).is_empty());
    }
}
