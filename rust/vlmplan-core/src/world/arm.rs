//! Collision world of a serial arm (the Franka Panda) mounted on a support among scene objects.
//!
//! A configuration is free when every joint is within its limits, no collision link's convex
//! hull overlaps an obstacle, and no checked pair of links overlaps (self-collision). The base
//! link is not checked against the support it stands on: every obstacle whose top face is within
//! [`SUPPORT_TOLERANCE`] of the base height and under the base point.
//!
//! ## Certified motions
//!
//! A motion (the straight joint-space segment a→b) is accepted only when it is *certified*
//! collision-free everywhere, not only at samples (Schwarzer, Saha & Latombe, "Adaptive dynamic
//! collision checking for single and multiple articulated robots in complex environments",
//! IEEE T-RO 2005). Each link `l` has a reach bound `R_l` (metres per radian of each joint,
//! [`crate::robot::ArmModel::base_reach`]): along a piece q0→q1 of the segment no point of the
//! link moves more than `λ_l = Σ_k R_l[k] · |q1[k] − q0[k]|`. If the link's distances to the
//! obstacles at both ends satisfy `d(q0) + d(q1) > λ_l`, no point of the link can reach an
//! obstacle anywhere on the piece (a point within `d(q0)` travel of q0 and `d(q1)` travel of
//! q1 has room on both sides). Self-collision pairs use the relative reach of one link in the
//! other's frame. Pieces that are not certified are split at their midpoint (breadth first, so
//! a collision shows up early), the midpoint is checked, and each half is certified on its own;
//! pairs certified on a piece are not looked at again inside it. The clearance only has to be
//! positive: an end point 0.1 mm from an obstacle needs a few more splits near it, not a margin.
//!
//! Distances are lower bounds, computed only as tightly as a test needs: a link's enclosing
//! sphere against an obstacle's box or exact point distance, then separating planes along the
//! obstacle's face normals (exact when the nearest features meet face-on), then an exact GJK
//! distance between the hull and the obstacle. A motion needing more than
//! [`MAX_MOTION_CONFIGURATIONS`] configurations (one that grazes an obstacle along its length)
//! is refused, as a blocked one is.
//!
//! With `margin > 0` every distance must exceed `margin` (obstacles) and `2 · margin` (link
//! pairs) instead of 0: paths then keep that clearance, and start or goal configurations closer
//! than it cannot be planned from ([`ArmWorld::margin_violation`] names what is too close).

use std::cell::RefCell;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use parry3d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query;
use parry3d_f64::query::details::intersection_test_support_map_support_map;
use parry3d_f64::shape::{Ball, Cuboid, Cylinder, SharedShape};

use super::obstacle::{certified_distance, ObstacleGeom};
use crate::error::{PlanError, Result};
use crate::robot::shared::{ArmRobot, LinkGeometry, COVER_SPHERES, MAX_DOF};
use crate::robot::ArmModel;
use crate::scene::{validate_objects, ObjectSpec, ShapeSpec};
use crate::validity::Validator;

/// How far (m) below or above the base an obstacle's top face may be for it to count as the support.
pub const SUPPORT_TOLERANCE: f64 = 0.01;

/// Most collision links an arm may have.
pub const MAX_LINKS: usize = 32;
/// Most checks (links against the obstacles, plus self-collision pairs) a certified motion
/// tracks: one bit each.
pub const MAX_CONSTRAINTS: usize = 128;
/// Most configurations (ends and midpoints) one certified motion check may visit before the
/// motion is refused.
pub const MAX_MOTION_CONFIGURATIONS: usize = 384;
/// Most halvings of a motion before it is refused.
const MAX_DEPTH: u32 = 40;

struct Object {
    id: String,
    shape: SharedShape,
    pose: Pose,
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
    robot: Arc<ArmRobot>,
    base: Pose,
    /// Every object (obstacles or not), in declaration order.
    objects: Vec<Object>,
    /// World AABB of each object.
    aabbs: Vec<Aabb>,
    /// The obstacle objects.
    obstacles: Vec<ObstacleGeom>,
    /// Per obstacle: a support of the base (not checked against the base link).
    support: Vec<bool>,
    base_link: usize,
    links: usize,
    pairs: Vec<(usize, usize)>,
    margin: f64,
    resolution: f64,
    /// Distinguishes this world's entries in the thread-local [`Arena`] from another world's.
    id: u64,
}

/// Source of [`ArmWorld`] ids.
static NEXT_WORLD_ID: AtomicU64 = AtomicU64::new(1);

/// One piece of a motion being certified: configurations `a` and `b` of the arena and the
/// checks not yet certified on it.
#[derive(Clone, Copy)]
struct Piece {
    a: u32,
    b: u32,
    pending: u128,
    depth: u32,
}

/// The configurations a certified motion check visits, with their link poses and distance
/// bounds (per check: the best lower bound so far, and what [`ArmWorld::refine`] remembers).
#[derive(Default)]
struct Arena {
    len: usize,
    q: Vec<f64>,
    poses: Vec<Pose>,
    /// Per configuration and link: the world centre of its enclosing sphere.
    centres: Vec<Vector>,
    /// Each planned joint's world axis (a point, the direction) per configuration.
    axes: Vec<(Vector, Vector)>,
    /// Per configuration and link: its enclosing sphere's distance from each joint axis plus
    /// the sphere's radius (computed on first use; NaN until then).
    rho: Vec<f64>,
    bound: Vec<f64>,
    upper: Vec<f64>,
    cheap_cap: Vec<f64>,
    plane_cap: Vec<f64>,
    exact_below: Vec<f64>,
    heuristic_at: Vec<f64>,
    queue: VecDeque<Piece>,
    /// The world whose last motion check left its end configuration `b` in slot 1 (0: none).
    /// A motion from that configuration (the next step of a BiRRT connect) takes its link
    /// poses and what is known of its distance bounds from there instead of computing them again.
    last_world: u64,
}

#[cfg(test)]
thread_local! {
    /// Motion checks on this thread that took up the previous check's end (tests only).
    static REUSES: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

thread_local! {
    static ARENA: RefCell<Arena> = RefCell::new(Arena::default());
    static POSES: RefCell<Vec<Pose>> = const { RefCell::new(Vec::new()) };
}

/// A link's cover spheres placed at a pose, transformed on first use.
struct Cover<'a> {
    geom: &'a LinkGeometry,
    pose: &'a Pose,
    centres: [Vector; COVER_SPHERES],
    placed: bool,
}

impl<'a> Cover<'a> {
    fn new(geom: &'a LinkGeometry, pose: &'a Pose) -> Self {
        Cover { geom, pose, centres: [Vector::ZERO; COVER_SPHERES], placed: false }
    }
    /// A lower bound on the distance from the link to `o`: the nearest cover sphere's.
    #[inline]
    fn lower(&mut self, o: &ObstacleGeom) -> f64 {
        if !self.placed {
            for (c, (s, _)) in self.centres.iter_mut().zip(&self.geom.cover) {
                *c = self.pose.transform_point(*s);
            }
            self.placed = true;
        }
        self.geom
            .cover
            .iter()
            .zip(&self.centres)
            .map(|((_, r), c)| o.point_distance(*c) - r)
            .fold(f64::INFINITY, f64::min)
    }
}

/// A squared distance `x` beyond which `sqrt(x) - r > v` holds in floating point (rounding
/// included: the 1e-12 relative slack is far above it), so an obstacle whose squared box
/// distance exceeds it can neither lower a minimum `v` nor fail a test `sqrt(x) - r >= w` with
/// `w <= v`: the obstacle loops skip it without taking the root. Infinite (no skip) when
/// `v + r` is not a positive finite number.
#[inline]
fn beyond_squared(v: f64, r: f64) -> f64 {
    let s = v + r;
    if s > 0.0 && s < f64::INFINITY {
        let t = s * (1.0 + 1e-12);
        t * t
    } else {
        f64::INFINITY
    }
}

/// A squared distance `x` beyond which `sqrt(x) >= u` holds in floating point (see
/// [`beyond_squared`]): below zero when `u <= 0` (always), infinite when `u` is.
#[inline]
fn at_least_squared(u: f64) -> f64 {
    if u <= 0.0 {
        -1.0
    } else if u < f64::INFINITY {
        let t = u * (1.0 + 1e-12);
        t * t
    } else {
        f64::INFINITY
    }
}

/// Iterates the set bits of a mask.
fn bits(mut mask: u128) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        if mask == 0 {
            return None;
        }
        let i = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        Some(i)
    })
}

impl ArmWorld {
    /// `base` is the arm's base position; `base_yaw` turns it about z. Motions are certified
    /// free (see the module docs); `margin` (m) is the clearance they keep from obstacles (and
    /// `2 · margin` between links), 0 for none. `resolution` (radians) is kept for the callers
    /// that re-check paths densely (it does not affect the certified check).
    pub fn new(
        robot: Arc<ArmRobot>,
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
        let model = robot.model();
        let links = model.collision_links().len();
        if links > MAX_LINKS {
            return Err(PlanError::InvalidRobot(format!(
                "the arm has {links} collision links; at most {MAX_LINKS} are supported"
            )));
        }
        let pairs = model.self_collision_pairs().to_vec();
        if links + pairs.len() > MAX_CONSTRAINTS {
            return Err(PlanError::InvalidRobot(format!(
                "the arm has {links} collision links and {} self-collision pairs; at most {MAX_CONSTRAINTS} \
                 together are supported (disable pairs that cannot collide)",
                pairs.len()
            )));
        }
        let mut built = Vec::with_capacity(objects.len());
        let mut obstacles = Vec::new();
        for (i, o) in objects.iter().enumerate() {
            let (shape, pose) = shape_of(o)?;
            built.push(Object { id: o.id.clone(), shape, pose });
            if o.obstacle {
                obstacles.push(ObstacleGeom::new(i, o)?);
            }
        }
        let aabbs: Vec<Aabb> = built.iter().map(|o| o.shape.compute_aabb(&o.pose)).collect();
        let support = obstacles
            .iter()
            .map(|g| {
                let a = &aabbs[g.object];
                (a.maxs.z - base[2]).abs() <= SUPPORT_TOLERANCE
                    && base[0] >= a.mins.x
                    && base[0] <= a.maxs.x
                    && base[1] >= a.mins.y
                    && base[1] <= a.maxs.y
            })
            .collect();
        let base_pose = Pose::from_parts(Vector::new(base[0], base[1], base[2]), Rotation::from_rotation_z(base_yaw));
        Ok(ArmWorld {
            base_link: model.base_collision_link(),
            links,
            pairs,
            robot,
            base: base_pose,
            objects: built,
            aabbs,
            obstacles,
            support,
            margin,
            resolution,
            id: NEXT_WORLD_ID.fetch_add(1, Ordering::Relaxed),
        })
    }

    pub fn model(&self) -> &ArmModel {
        self.robot.model()
    }
    pub fn robot(&self) -> &Arc<ArmRobot> {
        &self.robot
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
        self.obstacles
            .iter()
            .zip(&self.support)
            .filter(|(_, &s)| s)
            .map(|(g, _)| self.objects[g.object].id.clone())
            .collect()
    }

    fn within_limits(&self, q: &[f64]) -> bool {
        let m = self.model();
        q.iter().zip(m.lower().iter().zip(m.upper())).all(|(v, (lo, hi))| v >= lo && v <= hi)
    }

    /// Runs `f` with the world pose of every collision link at `q`.
    fn with_poses<R>(&self, q: &[f64], f: impl FnOnce(&[Pose]) -> R) -> R {
        POSES.with(|cell| {
            let mut poses = cell.borrow_mut();
            self.model().collision_poses(&self.base, q, &mut poses);
            f(&poses)
        })
    }

    /// The number of checks a motion certifies: one per link (against every obstacle) and one
    /// per self-collision pair.
    fn constraints(&self) -> usize {
        self.links + self.pairs.len()
    }

    /// The clearance check `c` must keep: `margin` for a link against the obstacles, twice that
    /// for a pair of links.
    #[inline]
    fn required(&self, c: usize) -> f64 {
        if c < self.links {
            self.margin
        } else {
            2.0 * self.margin
        }
    }

    #[inline]
    fn reach(&self, c: usize) -> &[f64; MAX_DOF] {
        if c < self.links {
            &self.robot.links()[c].reach
        } else {
            &self.robot.pair_reach()[c - self.links]
        }
    }

    /// A lower bound on the distance from link `l` at `pose` to the obstacles. Obstacles that a
    /// cheap bound (enclosing sphere, separating planes) puts at least `t` away contribute that
    /// bound; the others their exact distance (GJK), unless `exact` is false and a cheap upper
    /// bound shows the distance is below `t` anyway (then the lower bound). So a result below `t`
    /// from an `exact` call is the exact distance.
    fn link_bound(&self, l: usize, pose: &Pose, centre: Vector, t: f64, exact: bool) -> f64 {
        let geom = &self.robot.links()[l];
        let sr = geom.sphere.1;
        let mut cover = Cover::new(geom, pose);
        let mut best = f64::INFINITY;
        // Obstacles whose squared box distance exceeds `far` are skipped and leave `best` as
        // it is (see [`beyond_squared`]): the root is taken only for the near ones.
        let mut far = f64::INFINITY;
        for (o, &support) in self.obstacles.iter().zip(&self.support) {
            if support && l == self.base_link {
                continue;
            }
            let offset = o.aabb_offset(centre);
            if offset.length_squared() > far {
                continue;
            }
            let boxed = offset.length();
            if boxed - sr >= t {
                best = best.min(boxed - sr);
                far = beyond_squared(best.max(t), sr);
                continue;
            }
            let sphere = (o.point_distance(centre).max(boxed) - sr).max(cover.lower(o));
            if sphere >= t {
                best = best.min(sphere);
                far = beyond_squared(best.max(t), sr);
                continue;
            }
            let (gap, upper) = o.gap_bounds(&geom.hull, pose, centre);
            let lower = gap.max(sphere);
            if lower >= t {
                best = best.min(lower);
                far = beyond_squared(best.max(t), sr);
                continue;
            }
            if upper <= 0.0 {
                return 0.0;
            }
            if upper - lower <= 1e-9 || (!exact && upper < t) {
                best = best.min(lower);
                far = beyond_squared(best.max(t), sr);
                continue;
            }
            best = best.min(o.distance(&geom.hull, pose).max(lower));
            if best <= 0.0 {
                return 0.0;
            }
            far = beyond_squared(best.max(t), sr);
        }
        best
    }

    /// Cheap bounds `(lower, upper)` on the distance of check `c` at link poses `poses`, from
    /// the links' enclosing spheres and core points, for parts nearer than `cap` (farther ones
    /// contribute a lower bound of at least `cap`, from their boxes).
    fn cheap_bounds(&self, poses: &[Pose], centres: &[Vector], c: usize, cap: f64) -> (f64, f64) {
        let links = self.robot.links();
        if c >= self.links {
            let (i, j) = self.pairs[c - self.links];
            let (gi, gj) = (&links[i], &links[j]);
            let between = (centres[i] - centres[j]).length();
            let cores = (poses[i].transform_point(gi.core) - poses[j].transform_point(gj.core)).length();
            return (between - gi.sphere.1 - gj.sphere.1, cores);
        }
        let g = &links[c];
        let (centre, r) = (centres[c], g.sphere.1);
        let core = if g.core == g.sphere.0 { None } else { Some(poses[c].transform_point(g.core)) };
        let (mut lower, mut upper) = (f64::INFINITY, f64::INFINITY);
        // Obstacles whose squared box distance exceeds `far` would take the first branch and
        // change nothing (see [`beyond_squared`]).
        let mut far = f64::INFINITY;
        for (o, &support) in self.obstacles.iter().zip(&self.support) {
            if support && c == self.base_link {
                continue;
            }
            let offset = o.aabb_offset(centre);
            if offset.length_squared() > far {
                continue;
            }
            let boxed = offset.length();
            if boxed - r >= cap.min(lower) && boxed >= upper {
                lower = lower.min(boxed - r);
                far = beyond_squared(lower, r).max(at_least_squared(upper));
                continue;
            }
            let d = o.point_distance(centre).max(boxed);
            lower = lower.min(d - r);
            if o.point_distance_exact() {
                upper = upper.min(match core {
                    None => d,
                    Some(p) => o.point_distance(p),
                });
            }
            far = beyond_squared(lower, r).max(at_least_squared(upper));
        }
        (lower, upper)
    }

    /// Bounds `(lower, upper)` on the distance of check `c` at link poses `poses` from
    /// separating planes and support points (no GJK), for parts nearer than `cap` by the cheap
    /// bounds (farther parts contribute their cheap lower bound only).
    fn plane_bounds(&self, poses: &[Pose], centres: &[Vector], c: usize, cap: f64) -> (f64, f64) {
        let links = self.robot.links();
        if c >= self.links {
            let (i, j) = self.pairs[c - self.links];
            let (gi, gj) = (&links[i], &links[j]);
            let (ci, cj) = (centres[i], centres[j]);
            let sphere = (ci - cj).length() - gi.sphere.1 - gj.sphere.1;
            if sphere >= cap {
                return (sphere, f64::INFINITY);
            }
            return match (cj - ci).try_normalize() {
                Some(u) => {
                    let (a, b) = (gi.hull.world_support(&poses[i], u), gj.hull.world_support(&poses[j], -u));
                    ((b - a).dot(u).max(sphere), (b - a).length())
                }
                None => (sphere, f64::INFINITY),
            };
        }
        let g = &links[c];
        let (centre, r) = (centres[c], g.sphere.1);
        let mut cover = Cover::new(g, &poses[c]);
        let (mut lower, mut upper) = (f64::INFINITY, f64::INFINITY);
        // Obstacles whose squared box distance exceeds `far` would take the first branch and
        // leave `lower` as it is (see [`beyond_squared`]).
        let mut far = f64::INFINITY;
        for (o, &support) in self.obstacles.iter().zip(&self.support) {
            if support && c == self.base_link {
                continue;
            }
            // An obstacle a cheap bound puts at least as far as the nearest one so far cannot
            // lower the result: refining it could only tighten `upper`.
            let offset = o.aabb_offset(centre);
            if offset.length_squared() > far {
                continue;
            }
            let boxed = offset.length();
            if boxed - r >= cap.min(lower) {
                lower = lower.min(boxed - r);
                far = beyond_squared(lower, r);
                continue;
            }
            let sphere = (o.point_distance(centre).max(boxed) - r).max(cover.lower(o));
            if sphere >= cap.min(lower) {
                lower = lower.min(sphere);
                far = beyond_squared(lower, r);
                continue;
            }
            let (gap, up) = o.gap_bounds_to(&g.hull, &poses[c], centre, cap);
            lower = lower.min(gap.max(sphere));
            upper = upper.min(up.max(0.0));
            far = beyond_squared(lower, r);
        }
        (lower, upper)
    }

    /// [`Self::link_bound`] for self-collision pair `p` (links at `pi` and `pj`).
    fn pair_bound(&self, p: usize, pi: &Pose, pj: &Pose, t: f64, exact: bool) -> f64 {
        let (i, j) = self.pairs[p];
        let (gi, gj) = (&self.robot.links()[i], &self.robot.links()[j]);
        let (ci, cj) = (pi.transform_point(gi.sphere.0), pj.transform_point(gj.sphere.0));
        self.pair_bound_at(p, pi, pj, ci, cj, t, exact)
    }

    /// [`Self::pair_bound`] with the links' sphere centres `ci` and `cj` (world) given.
    #[allow(clippy::too_many_arguments)]
    fn pair_bound_at(&self, p: usize, pi: &Pose, pj: &Pose, ci: Vector, cj: Vector, t: f64, exact: bool) -> f64 {
        let (i, j) = self.pairs[p];
        let (gi, gj) = (&self.robot.links()[i], &self.robot.links()[j]);
        let sphere = (ci - cj).length() - gi.sphere.1 - gj.sphere.1;
        if sphere >= t {
            return sphere;
        }
        let (lower, upper) = match (cj - ci).try_normalize() {
            Some(u) => {
                let (a, b) = (gi.hull.world_support(pi, u), gj.hull.world_support(pj, -u));
                ((b - a).dot(u).max(sphere), (b - a).length())
            }
            None => (sphere, f64::INFINITY),
        };
        if lower >= t || upper - lower <= 1e-9 || (!exact && upper < t) {
            return lower;
        }
        certified_distance(&(pi.inverse() * *pj), &gi.hull, &gj.hull).max(lower)
    }

    /// [`Self::link_bound`] or [`Self::pair_bound`] of check `c` with the link poses `poses`.
    fn bound(&self, poses: &[Pose], c: usize, t: f64, exact: bool) -> f64 {
        let links = self.robot.links();
        self.bound_with(poses, |l| poses[l].transform_point(links[l].sphere.0), c, t, exact)
    }

    /// [`Self::bound`] with the links' sphere centres `centres` (world) given.
    fn bound_at(&self, poses: &[Pose], centres: &[Vector], c: usize, t: f64, exact: bool) -> f64 {
        self.bound_with(poses, |l| centres[l], c, t, exact)
    }

    /// [`Self::bound`] with link `l`'s sphere centre (world) from `centre(l)`.
    #[inline]
    fn bound_with(&self, poses: &[Pose], centre: impl Fn(usize) -> Vector, c: usize, t: f64, exact: bool) -> f64 {
        if c < self.links {
            self.link_bound(c, &poses[c], centre(c), t, exact)
        } else {
            let (i, j) = self.pairs[c - self.links];
            self.pair_bound_at(c - self.links, &poses[i], &poses[j], centre(i), centre(j), t, exact)
        }
    }

    /// Exact state check of the true hulls (no margin), with the cheap bounds settling the pairs
    /// that are clearly apart or clearly overlapping.
    fn state_free(&self, poses: &[Pose]) -> bool {
        for (l, (geom, pose)) in self.robot.links().iter().zip(poses).enumerate() {
            let (sc, sr) = geom.sphere;
            let centre = pose.transform_point(sc);
            let mut cover = Cover::new(geom, pose);
            for (o, &support) in self.obstacles.iter().zip(&self.support) {
                if (support && l == self.base_link) || o.aabb_distance(centre) > sr || o.point_distance(centre) > sr {
                    continue;
                }
                if cover.lower(o) > 0.0 {
                    continue;
                }
                let (gap, upper) = o.gap_bounds(&geom.hull, pose, centre);
                if gap > 0.0 {
                    continue;
                }
                if upper <= 0.0 || o.intersects(&geom.hull, pose) {
                    return false;
                }
            }
        }
        for (p, &(i, j)) in self.pairs.iter().enumerate() {
            if self.pair_bound(p, &poses[i], &poses[j], f64::MIN_POSITIVE, false) > 0.0 {
                continue;
            }
            let (gi, gj) = (&self.robot.links()[i], &self.robot.links()[j]);
            if intersection_test_support_map_support_map(&(poses[i].inverse() * poses[j]), &gi.hull, &gj.hull) {
                return false;
            }
        }
        true
    }

    /// Are all checks at the link poses `poses` clear of their required clearance (exact)?
    fn state_clear(&self, poses: &[Pose]) -> bool {
        (0..self.constraints()).all(|c| {
            let m = self.required(c);
            self.bound(poses, c, m + 1e-9, true) > m
        })
    }

    /// The first check at `q` that is not clear of its required clearance (the margin, or 0
    /// when there is none, touching within the GJK tolerance): the object or `self:<link>|<link>`
    /// it concerns and the exact distance. `None` when the motion check can leave `q`.
    pub fn margin_violation(&self, q: &[f64]) -> Option<(String, f64)> {
        let links = self.model().collision_links();
        self.with_poses(q, |poses| {
            for c in 0..self.constraints() {
                let m = self.required(c);
                if self.bound(poses, c, m + 1e-9, true) > m {
                    continue;
                }
                if c < self.links {
                    let (name, d) = self
                        .obstacles
                        .iter()
                        .zip(&self.support)
                        .filter(|(_, &s)| !(s && c == self.base_link))
                        .map(|(g, _)| {
                            let o = &self.objects[g.object];
                            let d = query::distance(&poses[c], &*links[c].shape, &o.pose, &*o.shape)
                                .map_or(0.0, |d| d.distance);
                            (o.id.clone(), d)
                        })
                        .min_by(|a, b| a.1.total_cmp(&b.1))?;
                    return Some((name, d));
                }
                let (i, j) = self.pairs[c - self.links];
                let d = query::distance(&poses[i], &*links[i].shape, &poses[j], &*links[j].shape)
                    .map_or(0.0, |d| d.distance);
                return Some((format!("self:{}|{}", links[i].name, links[j].name), d));
            }
            None
        })
    }

    /// Raises the bound of check `c` at arena configuration `k` towards threshold `t` (see
    /// [`Self::link_bound`]). What is known is remembered so no work is repeated: a bound below
    /// the largest threshold of an exact refinement is exact (nothing can raise it), and a
    /// heuristic refinement cannot do better at a threshold at least as large as one it was
    /// already run at (it skips more exact queries the larger the threshold).
    fn refine(&self, ar: &mut Arena, k: usize, c: usize, t: f64, exact: bool) -> f64 {
        let idx = k * self.constraints() + c;
        let b = ar.bound[idx];
        if b >= t || b < ar.exact_below[idx] || (!exact && t >= ar.heuristic_at[idx]) {
            return b;
        }
        let (poses, centres) =
            (&ar.poses[k * self.links..(k + 1) * self.links], &ar.centres[k * self.links..(k + 1) * self.links]);
        let b = self.bound_at(poses, centres, c, t, exact).max(b);
        ar.bound[idx] = b;
        if exact {
            ar.exact_below[idx] = ar.exact_below[idx].max(t);
        } else {
            ar.heuristic_at[idx] = ar.heuristic_at[idx].min(t);
        }
        b
    }

    /// Is check `c` clear at arena configuration `k` (exact)?
    fn clear_at(&self, ar: &mut Arena, k: usize, c: usize) -> bool {
        let m = self.required(c);
        self.refine(ar, k, c, m + 1e-9, true) > m
    }

    /// Are the checks `mask` all clear at arena configuration `k` (exact)? Two passes: cheap
    /// bounds and separating planes first (a hull point inside an obstacle settles a collision
    /// at once; most checks are shown clear), then exact distances for the rest. Links are
    /// looked at from the tool back (the ones that usually hit something).
    fn clear_all(&self, ar: &mut Arena, k: usize, mask: u128) -> bool {
        let nc = self.constraints();
        let mut unsure = 0u128;
        let order = (0..self.links).rev().chain(self.links..nc);
        for c in order.filter(|&c| mask & (1u128 << c) != 0) {
            let (m, idx) = (self.required(c), k * nc + c);
            if ar.bound[idx] > m {
                continue;
            }
            let cap = m + 1e-9;
            let range = k * self.links..(k + 1) * self.links;
            let (lo, up) = self.plane_bounds(&ar.poses[range.clone()], &ar.centres[range], c, cap);
            ar.bound[idx] = ar.bound[idx].max(lo);
            ar.plane_cap[idx] = ar.plane_cap[idx].max(cap);
            if c < self.links && up <= m {
                return false;
            }
            if ar.bound[idx] <= m {
                unsure |= 1u128 << c;
            }
        }
        bits(unsure).all(|c| self.clear_at(ar, k, c))
    }

    /// Adds configuration `q` to the arena (its link poses; no bounds yet).
    fn push(&self, ar: &mut Arena, q: &[f64]) -> usize {
        let k = ar.len;
        ar.len += 1;
        self.fill(ar, k, q);
        k
    }

    /// Makes arena slot `k` (below `ar.len`) configuration `q`: its link poses and axes, no
    /// bounds yet.
    fn fill(&self, ar: &mut Arena, k: usize, q: &[f64]) {
        let (dof, nl, nc) = (q.len(), self.links, self.constraints());
        if ar.q.len() < ar.len * dof {
            ar.q.resize(ar.len * dof, 0.0);
            ar.poses.resize(ar.len * nl, Pose::IDENTITY);
            ar.centres.resize(ar.len * nl, Vector::ZERO);
            ar.bound.resize(ar.len * nc, 0.0);
            ar.upper.resize(ar.len * nc, 0.0);
            ar.plane_cap.resize(ar.len * nc, 0.0);
            ar.cheap_cap.resize(ar.len * nc, 0.0);
            ar.exact_below.resize(ar.len * nc, 0.0);
            ar.heuristic_at.resize(ar.len * nc, 0.0);
        }
        if ar.axes.len() < ar.len * dof {
            ar.axes.resize(ar.len * dof, (Vector::ZERO, Vector::Z));
            ar.rho.resize(ar.len * nl * dof, 0.0);
        }
        ar.q[k * dof..(k + 1) * dof].copy_from_slice(q);
        self.model().collision_poses_and_axes_into(
            &self.base,
            q,
            &mut ar.poses[k * nl..(k + 1) * nl],
            &mut ar.axes[k * dof..(k + 1) * dof],
        );
        for ((c, p), g) in
            ar.centres[k * nl..(k + 1) * nl].iter_mut().zip(&ar.poses[k * nl..(k + 1) * nl]).zip(self.robot.links())
        {
            *c = p.transform_point(g.sphere.0);
        }
        // A link's axis distances are computed together on first use ([`Self::lambda`]): a NaN
        // first entry marks them missing.
        for l in 0..nl {
            ar.rho[(k * nl + l) * dof] = f64::NAN;
        }
        ar.bound[k * nc..(k + 1) * nc].fill(f64::NEG_INFINITY);
        ar.upper[k * nc..(k + 1) * nc].fill(f64::INFINITY);
        ar.cheap_cap[k * nc..(k + 1) * nc].fill(f64::NEG_INFINITY);
        ar.plane_cap[k * nc..(k + 1) * nc].fill(f64::NEG_INFINITY);
        ar.exact_below[k * nc..(k + 1) * nc].fill(f64::NEG_INFINITY);
        ar.heuristic_at[k * nc..(k + 1) * nc].fill(f64::INFINITY);
    }

    /// Moves arena configuration `k` (its joints, poses, axes and what is known of its
    /// bounds: facts about that configuration in this world) to slot 0.
    fn move_to_first(&self, ar: &mut Arena, k: usize) {
        let (dof, nl, nc) = (self.dim(), self.links, self.constraints());
        ar.q.copy_within(k * dof..(k + 1) * dof, 0);
        ar.poses.copy_within(k * nl..(k + 1) * nl, 0);
        ar.centres.copy_within(k * nl..(k + 1) * nl, 0);
        ar.axes.copy_within(k * dof..(k + 1) * dof, 0);
        ar.rho.copy_within(k * nl * dof..(k + 1) * nl * dof, 0);
        for v in [
            &mut ar.bound,
            &mut ar.upper,
            &mut ar.cheap_cap,
            &mut ar.plane_cap,
            &mut ar.exact_below,
            &mut ar.heuristic_at,
        ] {
            v.copy_within(k * nc..(k + 1) * nc, 0);
        }
    }

    /// The global reach bound `Σ_k R[k]·|Δq_k|` of check `c` for joint changes `dq` (at least
    /// [`Self::lambda`]).
    #[inline]
    fn global_lambda(&self, c: usize, dq: &[f64]) -> f64 {
        let reach = self.reach(c);
        (0..dq.len()).map(|k| reach[k] * dq[k]).sum()
    }

    /// The reach bound λ of check `c` over the piece from arena configuration `i` with joint
    /// changes `dq`: no point of the link (of the moving link of a pair, relative to the other)
    /// moves farther. The global bound is `Σ_k R[k]·|Δq_k|`; with the joints' axes at `i`, a
    /// rotation about axis k moves a point at most `|Δq_k|` times its distance from the axis,
    /// which is at most the link sphere's distance from it plus its radius, plus how far the
    /// joints after k (the only ones that change that distance) move the point:
    /// `Σ_k |Δq_k| · min(R[k], ρ_k + Σ_{m>k} R[m]·|Δq_m|)`. `global` is the global bound
    /// ([`Self::global_lambda`]).
    fn lambda(&self, ar: &mut Arena, i: usize, c: usize, dq: &[f64], global: f64) -> f64 {
        let dof = dq.len();
        let reach = self.reach(c);
        let moving = if c < self.links { Some(c) } else { self.robot.pair_moving()[c - self.links] };
        let Some(l) = moving.filter(|_| self.robot.axis_bounds()) else { return global };
        let nl = self.links;
        let rho = &mut ar.rho[(i * nl + l) * dof..(i * nl + l + 1) * dof];
        if rho[0].is_nan() {
            let (centre, r) = (ar.centres[i * nl + l], self.robot.links()[l].sphere.1);
            for (k, (o, u)) in ar.axes[i * dof..(i + 1) * dof].iter().enumerate() {
                let d = centre - *o;
                rho[k] = (d - u * d.dot(*u)).length() + r;
            }
        }
        let (mut tail, mut total) = (0.0, 0.0);
        for k in (0..dof).rev() {
            if reach[k] > 0.0 {
                // `reach[k].min(near)` without the NaN handling (neither is NaN)
                let near = rho[k] + tail;
                total += dq[k] * if near < reach[k] { near } else { reach[k] };
                tail += reach[k] * dq[k];
            }
        }
        total.min(global)
    }

    /// Is check `c` certified on the piece between arena configurations `i` and `j` whose
    /// reach bound is `lambda`? Bounds are refined only as far as the test needs; unless
    /// `thorough` (the piece is being split anyway: another check failed on it) only the cheap
    /// bounds are tried, and the halves take the check up again.
    fn piece_certified(&self, ar: &mut Arena, i: usize, j: usize, c: usize, lambda: f64, thorough: bool) -> bool {
        let nc = self.constraints();
        let need = lambda + 2.0 * self.required(c);
        let ok = |ar: &Arena| ar.bound[i * nc + c] + ar.bound[j * nc + c] > need;
        if ok(ar) {
            return true;
        }
        // Cheap bounds first: they may settle it, or show that nothing can.
        let ends = if ar.bound[i * nc + c] <= ar.bound[j * nc + c] { [i, j] } else { [j, i] };
        for k in ends {
            let idx = k * nc + c;
            if ar.cheap_cap[idx] < need {
                let range = k * self.links..(k + 1) * self.links;
                let (lo, up) = self.cheap_bounds(&ar.poses[range.clone()], &ar.centres[range], c, need);
                ar.bound[idx] = ar.bound[idx].max(lo);
                ar.upper[idx] = ar.upper[idx].min(up);
                ar.cheap_cap[idx] = need;
            }
            if ok(ar) {
                return true;
            }
        }
        if !thorough || ar.upper[i * nc + c] + ar.upper[j * nc + c] <= need {
            return false;
        }
        // Then separating planes and support points (tight upper bounds): no GJK yet. The end
        // with the lower bound first: raising it alone often settles the piece.
        let ends = if ar.bound[i * nc + c] <= ar.bound[j * nc + c] { [(i, j), (j, i)] } else { [(j, i), (i, j)] };
        for (k, other) in ends {
            let idx = k * nc + c;
            let cap = need - ar.bound[other * nc + c].max(0.0);
            if ar.plane_cap[idx] < cap {
                let range = k * self.links..(k + 1) * self.links;
                let (lo, up) = self.plane_bounds(&ar.poses[range.clone()], &ar.centres[range], c, cap);
                ar.bound[idx] = ar.bound[idx].max(lo);
                ar.upper[idx] = ar.upper[idx].min(up);
                ar.plane_cap[idx] = cap;
            }
            if ok(ar) {
                return true;
            }
        }
        if ar.upper[i * nc + c] + ar.upper[j * nc + c] <= need {
            return false;
        }
        // Exact distances (GJK) only where the planes gave nothing (an end in near contact):
        // elsewhere splitting the piece is cheaper than refining it (measured: refinements at
        // that point certify a few per cent of pieces).
        for (k, other) in [(i, j), (j, i)] {
            if ar.bound[k * nc + c] <= 0.0 {
                let t = need - ar.bound[other * nc + c].max(0.0) + 1e-12;
                self.refine(ar, k, c, t, false);
            }
        }
        ok(ar)
    }

    /// The certified motion check of the module docs. `a` is assumed free.
    fn certified_motion(&self, ar: &mut Arena, a: &[f64], b: &[f64]) -> bool {
        let (dof, nc) = (a.len(), self.constraints());
        ar.queue.clear();
        let reuse = ar.last_world == self.id && ar.len >= 2 && ar.q[dof..2 * dof] == *a;
        ar.last_world = self.id;
        #[cfg(test)]
        REUSES.with(|n| n.set(n.get() + usize::from(reuse)));
        if reuse {
            self.move_to_first(ar, 1);
        }
        // `a` in slot 0, `b` in slot 1, `b` checked first: most tree extensions fail at their
        // end, and then nothing is computed at `a` (its link poses are filled in only after).
        ar.len = 1;
        let (ia, ib) = (0, self.push(ar, b));
        let all: u128 = if nc == 128 { u128::MAX } else { (1u128 << nc) - 1 };
        if !self.clear_all(ar, ib, all) {
            return false;
        }
        if !reuse {
            self.fill(ar, ia, a);
        }
        ar.queue.push_back(Piece { a: ia as u32, b: ib as u32, pending: all, depth: 0 });
        let mut dq = [0.0; MAX_DOF];
        let mut mid = [0.0; MAX_DOF];
        let mut lambdas = [0.0; MAX_CONSTRAINTS];
        while let Some(Piece { a: i, b: j, mut pending, depth }) = ar.queue.pop_front() {
            let (i, j) = (i as usize, j as usize);
            let (qi, qj) = (&ar.q[i * dof..(i + 1) * dof], &ar.q[j * dof..(j + 1) * dof]);
            for ((d, x), y) in dq.iter_mut().zip(qi).zip(qj) {
                *d = (y - x).abs();
            }
            let mut split = false;
            for c in bits(pending) {
                // The global bound is at least λ: when the ends' bounds already beat it, the
                // piece is certified (as `piece_certified` would find at once) without λ.
                let global = self.global_lambda(c, &dq[..dof]);
                if ar.bound[i * nc + c] + ar.bound[j * nc + c] > global + 2.0 * self.required(c) {
                    pending &= !(1u128 << c);
                    continue;
                }
                let lambda = self.lambda(ar, i, c, &dq[..dof], global);
                lambdas[c] = lambda;
                if self.piece_certified(ar, i, j, c, lambda, !split) {
                    pending &= !(1u128 << c);
                } else {
                    split = true;
                }
            }
            if pending == 0 {
                continue;
            }
            if depth >= MAX_DEPTH || ar.len >= MAX_MOTION_CONFIGURATIONS {
                return false;
            }
            let (qi, qj) = (&ar.q[i * dof..(i + 1) * dof], &ar.q[j * dof..(j + 1) * dof]);
            for ((m, x), y) in mid.iter_mut().zip(qi).zip(qj) {
                *m = 0.5 * (x + y);
            }
            let m = self.push(ar, &mid[..dof]);
            // No point of the piece is nearer than max(d_i, d_j) − λ/2 (the reach argument of the
            // module docs): a bound at the midpoint for free, often enough to show it is clear.
            for c in bits(pending) {
                let inherited = ar.bound[i * nc + c].max(ar.bound[j * nc + c]) - 0.5 * lambdas[c];
                ar.bound[m * nc + c] = inherited;
            }
            if !self.clear_all(ar, m, pending) {
                return false;
            }
            ar.queue.push_back(Piece { a: i as u32, b: m as u32, pending, depth: depth + 1 });
            ar.queue.push_back(Piece { a: m as u32, b: j as u32, pending, depth: depth + 1 });
        }
        true
    }

    /// Everything in collision at `q`: obstacle ids, and `self:<link>|<link>` for link pairs.
    pub fn collisions(&self, q: &[f64]) -> Vec<String> {
        let links = self.model().collision_links();
        self.with_poses(q, |poses| {
            let mut out: Vec<String> = Vec::new();
            for (li, (link, pose)) in links.iter().zip(poses).enumerate() {
                let aabb = link.shape.compute_aabb(pose);
                for (g, &support) in self.obstacles.iter().zip(&self.support) {
                    if (support && li == self.base_link) || !aabb.intersects(&g.aabb) {
                        continue;
                    }
                    let o = &self.objects[g.object];
                    let hit = query::intersection_test(pose, &*link.shape, &o.pose, &*o.shape)
                        .map_or(true, |r| r.intersecting);
                    if hit && !out.contains(&o.id) {
                        out.push(o.id.clone());
                    }
                }
            }
            for &(i, j) in &self.pairs {
                let hit = query::intersection_test(&poses[i], &*links[i].shape, &poses[j], &*links[j].shape)
                    .map_or(true, |r| r.intersecting);
                if hit {
                    out.push(format!("self:{}|{}", links[i].name, links[j].name));
                }
            }
            out
        })
    }

    /// For every object, in declaration order: (id, smallest distance from any arm link to it);
    /// 0 when touching or overlapping.
    pub fn distances(&self, q: &[f64]) -> Vec<(String, f64)> {
        let links = self.model().collision_links();
        let supports: Vec<usize> =
            self.obstacles.iter().zip(&self.support).filter(|(_, &s)| s).map(|(g, _)| g.object).collect();
        self.with_poses(q, |poses| {
            self.objects
                .iter()
                .enumerate()
                .map(|(oi, o)| {
                    let d = links
                        .iter()
                        .zip(poses)
                        .enumerate()
                        .filter(|(li, _)| !(*li == self.base_link && supports.contains(&oi)))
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

    /// For every object: how an end-effector trail (x, y, z), densified to `resolution` metres,
    /// relates to it (distance from the tool point; "over" = above the object's top and within
    /// its outline at mid-height, seen from above).
    pub fn trail_clearances(&self, trail: &[f64], resolution: f64) -> Vec<crate::features::ObjectClearance> {
        let dense = crate::path::densify(trail, 3, resolution);
        self.objects
            .iter()
            .zip(&self.aabbs)
            .map(|(o, aabb)| {
                let (top, middle) = (aabb.maxs.z, 0.5 * (aabb.mins.z + aabb.maxs.z));
                crate::features::summarize(
                    &o.id,
                    dense.chunks_exact(3).map(|p| {
                        let d = o.shape.distance_to_point(&o.pose, Vector::new(p[0], p[1], p[2]), true);
                        // over: above the top, and the vertical through the point meets the object
                        // (tested at the object's mid-height)
                        let inside = o.shape.distance_to_point(&o.pose, Vector::new(p[0], p[1], middle), true) == 0.0;
                        (d, p[2] >= top && inside)
                    }),
                )
            })
            .collect()
    }

    pub fn end_effector(&self, q: &[f64]) -> [f64; 3] {
        self.model().end_effector(&self.base, q)
    }

    /// The tool point (flat xyz) along the joint path `path` (flat, `dim()` per waypoint)
    /// densified so consecutive configurations are at most `step` apart ([`crate::path::densify`]).
    pub fn trail(&self, path: &[f64], step: f64) -> Vec<f64> {
        let dof = self.dim();
        crate::path::densify(path, dof, step).chunks_exact(dof).flat_map(|q| self.end_effector(q)).collect()
    }
}

impl Validator for ArmWorld {
    fn dim(&self) -> usize {
        self.model().dof()
    }
    fn lower(&self) -> &[f64] {
        self.model().lower()
    }
    fn upper(&self) -> &[f64] {
        self.model().upper()
    }
    /// Exact check of the true link hulls (no margin).
    fn is_free(&self, q: &[f64]) -> bool {
        self.within_limits(q) && self.with_poses(q, |poses| self.state_free(poses))
    }
    /// Roadmap nodes must be clear of the margin (else no motion could reach them).
    fn is_free_sample(&self, q: &[f64]) -> bool {
        self.within_limits(q)
            && self
                .with_poses(q, |poses| if self.margin > 0.0 { self.state_clear(poses) } else { self.state_free(poses) })
    }
    /// Certified: the whole segment a→b is free (module docs); `b` is checked, `a` assumed free.
    fn is_free_motion(&self, a: &[f64], b: &[f64]) -> bool {
        if !self.within_limits(b) {
            return false;
        }
        ARENA.with(|cell| self.certified_motion(&mut cell.borrow_mut(), a, b))
    }
    /// The next motion check starts from nothing kept: a certified check that takes up the
    /// previous end's refined bounds can settle a motion a fresh one refuses at its piece limit.
    fn forget(&self) {
        ARENA.with(|cell| cell.borrow_mut().last_world = 0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn panda() -> Arc<ArmRobot> {
        let data = match std::env::var_os("PYBULLET_DATA") {
            Some(dir) => std::path::PathBuf::from(dir),
            None => {
                let script = "import pybullet_data; print(pybullet_data.getDataPath())";
                let out = std::process::Command::new("python3").args(["-c", script]).output().expect("python3");
                std::path::PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
            }
        };
        ArmRobot::panda_shared(&data.join("franka_panda").join("panda.urdf"), 0.0).expect("set PYBULLET_DATA")
    }

    fn object(id: &str, shape: ShapeSpec, center: [f64; 3], yaw: f64) -> ObjectSpec {
        ObjectSpec { id: id.into(), label: id.into(), shape, center, yaw, obstacle: true }
    }

    /// A table under the arm, a shelf board and a can in front of it, a ball and a wedge (mesh).
    fn clutter() -> Vec<ObjectSpec> {
        vec![
            object("table", ShapeSpec::Box { size: [1.6, 1.0, 0.75] }, [0.45, 0.0, 0.375], 0.0),
            object("board", ShapeSpec::Box { size: [0.4, 0.6, 0.02] }, [0.55, 0.0, 1.15], 0.3),
            object("can", ShapeSpec::Cylinder { radius: 0.04, height: 0.15 }, [0.45, 0.25, 0.825], 0.0),
            object("ball", ShapeSpec::Sphere { radius: 0.06 }, [0.3, -0.35, 1.0], 0.0),
            object(
                "wedge",
                ShapeSpec::ConvexMesh {
                    vertices: vec![
                        [-0.1, -0.1, -0.05],
                        [0.1, -0.1, -0.05],
                        [-0.1, 0.1, -0.05],
                        [0.1, 0.1, -0.05],
                        [0.0, 0.0, 0.12],
                    ],
                },
                [-0.3, 0.4, 0.85],
                0.4,
            ),
        ]
    }

    fn world(objects: &[ObjectSpec], margin: f64) -> ArmWorld {
        ArmWorld::new(panda(), objects, [0.0, 0.0, 0.75], 0.0, 0.02, margin).expect("world")
    }

    fn random_q(w: &ArmWorld, rng: &mut Rng) -> Vec<f64> {
        (0..7).map(|k| rng.range(w.lower()[k], w.upper()[k])).collect()
    }

    #[test]
    fn state_checks_agree_with_parry() {
        let w = world(&clutter(), 0.0);
        let mut rng = Rng::new(7);
        let (mut free, mut hit) = (0, 0);
        for _ in 0..4000 {
            let q = random_q(&w, &mut rng);
            let parry = w.collisions(&q).is_empty();
            assert_eq!(w.is_free(&q), parry, "{q:?}: {:?}", w.collisions(&q));
            assert_eq!(w.is_free_sample(&q), parry);
            if parry {
                free += 1;
            } else {
                hit += 1;
            }
        }
        assert!(free > 300 && hit > 300, "{free} free, {hit} in collision");
    }

    #[test]
    fn distance_bounds_are_lower_bounds_and_exact_below_the_threshold() {
        let w = world(&clutter(), 0.0);
        let links = w.model().collision_links();
        let mut rng = Rng::new(8);
        let mut poses = Vec::new();
        let mut exact_seen = 0;
        for _ in 0..1500 {
            let q = random_q(&w, &mut rng);
            w.model().collision_poses(&w.base, &q, &mut poses);
            for c in 0..w.constraints() {
                let truth = if c < w.links {
                    w.obstacles
                        .iter()
                        .zip(&w.support)
                        .filter(|(_, &s)| !(s && c == w.base_link))
                        .map(|(g, _)| {
                            let o = &w.objects[g.object];
                            query::distance(&poses[c], &*links[c].shape, &o.pose, &*o.shape).expect("d").distance
                        })
                        .fold(f64::INFINITY, f64::min)
                } else {
                    let (i, j) = w.pairs[c - w.links];
                    query::distance(&poses[i], &*links[i].shape, &poses[j], &*links[j].shape).expect("d").distance
                };
                for t in [1e-9, 0.01, 0.05, 0.3] {
                    for exact in [false, true] {
                        let b = w.bound(&poses, c, t, exact);
                        assert!(b <= truth + 1e-9, "check {c}: bound {b} above the distance {truth}");
                        if exact && b < t {
                            exact_seen += 1;
                            // (parry's own distance to a cylinder may be ~1e-5 m high)
                            assert!(b >= truth - 3e-5, "check {c}: exact bound {b} vs distance {truth} (t {t})");
                        }
                    }
                }
            }
        }
        assert!(exact_seen > 1000, "{exact_seen}");
    }

    /// Dense re-check of a segment by the exact state check.
    fn dense_free(w: &ArmWorld, a: &[f64], b: &[f64], step: f64) -> bool {
        let n = ((crate::planner::dist2(a, b).sqrt() / step).ceil() as usize).max(1);
        (0..=n).all(|i| {
            let t = i as f64 / n as f64;
            let q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect();
            w.is_free(&q)
        })
    }

    #[test]
    fn certified_motions_are_free_when_rechecked_densely() {
        let w = world(&clutter(), 0.0);
        let mut rng = Rng::new(11);
        let (mut accepted, mut refused_free) = (0, 0);
        let mut tries = 0;
        while accepted < 300 && tries < 20000 {
            tries += 1;
            let a = random_q(&w, &mut rng);
            if !w.is_free(&a) {
                continue;
            }
            let scale = [0.1, 0.4, 1.5][tries % 3];
            let b: Vec<f64> =
                (0..7).map(|k| (a[k] + rng.range(-scale, scale)).clamp(w.lower()[k], w.upper()[k])).collect();
            let dense = dense_free(&w, &a, &b, 0.002);
            if w.is_free_motion(&a, &b) {
                accepted += 1;
                assert!(dense, "certified motion {a:?} -> {b:?} has a colliding point");
            } else if dense {
                refused_free += 1;
            }
        }
        assert!(accepted >= 300, "{accepted} accepted in {tries}");
        eprintln!("{accepted} certified, {refused_free} free at 2 mrad but refused");
    }

    /// What one thread's arena carries from a motion check to the next (the end configuration
    /// kept for a motion from it, slots filled in the order the check needs them) must not change
    /// an answer: chains of motions, each from the previous end (tree connects, taken up from the
    /// kept end) or from an earlier configuration, with ends in collision among them (they fail
    /// before the start is looked at), answer as each motion does on a fresh thread.
    /// `forget` (called before every run of a batch and every roadmap edge) drops the kept end:
    /// the next motion from it is checked from nothing, and answers the same.
    #[test]
    fn forget_drops_the_kept_end() {
        let w = world(&clutter(), 0.0);
        let mut rng = Rng::new(7);
        let mut checked = 0;
        for _ in 0..400 {
            let a = random_q(&w, &mut rng);
            let b: Vec<f64> = (0..7).map(|k| (a[k] + rng.range(-0.2, 0.2)).clamp(w.lower()[k], w.upper()[k])).collect();
            let c: Vec<f64> = (0..7).map(|k| (b[k] + rng.range(-0.2, 0.2)).clamp(w.lower()[k], w.upper()[k])).collect();
            if !(w.is_free(&a) && w.is_free_motion(&a, &b)) {
                continue;
            }
            let before = REUSES.with(|n| n.get());
            let chained = w.is_free_motion(&b, &c);
            assert_eq!(REUSES.with(|n| n.get()), before + 1, "a motion from the kept end takes it up");
            assert!(w.is_free_motion(&a, &b));
            w.forget();
            let fresh = w.is_free_motion(&b, &c);
            assert_eq!(REUSES.with(|n| n.get()), before + 1, "after forget nothing is taken up");
            assert_eq!(chained, fresh);
            checked += 1;
        }
        assert!(checked > 50, "{checked}");
    }

    #[test]
    fn chained_motion_checks_answer_as_fresh_ones() {
        let w = world(&clutter(), 0.0);
        let mut rng = Rng::new(23);
        let (mut from_end, mut end_hits, mut accepted) = (0, 0, 0);
        let mut prev: Option<Vec<f64>> = None;
        let mut anchor = loop {
            let q = random_q(&w, &mut rng);
            if w.is_free(&q) {
                break q;
            }
        };
        for i in 0..1500 {
            // From the previous end when it was free (that end is what the arena kept), else
            // from the anchor.
            let a = match &prev {
                Some(p) if i % 3 != 0 && w.is_free(p) => {
                    from_end += 1;
                    p.clone()
                }
                _ => anchor.clone(),
            };
            let scale = [0.3, 0.6, 1.2][i % 3];
            let b: Vec<f64> =
                (0..7).map(|k| (a[k] + rng.range(-scale, scale)).clamp(w.lower()[k], w.upper()[k])).collect();
            end_hits += usize::from(!w.is_free(&b));
            let chained = w.is_free_motion(&a, &b);
            let fresh = std::thread::scope(|s| s.spawn(|| w.is_free_motion(&a, &b)).join().expect("thread"));
            assert_eq!(chained, fresh, "motion {i}: {a:?} -> {b:?}");
            accepted += usize::from(chained);
            if chained && i % 5 == 0 {
                anchor = b.clone();
            }
            prev = Some(b);
        }
        assert!(from_end > 300 && end_hits > 200 && accepted > 200, "{from_end} {end_hits} {accepted}");
    }

    #[test]
    fn near_contact_endpoints_can_be_left_and_a_margin_is_reported() {
        // A box whose face is 0.3 mm from the hand at q0.
        let q0 = [0.0, 0.3, 0.0, -1.8, 0.0, 2.1, 0.785];
        let probe = world(&[], 0.0);
        let links = probe.model().collision_links();
        let hand = probe.model().collision_link_index("panda_hand").expect("hand");
        let mut poses = Vec::new();
        probe.model().collision_poses(&probe.base, &q0, &mut poses);
        // The lowest point of the arm (the fingers or the hand), and a thin board 0.3 mm below it.
        let boxes: Vec<Aabb> = links.iter().zip(&poses).skip(hand).map(|(l, p)| l.shape.compute_aabb(p)).collect();
        let lowest = boxes.iter().map(|b| b.mins.z).fold(f64::INFINITY, f64::min);
        let c = boxes[0].center();
        let board =
            object("board", ShapeSpec::Box { size: [0.25, 0.25, 0.01] }, [c.x, c.y, lowest - 0.0003 - 0.005], 0.0);
        let w = world(std::slice::from_ref(&board), 0.0);
        assert!(w.is_free(&q0), "{:?} {lowest}", w.collisions(&q0));
        let d = w.distances(&q0)[0].1;
        assert!((d - 0.0003).abs() < 2e-5, "clearance {d}");
        assert!(w.margin_violation(&q0).is_none());
        // Lifting the arm (joint 2 back, joint 4 folding) is certified; pushing down is not.
        let up = [0.0, 0.1, 0.0, -2.0, 0.0, 2.1, 0.785];
        let mut up_poses = Vec::new();
        probe.model().collision_poses(&probe.base, &up, &mut up_poses);
        let up_low = links
            .iter()
            .zip(&up_poses)
            .skip(hand)
            .map(|(l, p)| l.shape.compute_aabb(p).mins.z)
            .fold(f64::INFINITY, f64::min);
        eprintln!(
            "lowest {lowest} -> {up_low}; free {} dense {} d_up {:?}",
            w.is_free(&up),
            dense_free(&w, &q0, &up, 0.001),
            w.distances(&up)
        );
        assert!(w.is_free_motion(&q0, &up), "out");
        assert!(w.is_free_motion(&up, &q0), "in");
        let down = [0.0, 0.45, 0.0, -1.7, 0.0, 2.1, 0.785];
        assert!(!w.is_free_motion(&q0, &down));
        // With a 5 mm margin the same start is reported, naming the board.
        let strict = world(&[board], 0.005);
        let (name, dist) = strict.margin_violation(&q0).expect("within the margin");
        assert_eq!(name, "board");
        assert!((dist - 0.0003).abs() < 2e-5);
        assert!(!strict.is_free_motion(&up, &q0));
    }

    #[test]
    fn robots_are_shared() {
        let a = panda();
        let b = panda();
        assert!(Arc::ptr_eq(&a, &b), "one robot per URDF and finger opening");
        let w = world(&clutter(), 0.0);
        assert!(Arc::ptr_eq(w.robot(), &a));
    }
}
