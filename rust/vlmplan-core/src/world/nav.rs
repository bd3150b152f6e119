//! Collision world of a disc robot on the floor plane (navigation).
//!
//! Every object with `obstacle = true` blocks the robot by its footprint over its whole height:
//! a box by its (yawed) rectangle, a cylinder or sphere by its circle, a mesh by the 2-D convex
//! hull of its vertices. Footprints are parry2d shapes in a BVH. The robot, a disc of radius `r`
//! at (x, y), collides when the distance from its centre to a footprint is below `r`; a motion
//! collides when the distance from the *segment* to a footprint is below `r` (an exact swept-disc
//! check, no discretisation). The disc must also stay inside the floor bounds.
//!
//! Motion checks are the planners' hot path: they use the footprints as plain geometry
//! ([`Outline`]: a circle or a convex polygon) with closed-form segment distances instead of
//! parry's general GJK query, after the same BVH broad phase. Configuration checks (and every
//! re-check of a returned path) keep using parry's point queries, so the two implementations
//! check each other in the tests.

use parry2d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry2d_f64::shape::{Ball, ConvexPolygon, Cuboid, SharedShape};

use crate::error::{PlanError, Result};
use crate::scene::{validate_objects, ObjectSpec, ShapeSpec};
use crate::validity::Validator;

struct Footprint {
    id: String,
    shape: SharedShape,
    pose: Pose,
    obstacle: bool,
}

/// A footprint as plain geometry, for the swept-disc motion test.
#[derive(Debug, Clone)]
enum Outline {
    Circle {
        center: [f64; 2],
        radius: f64,
    },
    /// A convex polygon, vertices counter-clockwise (boxes and meshes).
    Polygon {
        vertices: Vec<[f64; 2]>,
    },
}

/// Motions must clear obstacles by this much more than the radius: the closed-form motion test
/// and parry's point test round differently, and a motion accepted by one must never hold a
/// point rejected by the other.
const MOTION_MARGIN: f64 = 1e-9;

#[inline]
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// Squared distance from `p` to the segment a→b.
#[inline]
fn point_segment_dist2(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = sub(b, a);
    let ap = sub(p, a);
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 { ((ap[0] * d[0] + ap[1] * d[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let (x, y) = (ap[0] - t * d[0], ap[1] - t * d[1]);
    x * x + y * y
}

impl Outline {
    /// `true` when the segment a→b stays at least `clearance` (> 0) away from the outline.
    fn segment_clear(&self, a: [f64; 2], b: [f64; 2], clearance: f64) -> bool {
        match self {
            Outline::Circle { center, radius } => {
                let r = clearance + radius;
                point_segment_dist2(*center, a, b) >= r * r
            }
            Outline::Polygon { vertices } => {
                if segment_meets_polygon(vertices, a, b) {
                    return false;
                }
                // Two disjoint convex sets in the plane are nearest at a vertex of one of them:
                // a polygon vertex against the segment, or a segment end against a polygon edge.
                let c2 = clearance * clearance;
                let n = vertices.len();
                (0..n).all(|k| {
                    let (p, q) = (vertices[k], vertices[(k + 1) % n]);
                    point_segment_dist2(p, a, b) >= c2
                        && point_segment_dist2(a, p, q) >= c2
                        && point_segment_dist2(b, p, q) >= c2
                })
            }
        }
    }
}

/// Does the segment a→b touch the convex polygon (vertices counter-clockwise)? Cyrus–Beck
/// clipping of the segment's parameter interval against each edge's inner half-plane.
fn segment_meets_polygon(vertices: &[[f64; 2]], a: [f64; 2], b: [f64; 2]) -> bool {
    let d = sub(b, a);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let n = vertices.len();
    for k in 0..n {
        let (v, w) = (vertices[k], vertices[(k + 1) % n]);
        let e = sub(w, v);
        // Inside the edge's half-plane where cross(e, p − v) >= 0; along the segment that is
        // f0 + t·fd >= 0.
        let f0 = cross(e, sub(a, v));
        let fd = cross(e, d);
        if fd == 0.0 {
            if f0 < 0.0 {
                return false;
            }
        } else {
            let t = -f0 / fd;
            if fd > 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// The outline of an object's footprint (see [`footprint_of`] for the shapes' conventions).
fn outline_of(o: &ObjectSpec, shape: &SharedShape) -> Outline {
    let c = [o.center[0], o.center[1]];
    let mut vertices: Vec<[f64; 2]> = match &o.shape {
        ShapeSpec::Cylinder { radius, .. } | ShapeSpec::Sphere { radius } => {
            return Outline::Circle { center: c, radius: *radius };
        }
        ShapeSpec::Box { size } => {
            let (s, co) = (o.yaw.sin(), o.yaw.cos());
            let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
            [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]
                .iter()
                .map(|v| [c[0] + co * v[0] - s * v[1], c[1] + s * v[0] + co * v[1]])
                .collect()
        }
        ShapeSpec::ConvexMesh { .. } => match shape.as_convex_polygon() {
            // The hull is already turned by the yaw; its pose is the centre.
            Some(poly) => poly.points().iter().map(|p| [c[0] + p.x, c[1] + p.y]).collect(),
            // `footprint_of` makes every mesh a convex polygon; an empty outline would block
            // every motion (conservative) rather than none.
            None => Vec::new(),
        },
    };
    let area2: f64 = (0..vertices.len()).map(|k| cross(vertices[k], vertices[(k + 1) % vertices.len()])).sum();
    if area2 < 0.0 {
        vertices.reverse();
    }
    Outline::Polygon { vertices }
}

/// Most obstacles for which [`NavWorld`] scans the obstacles' boxes instead of walking its BVH.
const LINEAR_SCAN_OBSTACLES: usize = 64;

/// A disc robot among object footprints.
pub struct NavWorld {
    footprints: Vec<Footprint>,
    /// Indices into `footprints` of the obstacles, in BVH leaf order.
    obstacle_index: Vec<usize>,
    /// The obstacles' outlines, in BVH leaf order.
    outlines: Vec<Outline>,
    bvh: Bvh,
    /// The obstacles' footprint boxes `[min x, min y, max x, max y]`, in BVH leaf order: with
    /// few obstacles a scan of these finds the candidates faster than the BVH's traversal.
    boxes: Vec<[f64; 4]>,
    radius: f64,
    /// Floor bounds.
    floor_lower: [f64; 2],
    floor_upper: [f64; 2],
    /// Where the disc centre may be: the floor shrunk by the radius.
    lower: [f64; 2],
    upper: [f64; 2],
}

fn footprint_of(o: &ObjectSpec) -> Result<(SharedShape, Pose)> {
    let c = Vector::new(o.center[0], o.center[1]);
    Ok(match &o.shape {
        ShapeSpec::Box { size } => {
            (SharedShape::new(Cuboid::new(Vector::new(size[0] / 2.0, size[1] / 2.0))), Pose::new(c, o.yaw))
        }
        ShapeSpec::Cylinder { radius, .. } | ShapeSpec::Sphere { radius } => {
            (SharedShape::new(Ball::new(*radius)), Pose::new(c, 0.0))
        }
        ShapeSpec::ConvexMesh { vertices } => {
            let (s, co) = (o.yaw.sin(), o.yaw.cos());
            let pts: Vec<Vector> =
                vertices.iter().map(|v| Vector::new(co * v[0] - s * v[1], s * v[0] + co * v[1])).collect();
            let poly = ConvexPolygon::from_convex_hull(&pts).ok_or_else(|| {
                PlanError::InvalidScene(format!(
                    "object '{}': the mesh's vertices have no 2-D footprint (they are collinear seen from above)",
                    o.id
                ))
            })?;
            (SharedShape::new(poly), Pose::new(c, 0.0))
        }
    })
}

impl NavWorld {
    /// Builds the world. `bounds = ([xmin, ymin], [xmax, ymax])`.
    pub fn new(objects: &[ObjectSpec], bounds: ([f64; 2], [f64; 2]), robot_radius: f64) -> Result<Self> {
        validate_objects(objects)?;
        let (lo, hi) = bounds;
        if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite()) && hi[0] > lo[0] && hi[1] > lo[1]) {
            return Err(PlanError::InvalidScene(format!(
                "bounds must be finite with xmax > xmin and ymax > ymin, got {lo:?}..{hi:?}"
            )));
        }
        if !(robot_radius.is_finite() && robot_radius > 0.0) {
            return Err(PlanError::InvalidSettings(format!(
                "robot_radius must be positive and finite, got {robot_radius}"
            )));
        }
        let width = (hi[0] - lo[0]).min(hi[1] - lo[1]);
        if 2.0 * robot_radius >= width {
            return Err(PlanError::InvalidSettings(format!(
                "robot_radius {robot_radius} m does not fit the floor ({:.3} m × {:.3} m); use a radius below {:.3} m",
                hi[0] - lo[0],
                hi[1] - lo[1],
                width / 2.0
            )));
        }
        let mut footprints = Vec::with_capacity(objects.len());
        let mut outlines = Vec::new();
        for o in objects {
            let (shape, pose) = footprint_of(o)?;
            if o.obstacle {
                outlines.push(outline_of(o, &shape));
            }
            footprints.push(Footprint { id: o.id.clone(), shape, pose, obstacle: o.obstacle });
        }
        let obstacle_index: Vec<usize> = (0..footprints.len()).filter(|&i| footprints[i].obstacle).collect();
        let aabbs: Vec<Aabb> =
            obstacle_index.iter().map(|&i| footprints[i].shape.compute_aabb(&footprints[i].pose)).collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);
        let boxes = aabbs.iter().map(|a| [a.mins.x, a.mins.y, a.maxs.x, a.maxs.y]).collect();
        Ok(NavWorld {
            boxes,
            footprints,
            obstacle_index,
            outlines,
            bvh,
            radius: robot_radius,
            floor_lower: lo,
            floor_upper: hi,
            lower: [lo[0] + robot_radius, lo[1] + robot_radius],
            upper: [hi[0] - robot_radius, hi[1] - robot_radius],
        })
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    pub fn floor_bounds(&self) -> ([f64; 2], [f64; 2]) {
        (self.floor_lower, self.floor_upper)
    }

    /// Whether `test` holds for every obstacle (BVH leaf index) whose box meets `query`
    /// (boxes touching count): a scan of the boxes for a few obstacles, else the BVH.
    #[inline]
    fn all_near(&self, query: &Aabb, mut test: impl FnMut(usize) -> bool) -> bool {
        if self.boxes.len() > LINEAR_SCAN_OBSTACLES {
            return self.bvh.intersect_aabb(query).all(|leaf| test(leaf as usize));
        }
        let (lo, hi) = (query.mins, query.maxs);
        self.boxes
            .iter()
            .enumerate()
            .filter(|(_, b)| b[0] <= hi.x && b[1] <= hi.y && lo.x <= b[2] && lo.y <= b[3])
            .all(|(k, _)| test(k))
    }

    fn inside(&self, q: &[f64]) -> bool {
        q[0] >= self.lower[0] && q[0] <= self.upper[0] && q[1] >= self.lower[1] && q[1] <= self.upper[1]
    }

    /// Everything in collision at `q` (as [`super::ArmWorld::collisions`]): the ids of the
    /// obstacles the disc touches; empty when free.
    pub fn collisions(&self, q: &[f64]) -> Vec<String> {
        let p = Vector::new(q[0], q[1]);
        let query_box = Aabb::new(p, p).loosened(self.radius);
        let mut out: Vec<usize> = self
            .bvh
            .intersect_aabb(&query_box)
            .map(|leaf| self.obstacle_index[leaf as usize])
            .filter(|&i| {
                let f = &self.footprints[i];
                f.shape.distance_to_point(&f.pose, p, true) < self.radius
            })
            .collect();
        out.sort_unstable();
        out.into_iter().map(|i| self.footprints[i].id.clone()).collect()
    }

    /// For every object (obstacle or not), in declaration order: (id, distance from the robot's
    /// disc to the object's footprint). Negative when they overlap (down to `-radius`).
    pub fn distances(&self, q: &[f64]) -> Vec<(String, f64)> {
        let p = Vector::new(q[0], q[1]);
        self.footprints
            .iter()
            .map(|f| (f.id.clone(), f.shape.distance_to_point(&f.pose, p, true) - self.radius))
            .collect()
    }

    /// For every object: how the base trail (x, y), densified to `resolution`, relates to it.
    pub fn trail_clearances(&self, trail: &[f64], resolution: f64) -> Vec<crate::features::ObjectClearance> {
        let dense = crate::path::densify(trail, 2, resolution);
        self.footprints
            .iter()
            .map(|f| {
                crate::features::summarize(
                    &f.id,
                    dense.chunks_exact(2).map(|q| {
                        let d = f.shape.distance_to_point(&f.pose, Vector::new(q[0], q[1]), true);
                        (d - self.radius, d == 0.0)
                    }),
                )
            })
            .collect()
    }

    /// Distance from the disc centre to the nearest obstacle footprint, minus the radius
    /// (`f64::INFINITY` when there are no obstacles).
    pub fn clearance(&self, q: &[f64]) -> f64 {
        let p = Vector::new(q[0], q[1]);
        self.obstacle_index
            .iter()
            .map(|&i| {
                let f = &self.footprints[i];
                f.shape.distance_to_point(&f.pose, p, true) - self.radius
            })
            .fold(f64::INFINITY, f64::min)
    }
}

impl Validator for NavWorld {
    fn dim(&self) -> usize {
        2
    }
    fn lower(&self) -> &[f64] {
        &self.lower
    }
    fn upper(&self) -> &[f64] {
        &self.upper
    }

    fn is_free(&self, q: &[f64]) -> bool {
        if !self.inside(q) {
            return false;
        }
        let p = Vector::new(q[0], q[1]);
        let query_box = Aabb::new(p, p).loosened(self.radius);
        self.all_near(&query_box, |leaf| {
            let f = &self.footprints[self.obstacle_index[leaf]];
            f.shape.distance_to_point(&f.pose, p, true) >= self.radius
        })
    }

    /// Closed-form swept-disc tests: a few hundred instructions a motion.
    fn cheap_motion_checks(&self) -> bool {
        true
    }

    fn is_free_motion(&self, a: &[f64], b: &[f64]) -> bool {
        // The free region of the centre is a rectangle (convex): both ends inside => segment inside.
        if !self.inside(a) || !self.inside(b) {
            return false;
        }
        let pa = Vector::new(a[0], a[1]);
        let pb = Vector::new(b[0], b[1]);
        let query_box = Aabb::new(pa.min(pb), pa.max(pb)).loosened(self.radius);
        let clearance = self.radius + MOTION_MARGIN;
        let (a, b) = ([a[0], a[1]], [b[0], b[1]]);
        self.all_near(&query_box, |leaf| self.outlines[leaf].segment_clear(a, b, clearance))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(id: &str, shape: ShapeSpec, center: [f64; 3], yaw: f64) -> ObjectSpec {
        ObjectSpec { id: id.into(), label: id.into(), shape, center, yaw, obstacle: true }
    }

    fn world(objects: Vec<ObjectSpec>, r: f64) -> NavWorld {
        NavWorld::new(&objects, ([0.0, 0.0], [10.0, 8.0]), r).expect("valid world")
    }

    #[test]
    fn disc_against_box_matches_analytic_distance() {
        // Box 2 × 1 centred at (5, 4): faces at x = 4 and 6, y = 3.5 and 4.5.
        let w = world(vec![obj("table", ShapeSpec::Box { size: [2.0, 1.0, 0.8] }, [5.0, 4.0, 0.4], 0.0)], 0.3);
        let d = |x: f64, y: f64| w.distances(&[x, y])[0].1;
        assert!((d(6.5, 4.0) - 0.2).abs() < 1e-12); // 0.5 from the face, minus the radius
        assert!((d(5.0, 5.5) - 0.7).abs() < 1e-12);
        // corner: distance to (6, 4.5)
        assert!((d(7.0, 5.5) - (2f64.sqrt() - 0.3)).abs() < 1e-12);
        assert!(w.is_free(&[6.31, 4.0]));
        assert!(!w.is_free(&[6.29, 4.0]));
        assert_eq!(w.collisions(&[6.29, 4.0]), vec!["table".to_string()]);
    }

    #[test]
    fn yawed_box_footprint_rotates() {
        // A 4 × 0.2 bar turned 90°: it now spans y in [2, 6] at x = 5.
        let w = world(
            vec![obj("bar", ShapeSpec::Box { size: [4.0, 0.2, 1.0] }, [5.0, 4.0, 0.5], std::f64::consts::FRAC_PI_2)],
            0.1,
        );
        assert!(!w.is_free(&[5.0, 5.8]));
        assert!(w.is_free(&[6.5, 4.0]));
        assert!((w.distances(&[5.0, 6.5])[0].1 - 0.4).abs() < 1e-9);
    }

    #[test]
    fn disc_against_cylinder_and_sphere() {
        let w = world(
            vec![
                obj("column", ShapeSpec::Cylinder { radius: 0.25, height: 2.5 }, [2.0, 6.0, 1.25], 0.0),
                obj("ball", ShapeSpec::Sphere { radius: 0.3 }, [7.0, 2.0, 0.3], 0.0),
            ],
            0.2,
        );
        let dist = w.distances(&[3.0, 6.0]);
        assert!((dist[0].1 - 0.55).abs() < 1e-12);
        assert!(w.is_free(&[2.0 + 0.451, 6.0]));
        assert!(!w.is_free(&[2.0 + 0.449, 6.0]));
        assert!(!w.is_free(&[7.0, 2.49]));
        assert!(w.is_free(&[7.0, 2.51]));
    }

    #[test]
    fn swept_disc_is_exact() {
        // A column at (5, 4) r = 0.2, robot r = 0.3: a segment at y = 4 + 0.5 + eps passes.
        let w = world(vec![obj("column", ShapeSpec::Cylinder { radius: 0.2, height: 2.0 }, [5.0, 4.0, 1.0], 0.0)], 0.3);
        assert!(w.is_free_motion(&[1.0, 4.501], &[9.0, 4.501]));
        assert!(!w.is_free_motion(&[1.0, 4.499], &[9.0, 4.499]));
        // both ends free, middle blocked: a discretised check at 1 m would miss it
        assert!(w.is_free(&[4.0, 4.0]) && w.is_free(&[6.0, 4.0]));
        assert!(!w.is_free_motion(&[4.0, 4.0], &[6.0, 4.0]));
    }

    #[test]
    fn closed_form_motion_test_agrees_with_parry_distance() {
        use crate::rng::Rng;
        use parry2d_f64::query;
        use parry2d_f64::shape::Segment;
        let verts = vec![[-0.5, -0.2, 0.0], [0.6, 0.0, 0.0], [0.1, 0.7, 0.0], [-0.3, 0.4, 1.0]];
        let objects = vec![
            obj("table", ShapeSpec::Box { size: [1.4, 0.8, 0.8] }, [3.0, 3.0, 0.4], 0.0),
            obj("bar", ShapeSpec::Box { size: [2.0, 0.3, 1.0] }, [6.5, 5.0, 0.5], 0.7),
            obj("column", ShapeSpec::Cylinder { radius: 0.3, height: 2.0 }, [7.0, 2.0, 1.0], 0.0),
            obj("vase", ShapeSpec::ConvexMesh { vertices: verts }, [2.5, 6.0, 0.5], -1.1),
        ];
        let w = world(objects, 0.3);
        let mut rng = Rng::new(5);
        let (mut free, mut blocked) = (0, 0);
        for _ in 0..20_000 {
            let a = [rng.range(0.3, 9.7), rng.range(0.3, 7.7)];
            let len = rng.range(0.0, 3.0);
            let th = rng.range(0.0, std::f64::consts::TAU);
            let b = [(a[0] + len * th.cos()).clamp(0.3, 9.7), (a[1] + len * th.sin()).clamp(0.3, 7.7)];
            let seg = Segment::new(Vector::new(a[0], a[1]), Vector::new(b[0], b[1]));
            let d = w
                .obstacle_index
                .iter()
                .map(|&i| {
                    let f = &w.footprints[i];
                    query::distance(&Pose::identity(), &seg, &f.pose, &*f.shape).expect("supported shapes").distance
                })
                .fold(f64::INFINITY, f64::min);
            // Away from the boundary (GJK's tolerance), both must agree.
            if (d - 0.3).abs() > 1e-6 {
                assert_eq!(w.is_free_motion(&a, &b), d > 0.3, "segment {a:?} -> {b:?}, parry distance {d}");
                if d > 0.3 {
                    free += 1;
                } else {
                    blocked += 1;
                }
            }
        }
        assert!(free > 1000 && blocked > 1000, "{free} free, {blocked} blocked");
    }

    /// The box scan (few obstacles) and the BVH (many) find the same answers as testing every
    /// obstacle.
    #[test]
    fn box_scan_and_bvh_agree_with_testing_every_obstacle() {
        use crate::rng::Rng;
        let mut rng = Rng::new(12);
        let objects: Vec<ObjectSpec> = (0..LINEAR_SCAN_OBSTACLES + 30)
            .map(|i| {
                let c = [rng.range(0.0, 10.0), rng.range(0.0, 8.0), 0.5];
                let shape = if i % 2 == 0 {
                    ShapeSpec::Box { size: [rng.range(0.05, 0.6), rng.range(0.05, 0.6), 1.0] }
                } else {
                    ShapeSpec::Cylinder { radius: rng.range(0.05, 0.3), height: 1.0 }
                };
                obj(&format!("o{i}"), shape, c, rng.range(0.0, 3.0))
            })
            .collect();
        for n in [12, objects.len()] {
            let w = world(objects[..n].to_vec(), 0.2);
            assert_eq!(w.boxes.len() > LINEAR_SCAN_OBSTACLES, n > LINEAR_SCAN_OBSTACLES);
            let clearance = w.radius + MOTION_MARGIN;
            let (mut free, mut blocked) = (0, 0);
            for _ in 0..5000 {
                let a = [rng.range(0.2, 9.8), rng.range(0.2, 7.8)];
                let b = [(a[0] + rng.range(-1.5, 1.5)).clamp(0.2, 9.8), (a[1] + rng.range(-1.5, 1.5)).clamp(0.2, 7.8)];
                let every = w.outlines.iter().all(|o| o.segment_clear(a, b, clearance));
                assert_eq!(w.is_free_motion(&a, &b), every, "{n} obstacles: {a:?} -> {b:?}");
                let p = Vector::new(a[0], a[1]);
                let state = w.footprints.iter().all(|f| f.shape.distance_to_point(&f.pose, p, true) >= w.radius);
                assert_eq!(w.is_free(&a), state, "{n} obstacles: {a:?}");
                if every {
                    free += 1;
                } else {
                    blocked += 1;
                }
            }
            assert!(free > 300 && blocked > 300, "{n} obstacles: {free} free, {blocked} blocked");
        }
    }

    #[test]
    fn bounds_and_non_obstacles() {
        let mut rug = obj("rug", ShapeSpec::Box { size: [3.0, 2.0, 0.01] }, [5.0, 4.0, 0.005], 0.0);
        rug.obstacle = false;
        let w = world(vec![rug], 0.3);
        assert!(w.is_free(&[5.0, 4.0]));
        assert!(w.distances(&[5.0, 4.0])[0].1 < 0.0);
        assert!(!w.is_free(&[0.29, 4.0]));
        assert!(w.is_free(&[0.31, 4.0]));
        assert!(!w.is_free_motion(&[5.0, 4.0], &[9.8, 4.0]));
    }

    #[test]
    fn mesh_footprint_is_hull_of_projection() {
        // A tetrahedron-ish vase whose footprint is the triangle (±0.5, 0), (0, 0.5) around (5, 4).
        let verts = vec![[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.1, 1.0]];
        let w = world(vec![obj("vase", ShapeSpec::ConvexMesh { vertices: verts }, [5.0, 4.0, 0.5], 0.0)], 0.1);
        assert!((w.distances(&[5.0, 3.0])[0].1 - 0.9).abs() < 1e-9);
        assert!(!w.is_free(&[5.0, 4.2]));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let o = obj("t", ShapeSpec::Box { size: [1.0, 1.0, 1.0] }, [5.0, 4.0, 0.5], 0.0);
        assert!(matches!(
            NavWorld::new(std::slice::from_ref(&o), ([0.0, 0.0], [10.0, 8.0]), 5.0),
            Err(PlanError::InvalidSettings(_))
        ));
        assert!(matches!(
            NavWorld::new(&[o.clone(), o.clone()], ([0.0, 0.0], [10.0, 8.0]), 0.3),
            Err(PlanError::InvalidScene(_))
        ));
        let mut bad = o;
        bad.shape = ShapeSpec::Box { size: [1.0, f64::NAN, 1.0] };
        assert!(matches!(NavWorld::new(&[bad], ([0.0, 0.0], [10.0, 8.0]), 0.3), Err(PlanError::InvalidScene(_))));
    }
}
