//! Obstacles of the arm world as plain geometry: a signed distance from a point (exact for
//! boxes, upright cylinders and spheres; a lower bound for convex meshes) for the cheap sphere
//! tests, and the exact shape with its pose for GJK against a link hull.

use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query::details::intersection_test_support_map_support_map;
use parry3d_f64::query::gjk::{self, CsoPoint, GJKResult, VoronoiSimplex};
use parry3d_f64::shape::{Ball, ConvexPolyhedron, Cuboid, Cylinder, SupportMap};

use crate::error::{PlanError, Result};
use crate::robot::geometry::FastHull;
use crate::scene::{ObjectSpec, ShapeSpec};

/// A certified lower bound on the distance between `g1` and `g2` (`g2` placed by `pos12` in
/// `g1`'s frame), 0 when they overlap. GJK finds the nearest points; the bound is the gap
/// between the two shapes along the direction joining them, measured with their support
/// functions: `min_{y ∈ g2} y·u − max_{x ∈ g1} x·u`, a separating-plane distance, so a lower
/// bound whatever GJK's accuracy (parry's GJK stops up to ~1e-5 m above the distance to a
/// cylinder) and within rounding of the distance when GJK has converged.
pub fn certified_distance<G1: SupportMap + ?Sized, G2: SupportMap + ?Sized>(pos12: &Pose, g1: &G1, g2: &G2) -> f64 {
    let dir = (-pos12.translation).try_normalize().unwrap_or(Vector::X);
    let mut simplex = VoronoiSimplex::new();
    simplex.reset(CsoPoint::from_shapes(pos12, g1, g2, dir));
    match gjk::closest_points(pos12, g1, g2, f64::MAX, true, &mut simplex) {
        GJKResult::ClosestPoints(p1, p2, _) => {
            let Some(u) = (p2 - p1).try_normalize() else { return 0.0 };
            let gap = (g2.support_point(pos12, -u) - g1.local_support_point(u)).dot(u);
            // relative rounding of the two dot products
            (gap - 1e-12 * (1.0 + pos12.translation.length())).max(0.0)
        }
        _ => 0.0,
    }
}

#[derive(Clone, Debug)]
enum Kind {
    /// A box turned by `yaw` about z: `cos`/`sin` of the yaw, half extents.
    Box {
        cuboid: Cuboid,
        cos: f64,
        sin: f64,
    },
    /// An upright cylinder (parry's cylinders stand along y: `pose` turns it upright).
    Cylinder {
        cylinder: Cylinder,
    },
    Sphere {
        ball: Ball,
    },
    /// A convex mesh: its hull (object frame) and its face planes in the world (unit normal,
    /// offset): `max(n·p − offset)` is a lower bound on the distance from `p`.
    Hull {
        hull: Box<FastHull>,
        planes: Vec<(Vector, f64)>,
    },
}

/// One obstacle of an arm world.
#[derive(Clone, Debug)]
pub struct ObstacleGeom {
    /// Index of the object in the world's object list.
    pub object: usize,
    pub aabb: Aabb,
    /// Centre of the object and its pose (for GJK).
    center: Vector,
    pose: Pose,
    kind: Kind,
}

impl ObstacleGeom {
    pub fn new(object: usize, o: &ObjectSpec) -> Result<ObstacleGeom> {
        let center = Vector::new(o.center[0], o.center[1], o.center[2]);
        let yaw = Rotation::from_rotation_z(o.yaw);
        let (kind, pose) = match &o.shape {
            ShapeSpec::Box { size } => (
                Kind::Box {
                    cuboid: Cuboid::new(Vector::new(size[0], size[1], size[2]) / 2.0),
                    cos: o.yaw.cos(),
                    sin: o.yaw.sin(),
                },
                Pose::from_parts(center, yaw),
            ),
            ShapeSpec::Cylinder { radius, height } => (
                Kind::Cylinder { cylinder: Cylinder::new(height / 2.0, *radius) },
                Pose::from_parts(center, yaw * Rotation::from_rotation_x(std::f64::consts::FRAC_PI_2)),
            ),
            ShapeSpec::Sphere { radius } => (Kind::Sphere { ball: Ball::new(*radius) }, Pose::from_parts(center, yaw)),
            ShapeSpec::ConvexMesh { vertices } => {
                let pts: Vec<Vector> = vertices.iter().map(|v| Vector::new(v[0], v[1], v[2])).collect();
                let hull = ConvexPolyhedron::from_convex_hull(&pts).ok_or_else(|| {
                    PlanError::InvalidScene(format!("object '{}': the mesh's vertices do not span a volume", o.id))
                })?;
                let pose = Pose::from_parts(center, yaw);
                let adj = hull.vertices_adj_to_face();
                let planes = hull
                    .faces()
                    .iter()
                    .map(|f| {
                        let n = pose.rotation * f.normal;
                        let v = pose.transform_point(hull.points()[adj[f.first_vertex_or_edge as usize] as usize]);
                        (n, n.dot(v))
                    })
                    .collect();
                (Kind::Hull { hull: Box::new(FastHull::new(&hull)), planes }, pose)
            }
        };
        let aabb = match &kind {
            Kind::Box { cuboid, .. } => cuboid.aabb(&pose),
            Kind::Cylinder { cylinder } => cylinder.aabb(&pose),
            Kind::Sphere { ball } => ball.aabb(&pose),
            Kind::Hull { hull, .. } => {
                let (mut lo, mut hi) = (Vector::splat(f64::INFINITY), Vector::splat(f64::NEG_INFINITY));
                for p in hull.points() {
                    let w = pose.transform_point(*p);
                    lo = lo.min(w);
                    hi = hi.max(w);
                }
                Aabb::new(lo, hi)
            }
        };
        Ok(ObstacleGeom { object, aabb, center, pose, kind })
    }

    /// Distance from `p` to the obstacle's bounding box (0 inside): a lower bound on
    /// [`Self::point_distance`].
    #[inline]
    pub fn aabb_distance(&self, p: Vector) -> f64 {
        self.aabb_offset(p).length()
    }

    /// The vector from `p` to the nearest point of the obstacle's bounding box (zero inside):
    /// its length is [`Self::aabb_distance`], its squared length a test that needs no root.
    #[inline]
    pub fn aabb_offset(&self, p: Vector) -> Vector {
        p.clamp(self.aabb.mins, self.aabb.maxs) - p
    }

    /// A lower bound on the distance from `p` to the obstacle (negative or zero inside it): exact
    /// for boxes, cylinders and spheres.
    #[inline]
    pub fn point_distance(&self, p: Vector) -> f64 {
        match &self.kind {
            Kind::Box { cuboid, cos, sin } => {
                let d = p - self.center;
                let local = Vector::new(cos * d.x + sin * d.y, -sin * d.x + cos * d.y, d.z);
                let q = local.abs() - cuboid.half_extents;
                let outside = q.max(Vector::ZERO).length();
                outside + q.max_element().min(0.0)
            }
            Kind::Cylinder { cylinder } => {
                let d = p - self.center;
                let radial = (d.x * d.x + d.y * d.y).sqrt() - cylinder.radius;
                let vertical = d.z.abs() - cylinder.half_height;
                let (a, b) = (radial.max(0.0), vertical.max(0.0));
                (a * a + b * b).sqrt() + radial.max(vertical).min(0.0)
            }
            Kind::Sphere { ball } => (p - self.center).length() - ball.radius,
            Kind::Hull { planes, .. } => planes.iter().map(|(n, o)| n.dot(p) - o).fold(f64::NEG_INFINITY, f64::max),
        }
    }

    /// Separating-plane bounds between the hull `g` at `pose` (whose enclosing sphere is centred
    /// at `centre`) and the obstacle: `(lower, upper)`. `lower` is the largest gap
    /// `min_{p ∈ hull} p·u − max_{o ∈ obstacle} o·u` over the obstacle's own directions `u`
    /// facing the hull (a box's face normals, a cylinder's axis and radial direction, the
    /// direction between the centres), a lower bound on the distance, exact when the nearest
    /// features meet along such a direction; `upper` is the smallest distance from a hull
    /// support point found on the way to the obstacle (negative when that point is inside it):
    /// an upper bound on the distance.
    #[inline]
    pub fn gap_bounds(&self, g: &FastHull, pose: &Pose, centre: Vector) -> (f64, f64) {
        self.gap_bounds_to(g, pose, centre, f64::INFINITY)
    }

    /// [`Self::gap_bounds`], stopping as soon as `lower` reaches `cap` (a box's face normals are
    /// tried in order of how far the hull's centre lies beyond each face).
    #[inline]
    pub fn gap_bounds_to(&self, g: &FastHull, pose: &Pose, centre: Vector, cap: f64) -> (f64, f64) {
        let d = centre - self.center;
        let mut lower = f64::NEG_INFINITY;
        let mut upper = f64::INFINITY;
        let along = |u: Vector, reach: f64, lower: &mut f64, upper: &mut f64| {
            let p = g.world_support(pose, -u);
            *lower = lower.max((p - self.center).dot(u) - reach);
            *upper = upper.min(self.point_distance(p));
        };
        match &self.kind {
            Kind::Box { cuboid, cos, sin } => {
                let h = cuboid.half_extents;
                let axes = [Vector::new(*cos, *sin, 0.0), Vector::new(-sin, *cos, 0.0), Vector::Z];
                let mut order = [(0usize, 0.0f64); 3];
                for (k, (a, reach)) in axes.iter().zip([h.x, h.y, h.z]).enumerate() {
                    order[k] = (k, d.dot(*a).abs() - reach);
                }
                order.sort_unstable_by(|x, y| y.1.total_cmp(&x.1));
                for (k, _) in order {
                    let (a, reach) = (axes[k], [h.x, h.y, h.z][k]);
                    let u = if d.dot(a) >= 0.0 { a } else { -a };
                    along(u, reach, &mut lower, &mut upper);
                    if lower >= cap {
                        break;
                    }
                }
            }
            Kind::Cylinder { cylinder } => {
                let u = if d.z >= 0.0 { Vector::Z } else { -Vector::Z };
                along(u, cylinder.half_height, &mut lower, &mut upper);
                let flat = Vector::new(d.x, d.y, 0.0);
                if let Some(u) = flat.try_normalize() {
                    along(u, cylinder.radius, &mut lower, &mut upper);
                }
            }
            Kind::Sphere { ball } => {
                if let Some(u) = d.try_normalize() {
                    along(u, ball.radius, &mut lower, &mut upper);
                }
            }
            Kind::Hull { hull, .. } => {
                if let Some(u) = d.try_normalize() {
                    let p = g.world_support(pose, -u);
                    let o = hull.world_support(&self.pose, u);
                    lower = (p - o).dot(u);
                    upper = (p - o).length();
                }
            }
        }
        (lower, upper)
    }

    /// Is [`Self::point_distance`] the exact distance (boxes, cylinders, spheres), not only a
    /// lower bound (meshes)?
    #[inline]
    pub fn point_distance_exact(&self) -> bool {
        !matches!(self.kind, Kind::Hull { .. })
    }

    /// Do the hull `g` at `pose` and the obstacle overlap (GJK)?
    pub fn intersects(&self, g: &FastHull, pose: &Pose) -> bool {
        let pos12 = pose.inverse() * self.pose;
        match &self.kind {
            Kind::Box { cuboid, .. } => intersection_test_support_map_support_map(&pos12, g, cuboid),
            Kind::Cylinder { cylinder } => intersection_test_support_map_support_map(&pos12, g, cylinder),
            // The ball as its centre: overlap iff the centre is within the radius of the hull.
            Kind::Sphere { ball } => certified_distance(&pos12, g, &PointShape) <= ball.radius,
            Kind::Hull { hull, .. } => intersection_test_support_map_support_map(&pos12, g, &**hull),
        }
    }

    /// A lower bound on the distance between the hull `g` at `pose` and the obstacle (0 when
    /// they overlap): [`certified_distance`].
    pub fn distance(&self, g: &FastHull, pose: &Pose) -> f64 {
        let pos12 = pose.inverse() * self.pose;
        match &self.kind {
            Kind::Box { cuboid, .. } => certified_distance(&pos12, g, cuboid),
            Kind::Cylinder { cylinder } => certified_distance(&pos12, g, cylinder),
            Kind::Sphere { ball } => (certified_distance(&pos12, g, &PointShape) - ball.radius).max(0.0),
            Kind::Hull { hull, .. } => certified_distance(&pos12, g, &**hull),
        }
    }
}

/// A point as a support map (for GJK between a hull and a ball's centre); placed by the pose it
/// is given with, so build it at the origin of its frame.
struct PointShape;

impl SupportMap for PointShape {
    #[inline]
    fn local_support_point(&self, _dir: Vector) -> Vector {
        Vector::ZERO
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use parry3d_f64::query;
    use parry3d_f64::shape::SharedShape;

    fn spec(shape: ShapeSpec, yaw: f64) -> ObjectSpec {
        ObjectSpec { id: "o".into(), label: "o".into(), shape, center: [0.3, -0.2, 0.5], yaw, obstacle: true }
    }

    #[test]
    fn point_distances_match_parry() {
        let mut rng = Rng::new(9);
        let cube: Vec<[f64; 3]> =
            (0..30).map(|_| [rng.range(-0.1, 0.1), rng.range(-0.2, 0.2), rng.range(-0.05, 0.1)]).collect();
        let specs = [
            spec(ShapeSpec::Box { size: [0.4, 0.1, 0.3] }, 0.7),
            spec(ShapeSpec::Cylinder { radius: 0.05, height: 0.3 }, 0.3),
            spec(ShapeSpec::Sphere { radius: 0.12 }, 0.0),
            spec(ShapeSpec::ConvexMesh { vertices: cube }, -0.4),
        ];
        for (k, s) in specs.iter().enumerate() {
            let g = ObstacleGeom::new(0, s).expect("geom");
            let (shape, pose) = crate::world::arm::shape_of(s).expect("shape");
            for _ in 0..3000 {
                let p = Vector::new(rng.range(-0.5, 1.0), rng.range(-0.8, 0.5), rng.range(0.0, 1.0));
                let exact = shape.distance_to_point(&pose, p, true);
                let inside = shape.contains_point(&pose, p);
                let ours = g.point_distance(p);
                assert!(ours <= exact + 1e-9, "kind {k}: bound {ours} above distance {exact} at {p:?}");
                assert_eq!(ours <= 1e-12, inside || exact < 1e-12, "kind {k}: inside at {p:?}: {ours} vs {exact}");
                if k < 3 {
                    assert!(inside || (ours - exact).abs() < 1e-9, "kind {k}: {ours} vs {exact} at {p:?}");
                }
                assert!(g.aabb_distance(p) <= exact + 1e-12);
            }
        }
    }

    #[test]
    fn gjk_queries_match_parry() {
        let mut rng = Rng::new(10);
        let pts: Vec<Vector> = (0..200)
            .map(|_| Vector::new(rng.normal(), rng.normal(), rng.normal()).normalize() * Vector::new(0.05, 0.04, 0.1))
            .collect();
        let poly = ConvexPolyhedron::from_convex_hull(&pts).expect("hull");
        let fast = FastHull::new(&poly);
        let link = SharedShape::new(poly);
        let mesh: Vec<[f64; 3]> =
            (0..20).map(|_| [rng.range(-0.1, 0.1), rng.range(-0.1, 0.1), rng.range(-0.1, 0.1)]).collect();
        let specs = [
            spec(ShapeSpec::Box { size: [0.4, 0.1, 0.3] }, 0.7),
            spec(ShapeSpec::Cylinder { radius: 0.05, height: 0.3 }, 0.3),
            spec(ShapeSpec::Sphere { radius: 0.12 }, 0.0),
            spec(ShapeSpec::ConvexMesh { vertices: mesh }, -0.4),
        ];
        for (k, s) in specs.iter().enumerate() {
            let g = ObstacleGeom::new(0, s).expect("geom");
            let (shape, pose) = crate::world::arm::shape_of(s).expect("shape");
            let (mut hits, mut misses) = (0, 0);
            for _ in 0..2000 {
                let at = Pose::from_parts(
                    Vector::new(rng.range(0.0, 0.6), rng.range(-0.5, 0.1), rng.range(0.2, 0.8)),
                    Rotation::from_scaled_axis(Vector::new(rng.normal(), rng.normal(), rng.normal())),
                );
                let want = query::distance(&at, &*link, &pose, &*shape).expect("distance").distance;
                let hit = query::intersection_test(&at, &*link, &pose, &*shape).expect("intersection").intersecting;
                let d = g.distance(&fast, &at);
                let (lower, upper) = g.gap_bounds(&fast, &at, at.transform_point(Vector::ZERO));
                assert!(lower <= want + 1e-9, "kind {k}: gap {lower} above the distance {want}");
                let tol = if k == 1 { 3e-5 } else { 1e-7 }; // parry's GJK stops up to ~1e-5 m above a cylinder
                assert!(upper >= want - tol || (upper <= 0.0 && hit), "kind {k}: upper {upper} below {want}");
                assert!(
                    d <= want + 1e-9 && d <= upper.max(0.0) + 1e-12,
                    "kind {k}: distance {d} above {want} or {upper}"
                );
                assert!(d >= want - 3e-5, "kind {k}: distance {d} far below parry's {want}");
                if want > 1e-6 || hit {
                    assert_eq!(g.intersects(&fast, &at), hit, "kind {k}: intersection at distance {want}");
                }
                if hit {
                    hits += 1;
                } else {
                    misses += 1;
                }
            }
            assert!(hits > 50 && misses > 50, "kind {k}: {hits} hits, {misses} misses");
        }
    }
}
