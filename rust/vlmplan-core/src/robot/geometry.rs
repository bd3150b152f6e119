//! Link geometry for fast queries: a convex hull whose support map climbs its vertex graph
//! ([`FastHull`]), and a small sphere enclosing it ([`enclosing_sphere`]).
//!
//! Both are built once per robot (see [`super::ArmRobot`]). The hull is exactly the link's
//! convex hull (the same vertices as [`super::CollisionLink::shape`]); only its support function
//! is faster than parry's linear scan.

use parry3d_f64::math::Vector;
use parry3d_f64::shape::{ConvexPolyhedron, SupportMap};

/// Cells per cube face edge of the seed table: the directions through the centres of a
/// `SEED_GRID × SEED_GRID` grid on each face of a cube seed the hill climb; a query starts
/// from the support vertex of the cell its direction passes through.
const SEED_GRID: usize = 8;
const SEED_DIRECTIONS: usize = 6 * SEED_GRID * SEED_GRID;
/// Hulls with at most this many vertices are scanned (faster than climbing).
const SCAN_VERTICES: usize = 32;

/// The seed cell of a direction: the cube face its dominant component points at, and the cell
/// of the other two components (divided by the dominant one, in [-1, 1]).
#[inline]
fn seed_index(dir: Vector) -> usize {
    let a = dir.abs();
    let (face, m, u, v) = if a.x >= a.y && a.x >= a.z {
        (if dir.x >= 0.0 { 0 } else { 1 }, a.x, dir.y, dir.z)
    } else if a.y >= a.z {
        (if dir.y >= 0.0 { 2 } else { 3 }, a.y, dir.z, dir.x)
    } else {
        (if dir.z >= 0.0 { 4 } else { 5 }, a.z, dir.x, dir.y)
    };
    if m.is_nan() || m <= 0.0 {
        return 0; // zero or NaN: any seed
    }
    let cell = |x: f64| (((x / m + 1.0) * 0.5 * SEED_GRID as f64) as usize).min(SEED_GRID - 1);
    (face * SEED_GRID + cell(u)) * SEED_GRID + cell(v)
}

/// The direction through the centre of seed cell `k` (the inverse of [`seed_index`]).
fn seed_direction(k: usize) -> Vector {
    let (face, rest) = (k / (SEED_GRID * SEED_GRID), k % (SEED_GRID * SEED_GRID));
    let centre = |i: usize| (i as f64 + 0.5) / SEED_GRID as f64 * 2.0 - 1.0;
    let (u, v) = (centre(rest / SEED_GRID), centre(rest % SEED_GRID));
    let s = if face % 2 == 0 { 1.0 } else { -1.0 };
    match face / 2 {
        0 => Vector::new(s, u, v),
        1 => Vector::new(v, s, u),
        _ => Vector::new(u, v, s),
    }
    .normalize()
}

/// A convex polyhedron with a hill-climbing support map: from a seed vertex it moves to the
/// neighbour farthest along the direction until none is farther. On a convex polyhedron a vertex
/// no neighbour of which is farther along a direction is farthest along it (a linear function
/// has no local maximum on a polytope's vertex graph that is not global), so the result is
/// the vertex a linear scan would find (up to ties).
#[derive(Clone, Debug)]
pub struct FastHull {
    points: Vec<Vector>,
    /// Neighbours of vertex i: `adjacency[adjacency_start[i]..adjacency_start[i + 1]]`.
    adjacency_start: Vec<u32>,
    adjacency: Vec<u32>,
    seeds: [u32; SEED_DIRECTIONS],
}

impl FastHull {
    pub fn new(hull: &ConvexPolyhedron) -> FastHull {
        let points = hull.points().to_vec();
        let n = points.len();
        let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
        for e in hull.edges() {
            let [a, b] = e.vertices;
            if a != b && (a as usize) < n && (b as usize) < n {
                if !neighbours[a as usize].contains(&b) {
                    neighbours[a as usize].push(b);
                }
                if !neighbours[b as usize].contains(&a) {
                    neighbours[b as usize].push(a);
                }
            }
        }
        let mut adjacency_start = Vec::with_capacity(n + 1);
        let mut adjacency = Vec::new();
        adjacency_start.push(0);
        for nb in &neighbours {
            adjacency.extend_from_slice(nb);
            adjacency_start.push(adjacency.len() as u32);
        }
        let mut hull = FastHull { points, adjacency_start, adjacency, seeds: [0; SEED_DIRECTIONS] };
        for k in 0..SEED_DIRECTIONS {
            hull.seeds[k] = hull.scan_support(seed_direction(k)) as u32;
        }
        hull
    }

    pub fn points(&self) -> &[Vector] {
        &self.points
    }

    /// The farthest vertex along `dir` by a linear scan (for the seeds and the tests).
    pub fn scan_support(&self, dir: Vector) -> usize {
        let mut best = (0, f64::NEG_INFINITY);
        for (i, p) in self.points.iter().enumerate() {
            let d = p.dot(dir);
            if d > best.1 {
                best = (i, d);
            }
        }
        best.0
    }

    /// The farthest vertex along `dir` by hill climbing.
    #[inline]
    pub fn support_index(&self, dir: Vector) -> usize {
        if self.points.len() <= SCAN_VERTICES {
            return self.scan_support(dir);
        }
        let mut v = self.seeds[seed_index(dir)] as usize;
        let mut best = self.points[v].dot(dir);
        // Bounded: every move strictly increases the dot product, so no vertex repeats.
        for _ in 0..self.points.len() {
            let mut next = v;
            let range = self.adjacency_start[v] as usize..self.adjacency_start[v + 1] as usize;
            for &w in &self.adjacency[range] {
                let d = self.points[w as usize].dot(dir);
                if d > best {
                    best = d;
                    next = w as usize;
                }
            }
            if next == v {
                break;
            }
            v = next;
        }
        v
    }
}

impl FastHull {
    /// The farthest point along the world direction `u` of the hull placed at `pose`.
    #[inline]
    pub fn world_support(&self, pose: &parry3d_f64::math::Pose, u: Vector) -> Vector {
        pose.transform_point(self.points[self.support_index(pose.rotation.inverse() * u)])
    }
}

impl SupportMap for FastHull {
    #[inline]
    fn local_support_point(&self, dir: Vector) -> Vector {
        self.points[self.support_index(dir)]
    }
}

/// A small enclosing sphere of `points` (Bădoiu–Clarkson iterations from the box centre; the
/// radius is the exact largest distance from the final centre, so the sphere encloses them).
pub fn enclosing_sphere(points: &[Vector]) -> (Vector, f64) {
    let (mut lo, mut hi) = (Vector::splat(f64::INFINITY), Vector::splat(f64::NEG_INFINITY));
    for p in points {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let farthest = |c: Vector| points.iter().map(|p| (*p - c).length_squared()).fold(0.0, f64::max).sqrt();
    let mut c = 0.5 * (lo + hi);
    let mut best = (c, farthest(c));
    for i in 1..200 {
        let far = points.iter().copied().max_by(|a, b| (*a - c).length_squared().total_cmp(&(*b - c).length_squared()));
        let Some(far) = far else { break };
        c += (far - c) / (i as f64 + 1.0);
        let r = farthest(c);
        if r < best.1 {
            best = (c, r);
        }
    }
    // A hair of slack for rounding in the distance computations.
    (best.0, best.1 * (1.0 + 1e-12) + 1e-12)
}

/// The principal axis of a point cloud (largest spread), by power iteration on the covariance.
fn principal_axis(points: &[Vector]) -> Vector {
    let n = points.len().max(1) as f64;
    let mean = points.iter().fold(Vector::ZERO, |a, p| a + *p) / n;
    let mut cov = [[0.0f64; 3]; 3];
    for p in points {
        let d = (*p - mean).to_array();
        for (r, row) in cov.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v += d[r] * d[c];
            }
        }
    }
    let mut v = Vector::new(1.0, 0.7, 0.3).normalize();
    for _ in 0..100 {
        let a = v.to_array();
        let w = Vector::new(
            cov[0][0] * a[0] + cov[0][1] * a[1] + cov[0][2] * a[2],
            cov[1][0] * a[0] + cov[1][1] * a[1] + cov[1][2] * a[2],
            cov[2][0] * a[0] + cov[2][1] * a[1] + cov[2][2] * a[2],
        );
        match w.try_normalize() {
            Some(w) => v = w,
            None => return Vector::X,
        }
    }
    v
}

/// Spheres (centre, radius; the hull's frame) whose union contains the convex hull: the hull cut
/// into `slabs` equal slabs along its principal axis, each slab's part in its enclosing sphere.
/// The part of a convex polyhedron between two parallel planes is the hull of its vertices
/// between them and of the points where its edges cross them, so each sphere encloses its part.
pub fn slab_cover(hull: &ConvexPolyhedron, slabs: usize) -> Vec<(Vector, f64)> {
    let points = hull.points();
    let n = points.len() as u32;
    let edges: Vec<[u32; 2]> =
        hull.edges().iter().map(|e| e.vertices).filter(|&[a, b]| a != b && a < n && b < n).collect();
    let axis = principal_axis(points);
    let s: Vec<f64> = points.iter().map(|p| p.dot(axis)).collect();
    let (lo, hi) = s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    let slabs = slabs.max(1);
    let width = (hi - lo) / slabs as f64;
    let mut out = Vec::with_capacity(slabs);
    for k in 0..slabs {
        let a = lo + k as f64 * width;
        let b = if k + 1 == slabs { hi } else { a + width };
        let mut part: Vec<Vector> = points.iter().zip(&s).filter(|(_, &x)| x >= a && x <= b).map(|(p, _)| *p).collect();
        for &[i, j] in &edges {
            let (i, j) = (i as usize, j as usize);
            for plane in [a, b] {
                let (u, w) = (s[i] - plane, s[j] - plane);
                if (u < 0.0 && w > 0.0) || (u > 0.0 && w < 0.0) {
                    part.push(points[i] + (u / (u - w)) * (points[j] - points[i]));
                }
            }
        }
        if !part.is_empty() {
            out.push(enclosing_sphere(&part));
        }
    }
    if out.is_empty() {
        out.push(enclosing_sphere(points));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn cloud(rng: &mut Rng, n: usize, scale: Vector) -> ConvexPolyhedron {
        let pts: Vec<Vector> =
            (0..n).map(|_| Vector::new(rng.normal(), rng.normal(), rng.normal()).normalize() * scale).collect();
        ConvexPolyhedron::from_convex_hull(&pts).expect("hull")
    }

    #[test]
    fn seeds_cover_all_directions() {
        let mut seen = [false; SEED_DIRECTIONS];
        for k in 0..SEED_DIRECTIONS {
            let i = seed_index(seed_direction(k));
            assert_eq!(i, k, "seed direction {k} maps to {i}");
            seen[i] = true;
        }
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn hill_climb_finds_the_farthest_vertex() {
        let mut rng = Rng::new(1);
        for (n, scale) in [(300, Vector::new(0.05, 0.04, 0.12)), (40, Vector::new(1.0, 1.0, 1.0)), (8, Vector::ONE)] {
            let hull = cloud(&mut rng, n, scale);
            let fast = FastHull::new(&hull);
            for _ in 0..5000 {
                let d = Vector::new(rng.normal(), rng.normal(), rng.normal());
                let (i, j) = (fast.support_index(d), fast.scan_support(d));
                let (a, b) = (fast.points()[i].dot(d), fast.points()[j].dot(d));
                assert!(a >= b - 1e-12 * b.abs().max(1.0), "climb {a} < scan {b}");
            }
            // axis-aligned and degenerate directions
            for d in [Vector::X, -Vector::Y, Vector::Z, Vector::ZERO, Vector::new(1.0, 1.0, 0.0)] {
                let (i, j) = (fast.support_index(d), fast.scan_support(d));
                assert!(fast.points()[i].dot(d) >= fast.points()[j].dot(d) - 1e-12);
            }
        }
    }

    #[test]
    fn slab_cover_contains_the_hull() {
        let mut rng = Rng::new(6);
        let hull = cloud(&mut rng, 400, Vector::new(0.05, 0.04, 0.2));
        for slabs in [1, 3, 5] {
            let cover = slab_cover(&hull, slabs);
            assert!(!cover.is_empty() && cover.len() <= slabs);
            let pts = hull.points();
            for _ in 0..20000 {
                let w: Vec<f64> = (0..4).map(|_| rng.uniform()).collect();
                let sum: f64 = w.iter().sum();
                let p = (0..4).fold(Vector::ZERO, |acc, k| acc + pts[rng.below(pts.len())] * (w[k] / sum));
                assert!(cover.iter().any(|&(c, r)| (p - c).length() <= r), "{p:?} outside the cover");
            }
        }
    }

    #[test]
    fn enclosing_sphere_encloses() {
        let mut rng = Rng::new(2);
        let hull = cloud(&mut rng, 400, Vector::new(0.05, 0.04, 0.2));
        let (c, r) = enclosing_sphere(hull.points());
        assert!(hull.points().iter().all(|p| (*p - c).length() <= r));
        assert!(r < 0.21, "{r}");
    }
}
