//! Collision world of a serial arm (the Franka Panda) mounted on a support among scene objects.
//!
//! A configuration is free when every joint is within its limits, no collision link overlaps
//! an obstacle (parry intersection tests on the links' convex hulls, broad phase through a BVH of
//! the obstacles' AABBs), and no checked pair of links overlaps (self-collision). The base link
//! is not checked against the support it stands on: every obstacle whose top face is within
//! [`SUPPORT_TOLERANCE`] of the base height and under the base point. Motions are checked at
//! `resolution` (radians, Euclidean in joint space) in bisection order.

use std::cell::RefCell;

use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Cuboid, Cylinder, RoundShape, SharedShape};

use crate::error::{PlanError, Result};
use crate::robot::ArmModel;
use crate::scene::{validate_objects, ObjectSpec, ShapeSpec};
use crate::validity::{discretized_motion_free, Validator};

/// How far (m) below or above the base an obstacle's top face may be for it to count as the support.
pub const SUPPORT_TOLERANCE: f64 = 0.01;

/// Most collision links an arm may have.
pub const MAX_LINKS: usize = 32;

struct Obstacle {
    id: String,
    shape: SharedShape,
    pose: Pose,
    obstacle: bool,
}

/// Builds the parry shape and pose of a scene object (3-D).
pub fn shape_of(o: &ObjectSpec) -> Result<(SharedShape, Pose)> {
    let c = Vector::new(o.center[0], o.center[1], o.center[2]);
    let yaw = Rotation::from_rotation_z(o.yaw);
    Ok(match &o.shape {
        ShapeSpec::Box { size } => {
            (SharedShape::new(Cuboid::new(Vector::new(size[0], size[1], size[2]) / 2.0)), Pose::from_parts(c, yaw))
        }
        // parry's cylinders stand along y: turn them upright.
        ShapeSpec::Cylinder { radius, height } => (
            SharedShape::new(Cylinder::new(height / 2.0, *radius)),
            Pose::from_parts(c, yaw * Rotation::from_rotation_x(std::f64::consts::FRAC_PI_2)),
        ),
        ShapeSpec::Sphere { radius } => (SharedShape::new(Ball::new(*radius)), Pose::from_parts(c, yaw)),
        ShapeSpec::ConvexMesh { vertices } => {
            let pts: Vec<Vector> = vertices.iter().map(|v| Vector::new(v[0], v[1], v[2])).collect();
            let hull = SharedShape::convex_hull(&pts).ok_or_else(|| {
                PlanError::InvalidScene(format!("object '{}': the mesh's vertices do not span a volume", o.id))
            })?;
            (hull, Pose::from_parts(c, yaw))
        }
    })
}

/// An arm at a fixed base among obstacles.
pub struct ArmWorld {
    model: ArmModel,
    base: Pose,
    objects: Vec<Obstacle>,
    obstacle_index: Vec<usize>,
    bvh: Bvh,
    /// World AABB of each object.
    aabbs: Vec<Aabb>,
    /// Indices into `objects` of the supports (not checked against the base link).
    supports: Vec<usize>,
    /// Each collision link's bounding sphere (centre in the link frame, radius): a cheap
    /// prefilter before the exact hull tests (a hull's AABB costs a pass over its vertices).
    link_spheres: Vec<(Vector, f64)>,
    /// Each collision link's bounding box in its own frame (an oriented box in the world) as a
    /// cuboid and its offset from the link frame: a second, tighter prefilter (box–box SAT).
    link_boxes: Vec<(Vector, Pose)>,
    /// Each object's prefilter box: its world AABB as a cuboid and the pose of that cuboid
    /// (the box itself for box objects).
    object_boxes: Vec<(Cuboid, Pose)>,
    /// The link hulls dilated by `margin` (round hulls), for the interior points of motions.
    padded_links: Vec<SharedShape>,
    /// The true link hulls (the same shapes as the model's collision links).
    link_shapes: Vec<SharedShape>,
    margin: f64,
    resolution: f64,
}

thread_local! {
    static POSES: RefCell<Vec<Pose>> = const { RefCell::new(Vec::new()) };
}

impl ArmWorld {
    /// `base` is the arm's base position; `base_yaw` turns it about z. Motions are checked every
    /// `resolution` radians; between their end points the links must keep `margin` metres from
    /// obstacles (and `2 · margin` from each other), so that the motion between two checked
    /// configurations stays free (see [`ArmWorld::is_free_motion`]).
    pub fn new(
        model: ArmModel,
        objects: &[ObjectSpec],
        base: [f64; 3],
        base_yaw: f64,
        resolution: f64,
        margin: f64,
    ) -> Result<Self> {
        validate_objects(objects)?;
        if !(base.iter().all(|v| v.is_finite()) && base_yaw.is_finite()) {
            return Err(PlanError::InvalidSettings(format!("arm base must be finite, got {base:?} yaw {base_yaw}")));
        }
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(PlanError::InvalidSettings(format!("resolution must be positive, got {resolution}")));
        }
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(PlanError::InvalidSettings(format!("margin must be >= 0 metres, got {margin}")));
        }
        let mut built = Vec::with_capacity(objects.len());
        for o in objects {
            let (shape, pose) = shape_of(o)?;
            built.push(Obstacle { id: o.id.clone(), shape, pose, obstacle: o.obstacle });
        }
        let obstacle_index: Vec<usize> = (0..built.len()).filter(|&i| built[i].obstacle).collect();
        let all_aabbs: Vec<Aabb> = built.iter().map(|o| o.shape.compute_aabb(&o.pose)).collect();
        let aabbs: Vec<Aabb> = obstacle_index.iter().map(|&i| all_aabbs[i]).collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);
        let supports = obstacle_index
            .iter()
            .zip(&aabbs)
            .filter(|(_, a)| {
                (a.maxs.z - base[2]).abs() <= SUPPORT_TOLERANCE
                    && base[0] >= a.mins.x
                    && base[0] <= a.maxs.x
                    && base[1] >= a.mins.y
                    && base[1] <= a.maxs.y
            })
            .map(|(&i, _)| i)
            .collect();
        if model.collision_links().len() > MAX_LINKS {
            return Err(PlanError::InvalidRobot(format!(
                "the arm has {} collision links; at most {MAX_LINKS} are supported",
                model.collision_links().len()
            )));
        }
        let base_pose = Pose::from_parts(Vector::new(base[0], base[1], base[2]), Rotation::from_rotation_z(base_yaw));
        let link_spheres = model
            .collision_links()
            .iter()
            .map(|l| {
                let b = l.shape.compute_local_bounding_sphere();
                (b.center, b.radius)
            })
            .collect();
        let link_boxes = model
            .collision_links()
            .iter()
            .map(|l| {
                let b = l.shape.compute_local_aabb();
                (b.half_extents(), Pose::from_translation(b.center()))
            })
            .collect();
        let object_boxes = objects
            .iter()
            .zip(&built)
            .zip(&all_aabbs)
            .map(|((spec, o), a)| match spec.shape {
                ShapeSpec::Box { size } => (Cuboid::new(Vector::new(size[0], size[1], size[2]) / 2.0), o.pose),
                _ => (Cuboid::new(a.half_extents()), Pose::from_translation(a.center())),
            })
            .collect();
        let link_shapes: Vec<SharedShape> = model.collision_links().iter().map(|l| l.shape.clone()).collect();
        let padded_links = model
            .collision_links()
            .iter()
            .map(|l| match l.shape.as_convex_polyhedron() {
                Some(hull) if margin > 0.0 => {
                    SharedShape::new(RoundShape { inner_shape: hull.clone(), border_radius: margin })
                }
                _ => l.shape.clone(),
            })
            .collect();
        Ok(ArmWorld {
            model,
            base: base_pose,
            objects: built,
            obstacle_index,
            bvh,
            aabbs: all_aabbs,
            supports,
            link_spheres,
            link_boxes,
            object_boxes,
            padded_links,
            link_shapes,
            margin,
            resolution,
        })
    }

    pub fn model(&self) -> &ArmModel {
        &self.model
    }
    pub fn base(&self) -> &Pose {
        &self.base
    }
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    pub fn margin(&self) -> f64 {
        self.margin
    }
    /// Ids of the objects the base stands on.
    pub fn support_ids(&self) -> Vec<String> {
        self.supports.iter().map(|&i| self.objects[i].id.clone()).collect()
    }

    fn within_limits(&self, q: &[f64]) -> bool {
        q.iter().zip(self.model.lower().iter().zip(self.model.upper())).all(|(v, (lo, hi))| v >= lo && v <= hi)
    }

    /// Runs `f` with the world pose of every collision link at `q`.
    fn with_poses<R>(&self, q: &[f64], f: impl FnOnce(&[Pose]) -> R) -> R {
        POSES.with(|cell| {
            let mut poses = cell.borrow_mut();
            self.model.collision_poses(&self.base, q, &mut poses);
            f(&poses)
        })
    }

    /// Everything in collision at `q`: obstacle ids, and `self:<link>|<link>` for link pairs.
    pub fn collisions(&self, q: &[f64]) -> Vec<String> {
        let links = self.model.collision_links();
        let base_link = self.model.base_collision_link();
        self.with_poses(q, |poses| {
            let mut out = Vec::new();
            for (li, (link, pose)) in links.iter().zip(poses).enumerate() {
                let aabb = link.shape.compute_aabb(pose);
                let mut hits: Vec<usize> = self
                    .bvh
                    .intersect_aabb(&aabb)
                    .map(|leaf| self.obstacle_index[leaf as usize])
                    .filter(|&oi| !(li == base_link && self.supports.contains(&oi)))
                    .filter(|&oi| {
                        let o = &self.objects[oi];
                        query::intersection_test(pose, &*link.shape, &o.pose, &*o.shape).map_or(true, |r| r.intersecting)
                    })
                    .collect();
                hits.sort_unstable();
                for oi in hits {
                    let id = &self.objects[oi].id;
                    if !out.contains(id) {
                        out.push(id.clone());
                    }
                }
            }
            for &(i, j) in self.model.self_collision_pairs() {
                let hit = query::intersection_test(&poses[i], &*links[i].shape, &poses[j], &*links[j].shape)
                    .map_or(true, |r| r.intersecting);
                if hit {
                    out.push(format!("self:{}|{}", links[i].name, links[j].name));
                }
            }
            out
        })
    }

    fn link_box(&self, li: usize, pose: &Pose, pad: f64) -> (Cuboid, Pose) {
        let (half, offset) = &self.link_boxes[li];
        (Cuboid::new(*half + Vector::splat(pad)), *pose * *offset)
    }

    /// Does link `li`'s oriented box (grown by `pad`) overlap object `oi`'s prefilter box?
    fn boxes_overlap(&self, li: usize, pose: &Pose, pad: f64, oi: usize) -> bool {
        let (lb, lp) = self.link_box(li, pose, pad);
        let (ob, op) = &self.object_boxes[oi];
        query::intersection_test(&lp, &lb, op, ob).map_or(true, |r| r.intersecting)
    }

    fn link_boxes_overlap(&self, i: usize, pi: &Pose, j: usize, pj: &Pose, pad: f64) -> bool {
        let (bi, qi) = self.link_box(i, pi, pad);
        let (bj, qj) = self.link_box(j, pj, pad);
        query::intersection_test(&qi, &bi, &qj, &bj).map_or(true, |r| r.intersecting)
    }

    /// Collision check with the links dilated by `pad` (`shapes` are the matching link shapes).
    fn collision_free_with(&self, q: &[f64], shapes: &[SharedShape], pad: f64) -> bool {
        let base_link = self.model.base_collision_link();
        self.with_poses(q, |poses| {
            let centers: [Vector; MAX_LINKS] = std::array::from_fn(|i| {
                if i < poses.len() {
                    poses[i].transform_point(self.link_spheres[i].0)
                } else {
                    Vector::ZERO
                }
            });
            for (li, (shape, pose)) in shapes.iter().zip(poses).enumerate() {
                let (c, r) = (centers[li], self.link_spheres[li].1 + pad);
                let sphere_box = Aabb::new(c - Vector::splat(r), c + Vector::splat(r));
                for leaf in self.bvh.intersect_aabb(&sphere_box) {
                    let oi = self.obstacle_index[leaf as usize];
                    if li == base_link && self.supports.contains(&oi) {
                        continue;
                    }
                    let b = &self.aabbs[oi];
                    if (c.clamp(b.mins, b.maxs) - c).length_squared() > r * r {
                        continue;
                    }
                    if !self.boxes_overlap(li, pose, pad, oi) {
                        continue;
                    }
                    let o = &self.objects[oi];
                    if query::intersection_test(pose, &**shape, &o.pose, &*o.shape).map_or(true, |r| r.intersecting) {
                        return false;
                    }
                }
            }
            for &(i, j) in self.model.self_collision_pairs() {
                let reach = self.link_spheres[i].1 + self.link_spheres[j].1 + 2.0 * pad;
                if (centers[i] - centers[j]).length_squared() > reach * reach {
                    continue;
                }
                if !self.link_boxes_overlap(i, &poses[i], j, &poses[j], pad) {
                    continue;
                }
                if query::intersection_test(&poses[i], &*shapes[i], &poses[j], &*shapes[j])
                    .map_or(true, |r| r.intersecting)
                {
                    return false;
                }
            }
            true
        })
    }

    /// For every object, in declaration order: (id, smallest distance from any arm link to it);
    /// 0 when touching or overlapping.
    pub fn distances(&self, q: &[f64]) -> Vec<(String, f64)> {
        let links = self.model.collision_links();
        let base_link = self.model.base_collision_link();
        self.with_poses(q, |poses| {
            self.objects
                .iter()
                .enumerate()
                .map(|(oi, o)| {
                    let d = links
                        .iter()
                        .zip(poses)
                        .enumerate()
                        .filter(|(li, _)| !(*li == base_link && self.supports.contains(&oi)))
                        .map(|(_, (link, pose))| {
                            query::distance(pose, &*link.shape, &o.pose, &*o.shape).map_or(0.0, |d| d.distance)
                        })
                        .fold(f64::INFINITY, f64::min);
                    (o.id.clone(), d)
                })
                .collect()
        })
    }

    /// Distance from a workspace point (e.g. the end effector) to every object.
    pub fn point_distances(&self, p: [f64; 3]) -> Vec<(String, f64)> {
        let pt = Vector::new(p[0], p[1], p[2]);
        self.objects.iter().map(|o| (o.id.clone(), o.shape.distance_to_point(&o.pose, pt, true))).collect()
    }

    pub fn end_effector(&self, q: &[f64]) -> [f64; 3] {
        self.model.end_effector(&self.base, q)
    }
}

impl Validator for ArmWorld {
    fn dim(&self) -> usize {
        self.model.dof()
    }
    fn lower(&self) -> &[f64] {
        self.model.lower()
    }
    fn upper(&self) -> &[f64] {
        self.model.upper()
    }
    /// Exact check of the true link hulls.
    fn is_free(&self, q: &[f64]) -> bool {
        self.within_limits(q) && self.collision_free_with(q, &self.link_shapes, 0.0)
    }
    /// `b` is checked exactly, the points every `resolution` between `a` and `b` with the links
    /// dilated by `margin`: an arm point moves at most a few centimetres between two checked
    /// configurations, and the margin keeps what it sweeps clear of obstacles.
    fn is_free_motion(&self, a: &[f64], b: &[f64]) -> bool {
        discretized_motion_free(
            a,
            b,
            self.resolution,
            |q| self.is_free(q),
            |q| self.within_limits(q) && self.collision_free_with(q, &self.padded_links, self.margin),
        )
    }
}
