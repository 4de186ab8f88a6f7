//! Exact nearest-neighbour queries on a point set through a uniform grid of buckets: the
//! query visits shells of cells around its own until no unvisited cell can hold a closer
//! point. Written here (≈60 lines) rather than pulling a k-d tree crate: evaluation needs
//! only exact 3D nearest neighbours of a few thousand points.

use glam::Vec3;

/// A bucket grid over a borrowed point set, answering exact nearest-point queries.
pub struct NearestIndex<'a> {
    points: &'a [Vec3],
    origin: Vec3,
    cell: f32,
    dims: [usize; 3],
    /// Start of every cell's run in `order` (length cells + 1).
    starts: Vec<usize>,
    order: Vec<u32>,
}

impl<'a> NearestIndex<'a> {
    /// About one point per cell. `points` must be finite and non-empty.
    pub fn new(points: &'a [Vec3]) -> Self {
        let (lo, hi) = points.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(l, h), p| (l.min(*p), h.max(*p)),
        );
        let extent = (hi - lo).max(Vec3::splat(1e-6));
        let volume = extent.x as f64 * extent.y as f64 * extent.z as f64;
        let cell =
            ((volume / points.len().max(1) as f64).cbrt() as f32).max(extent.max_element() / 256.0);
        let dims = (extent / cell)
            .to_array()
            .map(|d| (d.floor() as usize + 1).min(256));
        let mut counts = vec![0usize; dims[0] * dims[1] * dims[2] + 1];
        let mut index = Self {
            points,
            origin: lo,
            cell,
            dims,
            starts: Vec::new(),
            order: vec![0; points.len()],
        };
        for p in points {
            counts[index.cell_of(*p) + 1] += 1;
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut fill = counts.clone();
        for (i, p) in points.iter().enumerate() {
            let c = index.cell_of(*p);
            index.order[fill[c]] = i as u32;
            fill[c] += 1;
        }
        index.starts = counts;
        index
    }

    fn coords(&self, p: Vec3) -> [usize; 3] {
        let g = (p - self.origin) / self.cell;
        std::array::from_fn(|a| (g[a].max(0.0) as usize).min(self.dims[a] - 1))
    }

    fn cell_of(&self, p: Vec3) -> usize {
        let [x, y, z] = self.coords(p);
        x + self.dims[0] * (y + self.dims[1] * z)
    }

    /// Index of and squared distance to the nearest point of the set.
    pub fn nearest(&self, q: Vec3) -> (u32, f32) {
        // A query outside the grid's box searches around its projection q' onto the box:
        // for every point p inside, |p − q|² ≥ |p − q'|² + |q − q'|² (the box is convex).
        let hi = self.origin + Vec3::from_array(self.dims.map(|d| d as f32)) * self.cell;
        let outside2 = q.distance_squared(q.clamp(self.origin, hi));
        let c = self.coords(q).map(|v| v as i64);
        let (mut best, mut best_d2) = (0u32, f32::INFINITY);
        let max_shell = *self.dims.iter().max().expect("3 axes") as i64;
        for shell in 0..=max_shell {
            // Every point in shell r or beyond is at least (r - 1)·cell away from q' (q' may
            // sit anywhere inside its own cell).
            let reach = (shell - 1).max(0) as f32 * self.cell;
            if best_d2 < reach * reach + outside2 {
                break;
            }
            for z in c[2] - shell..=c[2] + shell {
                for y in c[1] - shell..=c[1] + shell {
                    for x in c[0] - shell..=c[0] + shell {
                        let on_shell =
                            (x - c[0]).abs().max((y - c[1]).abs()).max((z - c[2]).abs()) == shell;
                        let inside = [x, y, z]
                            .iter()
                            .zip(self.dims)
                            .all(|(&v, d)| v >= 0 && v < d as i64);
                        if !on_shell || !inside {
                            continue;
                        }
                        let cell =
                            x as usize + self.dims[0] * (y as usize + self.dims[1] * z as usize);
                        for &i in &self.order[self.starts[cell]..self.starts[cell + 1]] {
                            let d2 = self.points[i as usize].distance_squared(q);
                            if d2 < best_d2 {
                                best_d2 = d2;
                                best = i;
                            }
                        }
                    }
                }
            }
        }
        (best, best_d2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // A flattened cloud (cells far from cubic) and queries inside and outside it.
        let pts: Vec<Vec3> = (0..700)
            .map(|_| {
                Vec3::new(
                    rng.random::<f32>() * 4.0,
                    rng.random::<f32>(),
                    rng.random::<f32>() * 0.05,
                )
            })
            .collect();
        let index = NearestIndex::new(&pts);
        for _ in 0..300 {
            let q = Vec3::new(
                rng.random::<f32>() * 6.0 - 1.0,
                rng.random::<f32>() * 3.0 - 1.0,
                rng.random::<f32>() - 0.5,
            );
            let brute = pts
                .iter()
                .map(|p| p.distance_squared(q))
                .fold(f32::INFINITY, f32::min);
            let (i, d2) = index.nearest(q);
            assert_eq!(d2, brute);
            assert_eq!(pts[i as usize].distance_squared(q), d2);
        }
    }
}
