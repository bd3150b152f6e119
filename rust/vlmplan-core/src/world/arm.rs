//! Collision world of a serial arm (the Franka Panda) mounted on a support among scene objects.
//!
//! A configuration is free when every joint is within its limits, no collision link overlaps
//! an obstacle (parry intersection tests on the links' convex hulls, broad phase through a BVH of
//! the obstacles' AABBs), and no checked pair of links overlaps (self-collision). The base link
//! is not checked against the support it stands on: every obstacle whose top face is within
//! [`SUPPORT_TOLERANCE`] of the base height and under the base point. Motions are checked at
//! `resolution` (radians, Euclidean in joint space) in bisection order.

use std::cell::RefCell;
use std::sync::atomic::{AtomicU8, Ordering};

use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query;
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{Ball, ConvexPolyhedron, Cuboid, Cylinder, RoundShape, SharedShape};

use crate::error::{PlanError, Result};
use crate::robot::ArmModel;
use crate::scene::{validate_objects, ObjectSpec, ShapeSpec};
use crate::validity::{discretized_motion_free, Validator};

/// How far (m) below or above the base an obstacle's top face may be for it to count as the support.
pub const SUPPORT_TOLERANCE: f64 = 0.01;

/// The hulls used between motion samples keep at most this many vertices (GJK's cost grows
/// with the vertex count)...
pub const PADDED_HULL_VERTICES: usize = 40;
/// ...and the simplification stops once every vertex of the true hull is this close (m).
pub const PADDED_HULL_TOLERANCE: f64 = 0.001;

/// A conservative simplification of a convex hull: a sub-hull of at most `max_vertices` of its
/// vertices (chosen greedily, farthest vertex first) and the largest distance `d` from a vertex of
/// the full hull to it. The sub-hull dilated by `d` contains the full hull.
pub fn simplified_hull(hull: &ConvexPolyhedron, max_vertices: usize, tolerance: f64) -> (ConvexPolyhedron, f64) {
    let pts = hull.points();
    if pts.len() <= max_vertices {
        return (hull.clone(), 0.0);
    }
    // Seed with the extreme vertices along the axes and the cube diagonals.
    let mut chosen: Vec<usize> = Vec::new();
    for d in [
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
        [1.0, 1.0, 1.0],
        [1.0, 1.0, -1.0],
        [1.0, -1.0, 1.0],
        [1.0, -1.0, -1.0],
        [-1.0, 1.0, 1.0],
        [-1.0, 1.0, -1.0],
        [-1.0, -1.0, 1.0],
        [-1.0, -1.0, -1.0],
    ] {
        let dir = Vector::new(d[0], d[1], d[2]);
        let best = (0..pts.len()).max_by(|&a, &b| pts[a].dot(dir).total_cmp(&pts[b].dot(dir))).unwrap_or(0);
        if !chosen.contains(&best) {
            chosen.push(best);
        }
    }
    let mut best: Option<(ConvexPolyhedron, f64)> = None;
    while chosen.len() <= max_vertices {
        let sub: Vec<Vector> = chosen.iter().map(|&i| pts[i]).collect();
        let Some(poly) = ConvexPolyhedron::from_convex_hull(&sub) else { break };
        let (worst, d) = pts
            .iter()
            .enumerate()
            .map(|(i, p)| (i, poly.distance_to_local_point(*p, true)))
            .fold((0, 0.0f64), |acc, x| if x.1 > acc.1 { x } else { acc });
        best = Some((poly, d));
        if d <= tolerance || chosen.contains(&worst) {
            break;
        }
        chosen.push(worst);
    }
    best.unwrap_or_else(|| (hull.clone(), 0.0))
}

/// How far (m) the points of a link may move between the centre of a [`PairTable`] cell and
/// any configuration in it, per joint of the table: the cells are sized to this.
pub const PAIR_CELL_SLACK: f64 = 0.0025;
/// Most cells of one [`PairTable`] (a table that would need more is not built).
pub const PAIR_TABLE_MAX_CELLS: usize = 1 << 16;
/// Extra clearance (m) a [`PairTable`] certificate demands, well above the tolerance of the
/// distance query.
const PAIR_CERTIFICATE_EPS: f64 = 1e-4;

/// What [`ArmWorld::pair_tables`] reports of one [`PairTable`].
#[derive(Debug, Clone, PartialEq)]
pub struct PairTableInfo {
    /// The collision links (the ancestor first).
    pub links: (String, String),
    /// The joints (indices into a configuration) the pair's relative pose depends on.
    pub joints: Vec<usize>,
    pub cells: usize,
    /// Cells certified free so far, and cells found not certifiable so far.
    pub certified: usize,
    pub uncertified: usize,
    /// How far (m) the links may move within a cell (from its centre).
    pub slack: f64,
}

/// Cell states of a [`PairTable`].
const CELL_UNKNOWN: u8 = 0;
const CELL_FREE: u8 = 1;
const CELL_CHECK: u8 = 2;

/// A self-collision pair whose relative pose depends on one or two planned joints only (on the
/// Panda: link5 with link7 and with the hand, which move relative to link5 by joints 6 and 7
/// alone, and sit ~2 cm apart over most of their range, so their boxes overlap and every state
/// check ran GJK on them). The joints' box is cut into cells; a cell is *certified free* when
/// the true hulls, at the cell's centre, are farther apart than the padded hulls' pads plus how
/// far the links can move within the cell ([`ArmModel::pair_reach`]). Then no configuration in
/// the cell can bring the pair (exact or padded) into contact, and the pair is skipped there.
/// Cells are certified on first use and remembered (atomically: a cell's state is a function of
/// the cell alone, so the order in which threads fill the table cannot change any result).
struct PairTable {
    /// Collision-link indices (`i` the ancestor).
    links: (usize, usize),
    /// The joints (indices into `q`): the first `dims` entries count.
    dims: usize,
    joints: [usize; 2],
    lower: [f64; 2],
    width: [f64; 2],
    counts: [usize; 2],
    /// Σ over the joints of (cell width / 2) · reach: the most a point moves from the centre.
    slack: f64,
    cells: Vec<AtomicU8>,
}

impl PairTable {
    /// The table for links `(i, j)` of `model`, if their relative motion allows one.
    fn new(model: &ArmModel, i: usize, j: usize, pads: &[f64]) -> Option<PairTable> {
        let (a, b, reach) = match model.pair_reach(i, j, pads[j]) {
            Some(r) => (i, j, r),
            None => (j, i, model.pair_reach(j, i, pads[i])?),
        };
        if reach.is_empty() || reach.len() > 2 {
            return None;
        }
        let mut t = PairTable {
            links: (a, b),
            dims: reach.len(),
            joints: [0; 2],
            lower: [0.0; 2],
            width: [1.0; 2],
            counts: [1; 2],
            slack: 0.0,
            cells: Vec::new(),
        };
        for (d, &(joint, r)) in reach.iter().enumerate() {
            let (lo, hi) = (*model.lower().get(joint)?, *model.upper().get(joint)?);
            if !(lo.is_finite() && hi.is_finite() && hi > lo && r.is_finite()) {
                return None;
            }
            let count = if r > 0.0 { ((hi - lo) * r / (2.0 * PAIR_CELL_SLACK)).ceil().max(1.0) } else { 1.0 };
            if count > PAIR_TABLE_MAX_CELLS as f64 {
                return None;
            }
            t.joints[d] = joint;
            t.lower[d] = lo;
            t.counts[d] = count as usize;
            t.width[d] = (hi - lo) / count;
            t.slack += 0.5 * t.width[d] * r;
        }
        let total = t.counts[0] * t.counts[1];
        if total > PAIR_TABLE_MAX_CELLS {
            return None;
        }
        t.cells = (0..total).map(|_| AtomicU8::new(CELL_UNKNOWN)).collect();
        Some(t)
    }

    /// The cell holding `q` (`None` outside the joints' limits, or for NaN).
    #[inline]
    fn cell(&self, q: &[f64]) -> Option<usize> {
        let mut index = 0;
        let mut stride = 1;
        for d in 0..self.dims {
            let x = (q[self.joints[d]] - self.lower[d]) / self.width[d];
            // `x` may reach `counts` at the upper limit through rounding: that is the last cell.
            if !(x >= 0.0 && x <= self.counts[d] as f64) {
                return None;
            }
            index += (x as usize).min(self.counts[d] - 1) * stride;
            stride *= self.counts[d];
        }
        Some(index)
    }

    /// Sets the table's joints in `q` to the centre of cell `index`.
    fn centre(&self, index: usize, q: &mut [f64]) {
        let mut rest = index;
        for d in 0..self.dims {
            let k = rest % self.counts[d];
            rest /= self.counts[d];
            q[self.joints[d]] = self.lower[d] + (k as f64 + 0.5) * self.width[d];
        }
    }
}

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
    /// The link hulls used for the interior points of motions: each simplified to at most
    /// [`PADDED_HULL_VERTICES`] vertices and dilated by `margin` plus the simplification's error
    /// (round hulls), so they contain the true hulls grown by `margin`.
    padded_links: Vec<SharedShape>,
    /// How far each padded link reaches beyond its true hull (m).
    padded_pads: Vec<f64>,
    /// Zeros: the pads of the true hulls.
    exact_pads: Vec<f64>,
    /// The true link hulls (the same shapes as the model's collision links).
    link_shapes: Vec<SharedShape>,
    /// A [`PairTable`] for each self-collision pair that allows one (by pair index).
    pair_tables: Vec<Option<PairTable>>,
    margin: f64,
    resolution: f64,
}

thread_local! {
    static POSES: RefCell<Vec<Pose>> = const { RefCell::new(Vec::new()) };
    /// Scratch for certifying [`PairTable`] cells (a configuration and its link poses).
    static CELL_SCRATCH: RefCell<(Vec<f64>, Vec<Pose>)> = const { RefCell::new((Vec::new(), Vec::new())) };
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
        let mut padded_links = Vec::new();
        let mut padded_pads = Vec::new();
        for l in model.collision_links() {
            match l.shape.as_convex_polyhedron() {
                Some(hull) => {
                    let (inner, d) = simplified_hull(hull, PADDED_HULL_VERTICES, PADDED_HULL_TOLERANCE);
                    let border = margin + d;
                    if border > 0.0 {
                        padded_links.push(SharedShape::new(RoundShape { inner_shape: inner, border_radius: border }));
                    } else {
                        padded_links.push(SharedShape::new(inner));
                    }
                    padded_pads.push(border);
                }
                None => {
                    padded_links.push(l.shape.clone());
                    padded_pads.push(0.0);
                }
            }
        }
        let exact_pads = vec![0.0; padded_links.len()];
        let pair_tables =
            model.self_collision_pairs().iter().map(|&(i, j)| PairTable::new(&model, i, j, &padded_pads)).collect();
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
            padded_pads,
            exact_pads,
            link_shapes,
            pair_tables,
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
    /// (link name, vertices of the hull used between motion samples, its extra dilation beyond
    /// `margin` in metres) for every collision link.
    pub fn padded_hulls(&self) -> Vec<(String, usize, f64)> {
        self.model
            .collision_links()
            .iter()
            .zip(&self.padded_links)
            .zip(&self.padded_pads)
            .map(|((l, s), pad)| {
                let n = s
                    .as_round_convex_polyhedron()
                    .map(|r| r.inner_shape.points().len())
                    .or_else(|| s.as_convex_polyhedron().map(|c| c.points().len()))
                    .unwrap_or(0);
                (l.name.clone(), n, pad - self.margin)
            })
            .collect()
    }
    /// The self-collision pairs that have a [`PairTable`], and how far their tables are filled.
    pub fn pair_tables(&self) -> Vec<PairTableInfo> {
        let links = self.model.collision_links();
        self.pair_tables
            .iter()
            .flatten()
            .map(|t| {
                let count = |state| t.cells.iter().filter(|c| c.load(Ordering::Relaxed) == state).count();
                PairTableInfo {
                    links: (links[t.links.0].name.clone(), links[t.links.1].name.clone()),
                    joints: t.joints[..t.dims].to_vec(),
                    cells: t.cells.len(),
                    certified: count(CELL_FREE),
                    uncertified: count(CELL_CHECK),
                    slack: t.slack,
                }
            })
            .collect()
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
                        query::intersection_test(pose, &*link.shape, &o.pose, &*o.shape)
                            .map_or(true, |r| r.intersecting)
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

    fn link_boxes_overlap(&self, i: usize, pi: &Pose, pad_i: f64, j: usize, pj: &Pose, pad_j: f64) -> bool {
        let (bi, qi) = self.link_box(i, pi, pad_i);
        let (bj, qj) = self.link_box(j, pj, pad_j);
        query::intersection_test(&qi, &bi, &qj, &bj).map_or(true, |r| r.intersecting)
    }

    /// Is the pair of table `t` certified free at `q` (for the true and the padded hulls)? With
    /// `fill`, the cell holding `q` is certified on first use; without, an uncertified cell
    /// answers `false` (a certificate costs a distance query: worth it where many nearby
    /// configurations follow, as along a motion, not for one random sample).
    fn pair_certified_free(&self, t: &PairTable, q: &[f64], fill: bool) -> bool {
        let Some(cell) = t.cell(q) else { return false };
        match t.cells[cell].load(Ordering::Relaxed) {
            CELL_FREE => return true,
            CELL_CHECK => return false,
            _ if !fill => return false,
            _ => {}
        }
        let (i, j) = t.links;
        let free = CELL_SCRATCH.with(|cell_scratch| {
            let (centre, poses) = &mut *cell_scratch.borrow_mut();
            centre.clear();
            centre.extend_from_slice(q);
            t.centre(cell, centre);
            self.model.collision_poses(&self.base, centre, poses);
            let d = query::distance(&poses[i], &*self.padded_links[i], &poses[j], &*self.padded_links[j])
                .map_or(0.0, |d| d.distance);
            d - t.slack > PAIR_CERTIFICATE_EPS
        });
        t.cells[cell].store(if free { CELL_FREE } else { CELL_CHECK }, Ordering::Relaxed);
        free
    }

    /// Collision check with the links dilated by `pad` (`shapes` are the matching link shapes).
    /// `fill_tables`: certify the [`PairTable`] cells met (see [`Self::pair_certified_free`]).
    fn collision_free_with(&self, q: &[f64], shapes: &[SharedShape], pads: &[f64], fill_tables: bool) -> bool {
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
                let pad = pads[li];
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
            for (&(i, j), table) in self.model.self_collision_pairs().iter().zip(&self.pair_tables) {
                let reach = self.link_spheres[i].1 + self.link_spheres[j].1 + pads[i] + pads[j];
                if (centers[i] - centers[j]).length_squared() > reach * reach {
                    continue;
                }
                if table.as_ref().is_some_and(|t| self.pair_certified_free(t, q, fill_tables)) {
                    continue;
                }
                if !self.link_boxes_overlap(i, &poses[i], pads[i], j, &poses[j], pads[j]) {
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
        self.within_limits(q) && self.collision_free_with(q, &self.link_shapes, &self.exact_pads, false)
    }
    /// Samples are checked with the padded hulls (a superset of the true hulls, and cheaper):
    /// a roadmap node is then free with room to spare.
    fn is_free_sample(&self, q: &[f64]) -> bool {
        self.within_limits(q) && self.collision_free_with(q, &self.padded_links, &self.padded_pads, false)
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
            |q| self.within_limits(q) && self.collision_free_with(q, &self.padded_links, &self.padded_pads, true),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn panda_world(objects: &[ObjectSpec]) -> ArmWorld {
        let data = match std::env::var_os("PYBULLET_DATA") {
            Some(dir) => std::path::PathBuf::from(dir),
            None => {
                let script = "import pybullet_data; print(pybullet_data.getDataPath())";
                let out = std::process::Command::new("python3").args(["-c", script]).output().expect("python3");
                std::path::PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
            }
        };
        let model = ArmModel::panda(&data.join("franka_panda").join("panda.urdf"), 0.0).expect("set PYBULLET_DATA");
        ArmWorld::new(model, objects, [0.0, 0.0, 0.75], 0.0, 0.02, 0.005).expect("world")
    }

    #[test]
    fn pair_tables_only_certify_separated_pairs_and_change_no_answer() {
        let table = ObjectSpec {
            id: "table".into(),
            label: "table".into(),
            shape: ShapeSpec::Box { size: [1.6, 1.0, 0.75] },
            center: [0.45, 0.0, 0.375],
            yaw: 0.0,
            obstacle: true,
        };
        let world = panda_world(std::slice::from_ref(&table));
        let tables = world.pair_tables();
        let names: Vec<(&str, &str)> = tables.iter().map(|t| (t.links.0.as_str(), t.links.1.as_str())).collect();
        assert!(
            names.contains(&("panda_link5", "panda_link7")) && names.contains(&("panda_link5", "panda_hand")),
            "{names:?}"
        );
        let mut plain = panda_world(&[table]);
        plain.pair_tables.iter_mut().for_each(|t| *t = None);

        let (lower, upper) = (world.lower().to_vec(), world.upper().to_vec());
        let mut rng = Rng::new(7);
        let mut poses = Vec::new();
        let (mut certified, mut touching) = (0, 0);
        for _ in 0..3000 {
            // Joints 6 and 7 over their whole range; near the limit of joint 6 link5 and the hand touch.
            let q: Vec<f64> = (0..7).map(|k| rng.range(lower[k], upper[k])).collect();
            world.model.collision_poses(&world.base, &q, &mut poses);
            for (t, &(i, j)) in world.pair_tables.iter().zip(world.model.self_collision_pairs()) {
                let Some(t) = t else { continue };
                if !world.pair_certified_free(t, &q, true) {
                    continue;
                }
                certified += 1;
                let padded =
                    query::intersection_test(&poses[i], &*world.padded_links[i], &poses[j], &*world.padded_links[j])
                        .map_or(true, |r| r.intersecting);
                assert!(!padded, "certified pair {i}-{j} overlaps at {q:?}");
                let d = query::distance(&poses[i], &*world.link_shapes[i], &poses[j], &*world.link_shapes[j])
                    .map_or(0.0, |d| d.distance);
                assert!(d > world.padded_pads[i] + world.padded_pads[j], "certified pair {i}-{j} at {d} m at {q:?}");
            }
            touching += usize::from(!plain.is_free(&q));
            assert_eq!(world.is_free(&q), plain.is_free(&q), "{q:?}");
            assert_eq!(world.is_free_sample(&q), plain.is_free_sample(&q), "{q:?}");
            let q2: Vec<f64> = (0..7).map(|k| (q[k] + rng.range(-0.5, 0.5)).clamp(lower[k], upper[k])).collect();
            assert_eq!(world.is_free_motion(&q, &q2), plain.is_free_motion(&q, &q2), "{q:?} -> {q2:?}");
        }
        assert!(certified > 1000, "{certified} certified pair checks");
        assert!(touching > 100, "{touching} colliding samples");
    }

    #[test]
    fn simplified_hull_is_conservative_and_small() {
        let mut rng = Rng::new(5);
        // An ellipsoid-ish cloud: its hull has many vertices.
        let pts: Vec<Vector> = (0..2000)
            .map(|_| {
                let v = Vector::new(rng.normal(), rng.normal(), rng.normal()).normalize();
                Vector::new(0.05 * v.x, 0.04 * v.y, 0.12 * v.z)
            })
            .collect();
        let hull = ConvexPolyhedron::from_convex_hull(&pts).expect("hull");
        assert!(hull.points().len() > 100);
        let (sub, d) = simplified_hull(&hull, 40, 0.001);
        assert!(sub.points().len() <= 40, "{} vertices", sub.points().len());
        assert!(d < 0.01, "error {d}");
        for p in hull.points() {
            // every vertex of the full hull lies within d of the simplified one
            assert!(sub.distance_to_local_point(*p, true) <= d + 1e-12);
        }
        for p in sub.points() {
            // and the simplified hull is made of the full hull's vertices (so it lies inside it)
            assert!(hull.points().iter().any(|q| (*q - *p).length() < 1e-12));
        }
        let small = ConvexPolyhedron::from_convex_hull(&pts[..8]).expect("hull");
        let (same, zero) = simplified_hull(&small, 40, 0.001);
        assert_eq!(same.points().len(), small.points().len());
        assert_eq!(zero, 0.0);
    }
}
