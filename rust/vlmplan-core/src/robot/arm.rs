//! Serial-arm model from a URDF: kinematics (joint origins, axes, limits), one convex collision
//! shape per link, forward kinematics, the tool point, and the self-collision pair list.
//!
//! Kinematics follow URDF semantics: a child frame is `parent * origin(xyz, rpy) * motion(q)`,
//! with `R(rpy) = Rz(yaw) * Ry(pitch) * Rx(roll)` and the motion a rotation about the joint axis by
//! `q` (revolute, continuous) or a translation along it by `q` (prismatic).
//!
//! Each link with collision geometry gets one convex hull of all its `<collision>` elements,
//! expressed in the *link* frame, so the pose of a collision shape is its link's frame. Everything
//! [`ArmModel::collision_poses`] needs is precomputed at load: per collision link, a short list of
//! steps from the nearest collision ancestor (constant transforms folded together, one step per
//! joint that depends on `q`), evaluated without allocating.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::ops::Range;
use std::path::Path;

use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::shape::{ConvexPolyhedron, SharedShape};

use super::urdf::{self, Geometry, JointType, Origin};
use crate::error::{PlanError, Result};

/// Limits given to continuous joints (which have none in URDF): one turn.
const CONTINUOUS_LIMITS: (f64, f64) = (-PI, PI);
/// Sides of the prism that circumscribes a `<cylinder>` collision element.
const CYLINDER_SIDES: usize = 24;
/// Vertices of the polyhedron that circumscribes a `<sphere>` collision element.
const SPHERE_POINTS: usize = 64;
/// Slack allowed when checking a held joint's value (finger opening, mimic) against its limits.
const LIMIT_SLACK: f64 = 1e-9;

/// Non-adjacent Panda link pairs that were never in collision in 30,000 uniform samples of the
/// joint limits (the `survey_self_collision_pairs` test; MoveIt's setup assistant disables
/// "never in collision" pairs the same way). The joint limits keep them apart; not checking
/// them halves the cost of a state check. The 22 pairs that can collide stay checked.
pub const PANDA_NEVER_COLLIDING: &[(&str, &str)] = &[
    ("panda_link0", "panda_link2"),
    ("panda_link0", "panda_link3"),
    ("panda_link0", "panda_link4"),
    ("panda_link1", "panda_link3"),
    ("panda_link1", "panda_link4"),
    ("panda_link2", "panda_link4"),
    ("panda_link3", "panda_link5"),
    ("panda_link3", "panda_link6"),
    ("panda_link3", "panda_link7"),
    ("panda_link3", "panda_hand"),
    ("panda_link3", "panda_leftfinger"),
    ("panda_link3", "panda_rightfinger"),
    ("panda_link4", "panda_link6"),
    ("panda_link4", "panda_link7"),
    ("panda_link4", "panda_hand"),
    ("panda_link4", "panda_leftfinger"),
    ("panda_link4", "panda_rightfinger"),
    ("panda_link6", "panda_hand"),
    ("panda_link6", "panda_leftfinger"),
    ("panda_link6", "panda_rightfinger"),
];

/// One link's collision geometry: the convex hull of its collision mesh.
#[derive(Clone)]
pub struct CollisionLink {
    /// URDF link name ("panda_link3").
    pub name: String,
    /// Convex hull of all the link's collision elements (mesh vertices scaled by the mesh
    /// `scale` and placed by each element's `<origin>`), in the *link* frame: the pose to give
    /// parry with this shape is the link's world frame, as returned by
    /// [`ArmModel::collision_poses`].
    pub shape: SharedShape,
}

/// The value of a moving joint: `scale * q[index] + offset`, or just `offset` when the joint does
/// not depend on the planned joints (fingers, mimics of fingers).
#[derive(Clone, Copy, Debug, PartialEq)]
struct JointValue {
    index: Option<usize>,
    scale: f64,
    offset: f64,
}

impl JointValue {
    #[inline]
    fn eval(&self, q: &[f64]) -> f64 {
        match self.index {
            Some(i) => self.scale * q[i] + self.offset,
            None => self.offset,
        }
    }
}

/// The motion of a joint's child frame relative to the joint's origin frame.
#[derive(Clone, Copy, Debug)]
enum Motion {
    Fixed,
    Rotate { axis: Vector, value: JointValue },
    Translate { axis: Vector, value: JointValue },
}

impl Motion {
    /// `frame * motion(q)`.
    #[inline]
    fn apply(&self, frame: Pose, q: &[f64]) -> Pose {
        match *self {
            Motion::Fixed => frame,
            Motion::Rotate { axis, value } if axis == Vector::Z => rotate_about_z(frame, value.eval(q)),
            Motion::Rotate { axis, value } => frame * axis_rotation(axis, value.eval(q)),
            Motion::Translate { axis, value } => frame.prepend_translation(axis * value.eval(q)),
        }
    }

    /// Whether the motion depends on the planned joints.
    fn is_variable(&self) -> bool {
        match self {
            Motion::Fixed => false,
            Motion::Rotate { value, .. } | Motion::Translate { value, .. } => value.index.is_some(),
        }
    }
}

/// The rotation by `angle` about the unit vector `axis`. Written out with std's `sin_cos`
/// (glam's `from_axis_angle` goes through the slower `libm` build parry enables).
#[inline]
fn axis_rotation(axis: Vector, angle: f64) -> Rotation {
    let (s, c) = (0.5 * angle).sin_cos();
    Rotation::from_xyzw(axis.x * s, axis.y * s, axis.z * s, c)
}

/// `frame * Rz(angle)` written out (the Panda's joints all turn about their z axis): the
/// quaternion product with `(0, 0, sin, cos)` of half the angle, the translation unchanged.
#[inline]
fn rotate_about_z(frame: Pose, angle: f64) -> Pose {
    let (s, c) = (0.5 * angle).sin_cos();
    let r = frame.rotation;
    let rotation = Rotation::from_xyzw(r.x * c + r.y * s, r.y * c - r.x * s, r.z * c + r.w * s, r.w * c - r.z * s);
    Pose::from_parts(frame.translation, rotation)
}

/// `rotation * axis`, written out for the z axis (the rotation matrix's third column).
#[inline]
fn rotate_axis(rotation: Rotation, axis: Vector) -> Vector {
    if axis == Vector::Z {
        let (x, y, z, w) = (rotation.x, rotation.y, rotation.z, rotation.w);
        Vector::new(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    } else {
        rotation * axis
    }
}

/// One step of a precomputed chain: `frame <- frame * pre * motion(q)`.
#[derive(Clone, Copy, Debug)]
struct Step {
    pre: Pose,
    motion: Motion,
}

/// A frame computed from an earlier frame (`from`: a collision-link index, or the base when
/// `None`) by the steps `steps` of [`ArmModel::steps`].
#[derive(Clone, Debug)]
struct Segment {
    from: Option<usize>,
    steps: Range<usize>,
}

/// The joint that places a link relative to its parent link.
#[derive(Clone, Debug)]
struct LinkJoint {
    parent: usize,
    origin: Pose,
    motion: Motion,
}

/// A serial arm read from URDF.
#[derive(Clone)]
pub struct ArmModel {
    /// URDF link names, in URDF (document) order.
    link_names: Vec<String>,
    /// Links in depth-first order from the root with the joint placing each (`None`: the root).
    fk_order: Vec<(usize, Option<LinkJoint>)>,
    joint_names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    collision_links: Vec<CollisionLink>,
    base_collision_link: usize,
    self_collision_pairs: Vec<(usize, usize)>,
    /// Steps of all segments.
    steps: Vec<Step>,
    /// How to compute each collision link's frame (one per collision link, parents first).
    collision_segments: Vec<Segment>,
    /// How to compute the tool frame from the base.
    tool_segment: Segment,
}

/// Adds the URDF path to a message.
fn robot_err(urdf: &Path, msg: impl std::fmt::Display) -> PlanError {
    PlanError::InvalidRobot(format!("URDF {}: {msg}", urdf.display()))
}

/// The pose of a URDF `<origin>`.
fn origin_pose(o: &Origin) -> Pose {
    let [roll, pitch, yaw] = o.rpy;
    let rotation = Rotation::from_rotation_z(yaw) * Rotation::from_rotation_y(pitch) * Rotation::from_rotation_x(roll);
    Pose::from_parts(Vector::from_array(o.xyz), rotation)
}

/// Min over the hull's faces of the distance from the origin to the face plane (the radius of the
/// largest origin-centred ball inside the hull; negative if the origin is outside).
fn inradius(hull: &ConvexPolyhedron) -> f64 {
    let adj = hull.vertices_adj_to_face();
    hull.faces()
        .iter()
        .map(|f| f.normal.dot(hull.points()[adj[f.first_vertex_or_edge as usize] as usize]))
        .fold(f64::INFINITY, f64::min)
}

/// Points whose convex hull contains a `<sphere>` of `radius` (and is close to it).
fn sphere_points(radius: f64) -> Vec<Vector> {
    // Fibonacci sphere, then scaled so the hull's faces are at least `radius` from the centre.
    let golden = PI * (3.0 - 5f64.sqrt());
    let unit: Vec<Vector> = (0..SPHERE_POINTS)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / SPHERE_POINTS as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64;
            Vector::new(r * a.cos(), r * a.sin(), z)
        })
        .collect();
    let d = ConvexPolyhedron::from_convex_hull(&unit).map(|h| inradius(&h)).unwrap_or(0.0);
    // A Fibonacci sphere of SPHERE_POINTS points always has an inradius close to 1; the
    // fallback only guards against a failed hull (it never happens with these points).
    let scale = if d > 0.5 { radius / d } else { 2.0 * radius };
    unit.into_iter().map(|p| p * scale).collect()
}

/// The points of one collision element in its own frame (before its `<origin>`).
fn geometry_points(urdf_path: &Path, link: &str, geometry: &Geometry) -> Result<Vec<Vector>> {
    match geometry {
        Geometry::Mesh { filename, scale } => {
            let dir = urdf_path.parent().unwrap_or(Path::new("."));
            let mesh = urdf::resolve_mesh_path(dir, filename);
            let vertices = urdf::read_obj_vertices(&mesh).map_err(|e| match e {
                PlanError::InvalidRobot(m) => robot_err(urdf_path, format!("link {link}: {m}")),
                other => other,
            })?;
            let s = Vector::from_array(*scale);
            Ok(vertices.into_iter().map(|v| Vector::from_array(v) * s).collect())
        }
        Geometry::Box { size } => {
            let h = Vector::from_array(*size) * 0.5;
            Ok((0..8)
                .map(|k| {
                    let sign = |bit: u32| if k & (1 << bit) == 0 { -1.0 } else { 1.0 };
                    Vector::new(sign(0) * h.x, sign(1) * h.y, sign(2) * h.z)
                })
                .collect())
        }
        Geometry::Cylinder { radius, length } => {
            // The prism whose inscribed circle is the cylinder's section.
            let r = radius / (PI / CYLINDER_SIDES as f64).cos();
            let mut pts = Vec::with_capacity(2 * CYLINDER_SIDES);
            for k in 0..CYLINDER_SIDES {
                let a = 2.0 * PI * k as f64 / CYLINDER_SIDES as f64;
                for z in [-0.5 * length, 0.5 * length] {
                    pts.push(Vector::new(r * a.cos(), r * a.sin(), z));
                }
            }
            Ok(pts)
        }
        Geometry::Sphere { radius } => Ok(sphere_points(*radius)),
    }
}

/// Resolves the value of every moving joint (mimics included); `None` for fixed joints.
fn resolve_joint_values(
    urdf_path: &Path,
    joints: &[urdf::Joint],
    direct: &[Option<JointValue>],
) -> Result<Vec<Option<JointValue>>> {
    let by_name: HashMap<&str, usize> = joints.iter().enumerate().map(|(i, j)| (j.name.as_str(), i)).collect();
    let mut values: Vec<Option<JointValue>> = direct.to_vec();
    for start in 0..joints.len() {
        if values[start].is_some() || joints[start].joint_type == JointType::Fixed {
            continue;
        }
        // Follow the mimic chain to a joint with a known value, then unwind.
        let mut chain = vec![start];
        let base = loop {
            let cur = chain[chain.len() - 1];
            let Some(mimic) = &joints[cur].mimic else {
                return Err(robot_err(urdf_path, format!("joint {} has no value", joints[cur].name)));
            };
            let &master = by_name.get(mimic.joint.as_str()).ok_or_else(|| {
                robot_err(urdf_path, format!("joint {} mimics unknown joint {:?}", joints[cur].name, mimic.joint))
            })?;
            if joints[master].joint_type == JointType::Fixed {
                return Err(robot_err(
                    urdf_path,
                    format!("joint {} mimics {}, which is a fixed joint", joints[cur].name, mimic.joint),
                ));
            }
            if let Some(v) = values[master] {
                break v;
            }
            if chain.contains(&master) {
                return Err(robot_err(
                    urdf_path,
                    format!("the mimic joints starting at {} form a cycle", joints[start].name),
                ));
            }
            chain.push(master);
        };
        let mut v = base;
        for &j in chain.iter().rev() {
            let m = joints[j].mimic.as_ref().ok_or_else(|| robot_err(urdf_path, "internal: mimic chain"))?;
            v = JointValue {
                index: v.index,
                scale: m.multiplier * v.scale,
                offset: m.multiplier * v.offset + m.offset,
            };
            values[j] = Some(v);
        }
    }
    Ok(values)
}

/// The kinematic tree of a parsed URDF.
struct Tree {
    root: usize,
    /// The joint whose child each link is (`None` for the root).
    parent_joint: Vec<Option<usize>>,
    /// (parent link, child link) of each joint.
    joint_links: Vec<(usize, usize)>,
    /// Links in depth-first pre-order from the root, children in joint document order.
    dfs: Vec<usize>,
}

impl Tree {
    fn new(path: &Path, model: &urdf::Urdf) -> Result<Tree> {
        let (links, joints) = (&model.links, &model.joints);
        let mut link_index: HashMap<&str, usize> = HashMap::new();
        for (i, l) in links.iter().enumerate() {
            if link_index.insert(l.name.as_str(), i).is_some() {
                return Err(robot_err(path, format!("link name {} is used twice", l.name)));
            }
        }
        let find_link = |name: &str, joint: &str| {
            link_index
                .get(name)
                .copied()
                .ok_or_else(|| robot_err(path, format!("joint {joint} names link {name:?}, which is not defined")))
        };
        let mut parent_joint: Vec<Option<usize>> = vec![None; links.len()];
        let mut child_joints: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
        let mut joint_links = Vec::with_capacity(joints.len());
        for (ji, j) in joints.iter().enumerate() {
            let (p, c) = (find_link(&j.parent, &j.name)?, find_link(&j.child, &j.name)?);
            if let Some(other) = parent_joint[c] {
                let msg = format!(
                    "link {} is the child of two joints ({} and {}); a URDF must be a tree",
                    j.child, joints[other].name, j.name
                );
                return Err(robot_err(path, msg));
            }
            parent_joint[c] = Some(ji);
            child_joints[p].push(ji);
            joint_links.push((p, c));
        }
        let roots: Vec<usize> = (0..links.len()).filter(|&l| parent_joint[l].is_none()).collect();
        let &[root] = roots.as_slice() else {
            let names: Vec<&str> = roots.iter().map(|&l| links[l].name.as_str()).collect();
            let msg = format!(
                "expected one root link, found {} ({}); connect the links with joints",
                roots.len(),
                names.join(", ")
            );
            return Err(robot_err(path, msg));
        };
        let mut dfs = Vec::with_capacity(links.len());
        let mut stack = vec![root];
        while let Some(l) = stack.pop() {
            dfs.push(l);
            stack.extend(child_joints[l].iter().rev().map(|&j| joint_links[j].1));
        }
        if dfs.len() != links.len() {
            return Err(robot_err(path, "the joints form a cycle; a URDF must be a tree"));
        }
        Ok(Tree { root, parent_joint, joint_links, dfs })
    }

    /// The joints from `link` up to the root.
    fn ancestor_joints(&self, mut link: usize) -> Vec<usize> {
        let mut out = Vec::new();
        while let Some(j) = self.parent_joint[link] {
            out.push(j);
            link = self.joint_links[j].0;
        }
        out
    }
}

/// The planned joints (names and limits, chain order) and the value of every joint.
struct JointPlan {
    names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// Per URDF joint; `None` for fixed joints.
    values: Vec<Option<JointValue>>,
}

impl JointPlan {
    fn new(path: &Path, model: &urdf::Urdf, tree: &Tree, tool: usize, finger_opening: f64) -> Result<JointPlan> {
        let joints = &model.joints;
        let tool_chain = tree.ancestor_joints(tool);
        let mut direct: Vec<Option<JointValue>> = vec![None; joints.len()];
        let (mut names, mut lower, mut upper) = (Vec::new(), Vec::new(), Vec::new());
        for ji in tree.dfs.iter().filter_map(|&l| tree.parent_joint[l]) {
            let j = &joints[ji];
            if j.mimic.is_some() {
                continue;
            }
            let (lo, hi) = match j.joint_type {
                JointType::Fixed => continue,
                JointType::Prismatic if !tool_chain.contains(&ji) => {
                    // A finger: held at the requested opening.
                    direct[ji] = Some(JointValue { index: None, scale: 0.0, offset: finger_opening });
                    continue;
                }
                JointType::Continuous => CONTINUOUS_LIMITS,
                JointType::Revolute | JointType::Prismatic => j
                    .limit
                    .map(|lim| (lim.lower, lim.upper))
                    .ok_or_else(|| robot_err(path, format!("joint {} has no <limit lower upper>", j.name)))?,
            };
            direct[ji] = Some(JointValue { index: Some(names.len()), scale: 1.0, offset: 0.0 });
            names.push(j.name.clone());
            lower.push(lo);
            upper.push(hi);
        }
        let values = resolve_joint_values(path, joints, &direct)?;
        // Held joints (fingers and their mimics) must be within their limits.
        for (j, v) in joints.iter().zip(&values) {
            let (Some(JointValue { index: None, offset: held, .. }), Some(lim)) = (v, j.limit) else {
                continue;
            };
            let outside = *held < lim.lower - LIMIT_SLACK || *held > lim.upper + LIMIT_SLACK;
            if j.joint_type != JointType::Continuous && outside {
                return Err(PlanError::InvalidSettings(format!(
                    "finger_opening {finger_opening} m puts joint {} at {held}, outside its limits \
                     [{}, {}]; choose an opening within them",
                    j.name, lim.lower, lim.upper
                )));
            }
        }
        Ok(JointPlan { names, lower, upper, values })
    }

    /// The joint placing the child link of joint `ji`.
    fn link_joint(&self, model: &urdf::Urdf, tree: &Tree, ji: usize) -> LinkJoint {
        let j = &model.joints[ji];
        let axis = Vector::from_array(j.axis);
        let motion = match (j.joint_type, self.values[ji]) {
            (JointType::Revolute | JointType::Continuous, Some(value)) => Motion::Rotate { axis, value },
            (JointType::Prismatic, Some(value)) => Motion::Translate { axis, value },
            _ => Motion::Fixed,
        };
        LinkJoint { parent: tree.joint_links[ji].0, origin: origin_pose(&j.origin), motion }
    }

    /// Whether joint `ji` depends on the planned joints.
    fn is_variable(&self, ji: usize) -> bool {
        self.values[ji].is_some_and(|v| v.index.is_some())
    }
}

/// The convex hull, in the link frame, of all of `link`'s collision elements; `None` if it has
/// none.
fn link_hull(path: &Path, link: &urdf::Link) -> Result<Option<ConvexPolyhedron>> {
    if link.collisions.is_empty() {
        return Ok(None);
    }
    let mut points = Vec::new();
    for c in &link.collisions {
        let pose = origin_pose(&c.origin);
        let element = geometry_points(path, &link.name, &c.geometry)?;
        points.extend(element.into_iter().map(|p| pose.transform_point(p)));
    }
    match ConvexPolyhedron::from_convex_hull(&points) {
        Some(hull) => Ok(Some(hull)),
        None => Err(robot_err(
            path,
            format!(
                "link {}: the convex hull of its {} collision points cannot be built (flat or \
                 degenerate geometry); fix its collision geometry",
                link.name,
                points.len()
            ),
        )),
    }
}

impl ArmModel {
    /// Reads a URDF file. Meshes named `package://X` or relative paths are resolved against the
    /// URDF's directory. `tool_link` names the link whose origin is the end-effector (tool) point.
    /// Prismatic joints that are not among the planned joints (the fingers) are held at
    /// `finger_opening` metres (0 = closed, as PyBullet loads them); joints that `<mimic>` another
    /// follow it.
    ///
    /// Planned joints are the revolute and continuous joints, and the prismatic joints on the
    /// chain from the root to `tool_link`, that do not mimic another joint, in depth-first chain
    /// order. Prismatic joints off that chain are the fingers. See
    /// [`ArmModel::self_collision_pairs`] for the default pair rule.
    pub fn from_urdf(path: &Path, tool_link: &str, finger_opening: f64) -> Result<Self> {
        if !finger_opening.is_finite() {
            return Err(PlanError::InvalidSettings(format!(
                "finger_opening is {finger_opening}; give a finite opening in metres"
            )));
        }
        let model = urdf::read_urdf(path)?;
        let tree = Tree::new(path, &model)?;
        let tool = model.links.iter().position(|l| l.name == tool_link).ok_or_else(|| {
            let names: Vec<&str> = model.links.iter().map(|l| l.name.as_str()).collect();
            let msg = format!("tool link {tool_link:?} is not in the URDF; its links are {}", names.join(", "));
            robot_err(path, msg)
        })?;
        let plan = JointPlan::new(path, &model, &tree, tool, finger_opening)?;
        let link_joints: Vec<Option<LinkJoint>> =
            tree.parent_joint.iter().map(|j| j.map(|j| plan.link_joint(&model, &tree, j))).collect();

        // Collision links (depth-first order) and their hulls in the link frame.
        let mut collision_of_link: Vec<Option<usize>> = vec![None; model.links.len()];
        let mut collision_links = Vec::new();
        let mut collision_link_ids = Vec::new();
        for &l in &tree.dfs {
            if let Some(hull) = link_hull(path, &model.links[l])? {
                collision_of_link[l] = Some(collision_links.len());
                collision_link_ids.push(l);
                let name = model.links[l].name.clone();
                collision_links.push(CollisionLink { name, shape: SharedShape::new(hull) });
            }
        }
        if collision_links.is_empty() {
            return Err(robot_err(path, "no link has <collision> geometry"));
        }

        // Each collision link from its nearest collision ancestor; the tool from the base.
        let mut steps = Vec::new();
        let collision_segments: Vec<Segment> = collision_link_ids
            .iter()
            .map(|&l| build_segment(l, &link_joints, |a| collision_of_link[a], &mut steps))
            .collect();
        let tool_segment = build_segment(tool, &link_joints, |_| None, &mut steps);

        // The planned-dependent joints above each collision link: equal sets = rigidly connected.
        let moving_sets: Vec<Vec<usize>> = collision_link_ids
            .iter()
            .map(|&l| {
                let mut v = tree.ancestor_joints(l);
                v.retain(|&j| plan.is_variable(j));
                v.sort_unstable();
                v
            })
            .collect();
        let base_collision_link = moving_sets.iter().position(Vec::is_empty).ok_or_else(|| {
            let msg = format!(
                "the root link {} has no collision geometry, nor any link fixed to it",
                model.links[tree.root].name
            );
            robot_err(path, msg)
        })?;

        // Self-collision pairs: not parent-child (through links without geometry), not rigidly
        // connected (no planned joint between them).
        let mut self_collision_pairs = Vec::new();
        for i in 0..collision_links.len() {
            for j in i + 1..collision_links.len() {
                let adjacent = collision_segments[j].from == Some(i) || collision_segments[i].from == Some(j);
                let rigid = moving_sets[i] == moving_sets[j];
                if !adjacent && !rigid {
                    self_collision_pairs.push((i, j));
                }
            }
        }

        Ok(ArmModel {
            link_names: model.links.iter().map(|l| l.name.clone()).collect(),
            fk_order: tree.dfs.iter().map(|&l| (l, link_joints[l].clone())).collect(),
            joint_names: plan.names,
            lower: plan.lower,
            upper: plan.upper,
            collision_links,
            base_collision_link,
            self_collision_pairs,
            steps,
            collision_segments,
            tool_segment,
        })
    }

    /// The Franka Panda from pybullet_data's `franka_panda/panda.urdf` with tool point
    /// `panda_grasptarget`, without the self-collision pairs in [`PANDA_NEVER_COLLIDING`].
    pub fn panda(urdf_path: &Path, finger_opening: f64) -> Result<Self> {
        let mut model = Self::from_urdf(urdf_path, "panda_grasptarget", finger_opening)?;
        model.disable_self_collision_pairs(PANDA_NEVER_COLLIDING)?;
        Ok(model)
    }

    /// Number of planned (revolute / continuous / non-finger prismatic) joints: 7 for the Panda.
    pub fn dof(&self) -> usize {
        self.joint_names.len()
    }
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }
    /// Joint limits from the URDF `<limit lower upper>`.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }
    /// Names of all URDF links, in URDF order (the order of [`ArmModel::link_frames`]).
    pub fn link_names(&self) -> &[String] {
        &self.link_names
    }
    /// The links that carry collision geometry, in chain order (base link first).
    pub fn collision_links(&self) -> &[CollisionLink] {
        &self.collision_links
    }
    /// Index into `collision_links()` of the collision link named `name`.
    pub fn collision_link_index(&self, name: &str) -> Option<usize> {
        self.collision_links.iter().position(|c| c.name == name)
    }
    /// Index into `collision_links()` of the link fixed to the base (never checked against the
    /// surface the arm stands on).
    pub fn base_collision_link(&self) -> usize {
        self.base_collision_link
    }

    /// Evaluates a segment starting from `start`.
    #[inline]
    fn eval_segment(&self, start: Pose, steps: &Range<usize>, q: &[f64]) -> Pose {
        self.steps[steps.clone()].iter().fold(start, |f, s| s.motion.apply(f * s.pre, q))
    }

    /// World pose of every collision shape for the arm's base at `base` and joints `q`
    /// (`q.len() == dof()`), written into `out` (cleared first; one entry per collision link).
    pub fn collision_poses(&self, base: &Pose, q: &[f64], out: &mut Vec<Pose>) {
        assert_eq!(q.len(), self.dof(), "collision_poses: q has {} values for a {}-dof arm", q.len(), self.dof());
        out.clear();
        for seg in &self.collision_segments {
            let start = match seg.from {
                Some(k) => out[k],
                None => *base,
            };
            let pose = self.eval_segment(start, &seg.steps, q);
            out.push(pose);
        }
    }
    /// [`ArmModel::collision_poses`] into a slice of exactly one entry per collision link.
    pub fn collision_poses_into(&self, base: &Pose, q: &[f64], out: &mut [Pose]) {
        assert_eq!(q.len(), self.dof(), "collision_poses: q has {} values for a {}-dof arm", q.len(), self.dof());
        for (k, seg) in self.collision_segments.iter().enumerate() {
            let start = match seg.from {
                Some(p) => out[p],
                None => *base,
            };
            out[k] = self.eval_segment(start, &seg.steps, q);
        }
    }
    /// [`ArmModel::collision_poses_into`], also writing the world axis (a point on it, unit
    /// direction) of every planned joint whose rotation moves a collision link into `axes`
    /// (indexed by joint; entries of other joints are left as they were).
    pub fn collision_poses_and_axes_into(
        &self,
        base: &Pose,
        q: &[f64],
        out: &mut [Pose],
        axes: &mut [(Vector, Vector)],
    ) {
        assert_eq!(q.len(), self.dof(), "collision_poses: q has {} values for a {}-dof arm", q.len(), self.dof());
        for (k, seg) in self.collision_segments.iter().enumerate() {
            let mut frame = match seg.from {
                Some(p) => out[p],
                None => *base,
            };
            for step in &self.steps[seg.steps.clone()] {
                frame *= step.pre;
                if let Motion::Rotate { axis, value: JointValue { index: Some(j), .. } } = step.motion {
                    if let Some(a) = axes.get_mut(j) {
                        *a = (frame.translation, rotate_axis(frame.rotation, axis));
                    }
                }
                frame = step.motion.apply(frame, q);
            }
            out[k] = frame;
        }
    }
    /// `true` when every planned joint that moves a collision link does so by one rotation of
    /// unit scale (no prismatic planned joint, no joint mimicking a planned one): then a link's
    /// points move by at most the sum over those joints of |Δq| times their distance from the
    /// joint's axis.
    pub fn simple_revolute_chain(&self) -> bool {
        let mut seen = vec![false; self.dof()];
        for seg in &self.collision_segments {
            for step in &self.steps[seg.steps.clone()] {
                match step.motion {
                    Motion::Fixed => {}
                    Motion::Rotate { value, .. } | Motion::Translate { value, .. } => {
                        let Some(j) = value.index else { continue };
                        let prismatic = matches!(step.motion, Motion::Translate { .. });
                        if prismatic || value.scale.abs() != 1.0 || seen[j] {
                            return false;
                        }
                        seen[j] = true;
                    }
                }
            }
        }
        true
    }
    /// World frame of every URDF link (name, pose), in URDF order.
    pub fn link_frames(&self, base: &Pose, q: &[f64]) -> Vec<(String, Pose)> {
        assert_eq!(q.len(), self.dof(), "link_frames: q has {} values for a {}-dof arm", q.len(), self.dof());
        let mut frames = vec![*base; self.link_names.len()];
        for (l, joint) in &self.fk_order {
            if let Some(j) = joint {
                frames[*l] = j.motion.apply(frames[j.parent] * j.origin, q);
            }
        }
        self.link_names.iter().cloned().zip(frames).collect()
    }
    /// World position of the tool point.
    pub fn end_effector(&self, base: &Pose, q: &[f64]) -> [f64; 3] {
        assert_eq!(q.len(), self.dof(), "end_effector: q has {} values for a {}-dof arm", q.len(), self.dof());
        self.eval_segment(*base, &self.tool_segment.steps, q).translation.to_array()
    }
    /// How far the points of collision link `j` can move relative to collision link `i` when the
    /// joints change: `(joint index, metres per radian)` for every planned joint that moves `j`
    /// in `i`'s frame, such that a change `Δq` moves no point of `j`'s hull by more than
    /// `Σ reach · |Δq[index]|` relative to `i` (whatever the other joints). `None` unless `i` is
    /// a proper ancestor of `j` whose chain down to `j` has only revolute motions. `dilation`
    /// (m) extends the bound to `j`'s hull grown by that much (a round hull).
    ///
    /// The bound: a rotation by `δ` about an axis moves a point at distance `r` from the axis
    /// by at most `r · |δ|`. For the last joint of the chain, `r` is the largest distance of a
    /// hull vertex from its axis (the hull turns rigidly about that axis, so this does not
    /// change). For an earlier joint `k` it is bounded by a sum of distances that no joint of
    /// the chain changes: from joint `k + 1`'s origin to joint `k`'s axis, between consecutive
    /// joint origins further down, and from the last joint's origin to the farthest vertex.
    pub fn pair_reach(&self, i: usize, j: usize, dilation: f64) -> Option<Vec<(usize, f64)>> {
        self.chain_reach(Some(i), j, dilation).filter(|r| !r.is_empty())
    }
    /// [`ArmModel::pair_reach`] relative to the base frame: how far the points of collision
    /// link `j` can move in the world (the base is fixed). Empty for links rigidly fixed to the
    /// base; `None` when a planned prismatic joint moves `j` (the bound covers rotations only).
    pub fn base_reach(&self, j: usize, dilation: f64) -> Option<Vec<(usize, f64)>> {
        self.collision_links.get(j)?;
        self.chain_reach(None, j, dilation)
    }
    /// The reach bound of link `j` relative to collision link `from` (the base when `None`).
    fn chain_reach(&self, from: Option<usize>, j: usize, dilation: f64) -> Option<Vec<(usize, f64)>> {
        if from == Some(j) {
            return None;
        }
        // The segments from `from` down to j.
        let mut segments = Vec::new();
        let mut k = j;
        loop {
            let seg = self.collision_segments.get(k)?;
            segments.push(seg.steps.clone());
            match seg.from {
                p if p == from => break,
                Some(p) => k = p,
                None => return None,
            }
        }
        let hull = self.collision_links.get(j)?.shape.as_convex_polyhedron()?;
        // Walk the chain in i's frame at an arbitrary configuration (the bound holds for all).
        let q = vec![0.0; self.dof()];
        let mut frame = Pose::IDENTITY;
        // (joint index, |scale|, joint origin, axis direction) of each revolute step.
        let mut joints: Vec<(usize, f64, Vector, Vector)> = Vec::new();
        for range in segments.iter().rev() {
            for step in &self.steps[range.clone()] {
                let at = frame * step.pre;
                match step.motion {
                    Motion::Fixed => {}
                    Motion::Rotate { axis, value } => {
                        if let Some(index) = value.index {
                            joints.push((index, value.scale.abs(), at.translation, at.rotation * axis));
                        }
                    }
                    Motion::Translate { value, .. } => {
                        if value.index.is_some() {
                            return None;
                        }
                    }
                }
                frame = step.motion.apply(at, &q);
            }
        }
        let Some((&(_, _, last_origin, last_axis), earlier)) = joints.split_last() else {
            return Some(Vec::new());
        };
        let vertices: Vec<Vector> = hull.points().iter().map(|p| frame.transform_point(*p)).collect();
        let off_axis = |p: Vector, origin: Vector, axis: Vector| {
            let d = p - origin;
            (d - axis * d.dot(axis)).length()
        };
        // (Distance to a point or a line is convex: a hull's farthest point is a vertex.)
        let farthest_from_axis =
            dilation + vertices.iter().map(|&p| off_axis(p, last_origin, last_axis)).fold(0.0, f64::max);
        let farthest_from_origin = dilation + vertices.iter().map(|&p| (p - last_origin).length()).fold(0.0, f64::max);
        let mut radii = vec![0.0; joints.len()];
        radii[earlier.len()] = farthest_from_axis;
        // Running sum of the origin-to-origin distances below joint k + 1, plus the reach of the
        // last origin.
        let mut below = farthest_from_origin;
        for k in (0..earlier.len()).rev() {
            let (_, _, origin, axis) = joints[k];
            let next = joints[k + 1].2;
            radii[k] = off_axis(next, origin, axis) + below;
            below += (next - origin).length();
        }
        let mut out: Vec<(usize, f64)> = Vec::new();
        for (&(index, scale, _, _), r) in joints.iter().zip(radii) {
            match out.iter_mut().find(|(i, _)| *i == index) {
                Some(entry) => entry.1 += scale * r,
                None => out.push((index, scale * r)),
            }
        }
        Some(out)
    }
    /// Pairs (i, j), i < j, of collision-link indices checked for self-collision.
    ///
    /// By default every pair except (a) parent and child in the kinematic tree, where links
    /// without collision geometry are skipped (panda_link7–panda_hand are adjacent), and (b)
    /// links rigidly connected to each other (no planned joint between them, e.g. the hand and
    /// both fingers held at `finger_opening`: their overlap cannot change). Pairs whose convex
    /// hulls overlap although the real links do not can be removed with
    /// [`ArmModel::disable_self_collision_pairs`].
    pub fn self_collision_pairs(&self) -> &[(usize, usize)] {
        &self.self_collision_pairs
    }
    /// Removes the named pairs of collision links from [`ArmModel::self_collision_pairs`]
    /// (either order; pairs not in the list are ignored). Errors if a name is not a collision
    /// link.
    pub fn disable_self_collision_pairs(&mut self, pairs: &[(&str, &str)]) -> Result<()> {
        let index = |name: &str| {
            self.collision_link_index(name).ok_or_else(|| {
                let names: Vec<&str> = self.collision_links.iter().map(|c| c.name.as_str()).collect();
                PlanError::InvalidRobot(format!(
                    "cannot disable self-collision pair: {name:?} is not a collision link; collision links are {}",
                    names.join(", ")
                ))
            })
        };
        let mut remove = Vec::with_capacity(pairs.len());
        for (a, b) in pairs {
            let (i, j) = (index(a)?, index(b)?);
            remove.push((i.min(j), i.max(j)));
        }
        self.self_collision_pairs.retain(|p| !remove.contains(p));
        Ok(())
    }
}

/// Precomputes the frame of link `target` from its nearest proper ancestor `a` for which
/// `start_of(a)` is a collision-link index (or from the base if there is none), appending the
/// steps to `steps`: constant transforms are folded into one step per planned-joint motion.
fn build_segment(
    target: usize,
    link_joints: &[Option<LinkJoint>],
    start_of: impl Fn(usize) -> Option<usize>,
    steps: &mut Vec<Step>,
) -> Segment {
    let mut path = Vec::new();
    let mut l = target;
    let from = loop {
        let Some(j) = &link_joints[l] else { break None };
        path.push(j);
        l = j.parent;
        if let Some(k) = start_of(l) {
            break Some(k);
        }
    };
    let start = steps.len();
    let mut pre = Pose::IDENTITY;
    for j in path.into_iter().rev() {
        pre *= j.origin;
        if j.motion.is_variable() {
            steps.push(Step { pre, motion: j.motion });
            pre = Pose::IDENTITY;
        } else {
            pre = j.motion.apply(pre, &[]);
        }
    }
    if pre != Pose::IDENTITY {
        steps.push(Step { pre, motion: Motion::Fixed });
    }
    Segment { from, steps: start..steps.len() }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;
    use std::process::Command;

    use parry3d_f64::query::intersection_test;

    use super::*;
    use crate::rng::Rng;

    /// PyBullet FK of the Panda, written by tests/fixtures/make_panda_fk_fixture.py.
    const FK_FIXTURE: &str = include_str!("../../tests/fixtures/panda_fk.tsv");
    /// Position tolerance against PyBullet (which reports link frames in f32).
    const POSITION_TOL: f64 = 1e-6;
    /// Tolerance on quaternion components (after fixing the sign) against PyBullet.
    const ORIENTATION_TOL: f64 = 1e-6;
    /// The Panda's usual neutral configuration.
    const PANDA_NEUTRAL: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    /// Joint limits copied from panda.urdf (-3.1416 is the URDF value, not `PI`).
    #[allow(clippy::approx_constant)]
    const PANDA_LOWER: [f64; 7] = [-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671];
    const PANDA_UPPER: [f64; 7] = [2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671];

    /// The pybullet_data directory: $PYBULLET_DATA, else asked from `python3`.
    fn pybullet_data() -> PathBuf {
        if let Some(dir) = std::env::var_os("PYBULLET_DATA") {
            return PathBuf::from(dir);
        }
        let script = "import pybullet_data; print(pybullet_data.getDataPath())";
        if let Ok(out) = Command::new("python3").args(["-c", script]).output() {
            let dir = String::from_utf8_lossy(&out.stdout).trim().to_string();
            if out.status.success() && !dir.is_empty() {
                return PathBuf::from(dir);
            }
        }
        panic!(
            "cannot find pybullet_data for the Panda URDF: set PYBULLET_DATA to the pybullet_data \
             directory (the output of `python -c \"{script}\"` in an environment with pybullet)"
        );
    }

    fn panda_urdf() -> PathBuf {
        pybullet_data().join("franka_panda").join("panda.urdf")
    }

    fn panda(finger_opening: f64) -> Result<ArmModel> {
        ArmModel::panda(&panda_urdf(), finger_opening)
    }

    fn pose_from(p: [f64; 3], q: [f64; 4]) -> Pose {
        Pose::from_parts(Vector::from_array(p), Rotation::from_xyzw(q[0], q[1], q[2], q[3]))
    }

    fn neutral_base() -> Pose {
        Pose::IDENTITY
    }

    struct FkCase {
        q: Vec<f64>,
        finger: f64,
        links: Vec<(String, Pose)>,
    }

    /// Parses the fixture: (base pose, cases).
    fn fk_fixture() -> (Pose, Vec<FkCase>) {
        let nums = |w: &[&str]| -> Vec<f64> {
            w.iter().map(|x| x.parse::<f64>().unwrap_or_else(|_| panic!("fixture: bad number {x:?}"))).collect()
        };
        let mut base = None;
        let mut cases: Vec<FkCase> = Vec::new();
        for line in FK_FIXTURE.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
            let w: Vec<&str> = line.split_whitespace().collect();
            match w[0] {
                "base" => {
                    let v = nums(&w[1..8]);
                    base = Some(pose_from([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]));
                }
                "config" => {
                    let v = nums(&w[2..]);
                    cases.push(FkCase { q: v[..7].to_vec(), finger: v[7], links: Vec::new() });
                }
                "link" => {
                    let v = nums(&w[3..10]);
                    let case = cases.last_mut().expect("fixture: link line before config line");
                    case.links.push((w[2].to_string(), pose_from([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]])));
                }
                other => panic!("fixture: unknown line kind {other:?}"),
            }
        }
        (base.expect("fixture has no base line"), cases)
    }

    /// Asserts `got` is within tolerance of `want`; returns the (position, orientation) errors.
    fn assert_pose_close(got: &Pose, want: &Pose, what: &str) -> (f64, f64) {
        let dp = (got.translation - want.translation).length();
        assert!(dp <= POSITION_TOL, "{what}: position off by {dp:e} m: got {got:?}, PyBullet {want:?}");
        let (a, b) = (got.rotation, want.rotation);
        let b = if a.dot(b) < 0.0 { -b } else { b };
        let dq = (a - b).length();
        assert!(dq <= ORIENTATION_TOL, "{what}: orientation off by {dq:e}: got {a:?}, PyBullet {b:?}");
        (dp, dq)
    }

    #[test]
    fn fk_matches_pybullet() -> Result<()> {
        let (base, cases) = fk_fixture();
        assert!(cases.len() >= 20);
        let mut poses = Vec::new();
        let mut worst: (f64, f64) = (0.0, 0.0);
        for (c, case) in cases.iter().enumerate() {
            let arm = panda(case.finger)?;
            let frames = arm.link_frames(&base, &case.q);
            assert_eq!(frames.len(), case.links.len());
            for (name, want) in &case.links {
                let (_, got) = frames
                    .iter()
                    .find(|(n, _)| n == name)
                    .unwrap_or_else(|| panic!("link {name} missing from link_frames"));
                let (dp, dq) = assert_pose_close(got, want, &format!("config {c} link {name}"));
                worst = (worst.0.max(dp), worst.1.max(dq));
                if name == "panda_grasptarget" {
                    let ee = Vector::from_array(arm.end_effector(&base, &case.q));
                    let d = (ee - want.translation).length();
                    assert!(d <= POSITION_TOL, "config {c}: end effector off by {d:e} m");
                }
            }
            // The collision poses are the collision links' frames.
            arm.collision_poses(&base, &case.q, &mut poses);
            assert_eq!(poses.len(), arm.collision_links().len());
            for (link, pose) in arm.collision_links().iter().zip(&poses) {
                let (_, frame) = frames.iter().find(|(n, _)| *n == link.name).expect("collision link frame");
                assert!((pose.translation - frame.translation).length() < 1e-12, "{}", link.name);
                assert!(pose.rotation.abs_diff_eq(frame.rotation, 1e-12), "{}", link.name);
            }
        }
        eprintln!("largest difference to PyBullet: {:e} m, {:e} (quaternion)", worst.0, worst.1);
        Ok(())
    }

    #[test]
    fn panda_joints_limits_and_links() -> Result<()> {
        let arm = panda(0.0)?;
        assert_eq!(arm.dof(), 7);
        let names: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
        assert_eq!(arm.joint_names(), names.as_slice());
        assert_eq!(arm.lower(), PANDA_LOWER.as_slice());
        assert_eq!(arm.upper(), PANDA_UPPER.as_slice());
        let collision: Vec<&str> = arm.collision_links().iter().map(|c| c.name.as_str()).collect();
        let mut expected: Vec<String> = (0..=7).map(|i| format!("panda_link{i}")).collect();
        expected.extend(["panda_hand", "panda_leftfinger", "panda_rightfinger"].map(String::from));
        assert_eq!(collision, expected);
        assert_eq!(arm.collision_links()[arm.base_collision_link()].name, "panda_link0");
        assert_eq!(arm.link_names().len(), 13);
        Ok(())
    }

    #[test]
    fn hulls_contain_their_meshes() -> Result<()> {
        let path = panda_urdf();
        let arm = ArmModel::panda(&path, 0.0)?;
        let model = urdf::read_urdf(&path)?;
        for cl in arm.collision_links() {
            let hull = cl.shape.as_convex_polyhedron().expect("collision shapes are convex polyhedra");
            let n = hull.points().len();
            eprintln!("{}: {n} hull vertices, {} faces", cl.name, hull.faces().len());
            assert!(n >= 4, "{}: hull has {n} vertices", cl.name);
            let link = model.links.iter().find(|l| l.name == cl.name).expect("link in URDF");
            let adj = hull.vertices_adj_to_face();
            for c in &link.collisions {
                let pose = origin_pose(&c.origin);
                for p in geometry_points(&path, &link.name, &c.geometry)? {
                    let p = pose.transform_point(p);
                    for f in hull.faces() {
                        let v0 = hull.points()[adj[f.first_vertex_or_edge as usize] as usize];
                        let out = f.normal.dot(p - v0);
                        assert!(out <= 1e-9, "{}: mesh vertex {p:?} is {out:e} m outside its hull", cl.name);
                    }
                }
            }
        }
        Ok(())
    }

    #[test]
    fn urdf_and_mesh_errors_name_the_file() -> Result<()> {
        let missing = Path::new("/nonexistent/dir/robot.urdf");
        match ArmModel::panda(missing, 0.0) {
            Err(PlanError::InvalidRobot(m)) => {
                assert!(m.contains("/nonexistent/dir/robot.urdf"), "{m}")
            }
            Err(e) => panic!("wrong error {e}"),
            Ok(_) => panic!("loaded a missing file"),
        }
        // The Panda URDF copied to a directory without its meshes.
        let dir = TempDir::new("no-meshes");
        let copy = dir.0.join("panda.urdf");
        std::fs::copy(panda_urdf(), &copy).expect("copy URDF");
        let result = ArmModel::panda(&copy, 0.0);
        match result {
            Err(PlanError::InvalidRobot(m)) => {
                assert!(m.contains("meshes/collision/link0.obj") && m.contains("panda_link0"), "{m}")
            }
            Err(e) => panic!("wrong error {e}"),
            Ok(_) => panic!("loaded without meshes"),
        }
        // Fingers opened beyond their limit.
        assert!(matches!(panda(0.05), Err(PlanError::InvalidSettings(_))));
        // Unknown tool link.
        match ArmModel::from_urdf(&panda_urdf(), "gripper_tip", 0.0) {
            Err(PlanError::InvalidRobot(m)) => assert!(m.contains("gripper_tip"), "{m}"),
            _ => panic!("unknown tool link accepted"),
        }
        Ok(())
    }

    fn pair_names(arm: &ArmModel) -> Vec<(String, String)> {
        let n = |i: usize| arm.collision_links()[i].name.clone();
        arm.self_collision_pairs().iter().map(|&(i, j)| (n(i), n(j))).collect()
    }

    #[test]
    fn self_collision_pairs_skip_adjacent_and_rigid_links() -> Result<()> {
        let preset = panda(0.0)?;
        assert_eq!(preset.self_collision_pairs().len(), 55 - 13 - PANDA_NEVER_COLLIDING.len());
        let mut arm = ArmModel::from_urdf(&panda_urdf(), "panda_grasptarget", 0.0)?;
        let pairs = pair_names(&arm);
        let has = |a: &str, b: &str| pairs.iter().any(|(x, y)| (x == a && y == b) || (x == b && y == a));
        for i in 0..7 {
            assert!(!has(&format!("panda_link{i}"), &format!("panda_link{}", i + 1)));
        }
        for (a, b) in [
            ("panda_link7", "panda_hand"),
            ("panda_hand", "panda_leftfinger"),
            ("panda_hand", "panda_rightfinger"),
            ("panda_leftfinger", "panda_rightfinger"),
            ("panda_link7", "panda_leftfinger"),
        ] {
            assert!(!has(a, b), "{a}-{b} should not be checked");
        }
        assert!(has("panda_link0", "panda_link2") && has("panda_link5", "panda_hand"));
        // 11 links: 55 pairs, 10 parent-child, 3 more rigid (fingers with each other and link7).
        assert_eq!(pairs.len(), 55 - 13);
        for &(i, j) in arm.self_collision_pairs() {
            assert!(i < j);
        }
        arm.disable_self_collision_pairs(&[("panda_hand", "panda_link5")])?;
        assert_eq!(arm.self_collision_pairs().len(), 55 - 14);
        assert!(arm.disable_self_collision_pairs(&[("panda_link5", "no_such_link")]).is_err());
        Ok(())
    }

    /// Self-colliding pairs (names) at `q`.
    fn colliding_pairs(arm: &ArmModel, q: &[f64], poses: &mut Vec<Pose>) -> Vec<(usize, usize)> {
        arm.collision_poses(&neutral_base(), q, poses);
        let links = arm.collision_links();
        arm.self_collision_pairs()
            .iter()
            .copied()
            .filter(|&(i, j)| {
                intersection_test(&poses[i], links[i].shape.as_ref(), &poses[j], links[j].shape.as_ref())
                    .map(|r| r.intersecting)
                    .unwrap_or(true)
            })
            .collect()
    }

    #[test]
    fn pair_reach_bounds_how_far_a_link_moves_relative_to_another() -> Result<()> {
        let arm = panda(0.0)?;
        let index = |name: &str| arm.collision_link_index(name).expect("link");
        let (l5, l7, hand) = (index("panda_link5"), index("panda_link7"), index("panda_hand"));
        // link7 and the hand move relative to link5 by joints 6 and 7 (indices 5, 6) only.
        for j in [l7, hand] {
            let mut joints: Vec<usize> = arm.pair_reach(l5, j, 0.0).expect("reach").iter().map(|r| r.0).collect();
            joints.sort_unstable();
            assert_eq!(joints, vec![5, 6]);
        }
        assert!(arm.pair_reach(l7, l5, 0.0).is_none(), "link7 is not an ancestor of link5");
        assert!(arm.pair_reach(l5, l5, 0.0).is_none());
        assert!(arm.pair_reach(index("panda_leftfinger"), index("panda_rightfinger"), 0.0).is_none());
        let dilated = arm.pair_reach(l5, hand, 0.01).expect("reach");
        for (a, b) in arm.pair_reach(l5, hand, 0.0).expect("reach").iter().zip(&dilated) {
            assert!(b.1 > a.1);
        }
        // Every ancestor pair: no hull vertex moves further (in the ancestor's frame) than the bound.
        let links = arm.collision_links();
        let mut rng = Rng::new(11);
        let (mut poses, mut moved) = (Vec::new(), Vec::new());
        let mut pairs = 0;
        for i in 0..links.len() {
            for j in 0..links.len() {
                let Some(reach) = arm.pair_reach(i, j, 0.0) else { continue };
                pairs += 1;
                let hull = links[j].shape.as_convex_polyhedron().expect("hull");
                for trial in 0..200 {
                    let q: Vec<f64> = (0..7).map(|k| rng.range(arm.lower()[k], arm.upper()[k])).collect();
                    // Small and large joint changes, within the limits.
                    let step = if trial % 2 == 0 { 0.05 } else { 2.0 };
                    let q2: Vec<f64> =
                        (0..7).map(|k| (q[k] + rng.range(-step, step)).clamp(arm.lower()[k], arm.upper()[k])).collect();
                    arm.collision_poses(&Pose::IDENTITY, &q, &mut poses);
                    arm.collision_poses(&Pose::IDENTITY, &q2, &mut moved);
                    let (rel, rel2) = (poses[i].inverse() * poses[j], moved[i].inverse() * moved[j]);
                    let bound: f64 = reach.iter().map(|&(k, r)| r * (q2[k] - q[k]).abs()).sum();
                    for v in hull.points() {
                        let d = (rel.transform_point(*v) - rel2.transform_point(*v)).length();
                        assert!(
                            d <= bound + 1e-9,
                            "{} in {}'s frame moved {d} m > bound {bound} m",
                            links[j].name,
                            links[i].name
                        );
                    }
                }
            }
        }
        assert!(pairs >= 20, "{pairs} ancestor pairs");
        Ok(())
    }

    #[test]
    fn neutral_configuration_is_self_collision_free() -> Result<()> {
        let arm = panda(0.0)?;
        let mut poses = Vec::new();
        let names = |hits: &[(usize, usize)]| -> Vec<(String, String)> {
            let n = |i: usize| arm.collision_links()[i].name.clone();
            hits.iter().map(|&(i, j)| (n(i), n(j))).collect()
        };
        let hits = colliding_pairs(&arm, &PANDA_NEUTRAL, &mut poses);
        assert!(hits.is_empty(), "the neutral configuration self-collides: {:?}", names(&hits));
        // At q = 0 the wrist is folded onto link5 and link5's hull (which fills its concave side)
        // overlaps link7 and the hand; PyBullet's hulls overlap there too (by 0.8 and 4.3 cm).
        let hits = names(&colliding_pairs(&arm, &[0.0; 7], &mut poses));
        let expected: Vec<(String, String)> = [("panda_link5", "panda_link7"), ("panda_link5", "panda_hand")]
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        assert_eq!(hits, expected);
        Ok(())
    }

    /// A temporary directory removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> TempDir {
            let dir = std::env::temp_dir().join(format!("vlmplan-arm-{tag}-{}", std::process::id()));
            std::fs::create_dir_all(&dir).expect("create temp dir");
            TempDir(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            std::fs::remove_dir_all(&self.0).ok();
        }
    }

    /// A toy arm: a continuous joint, a prismatic joint on the tool chain (planned), a fixed
    /// tool link, a revolute joint mimicking the first, and box/cylinder/sphere geometry.
    const TOY_URDF: &str = r#"<robot name="toy">
      <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
      <link name="l1"><collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.05" length="0.5"/></geometry></collision></link>
      <link name="l2">
        <collision><geometry><sphere radius="0.05"/></geometry></collision>
        <collision><origin xyz="0.1 0 0" rpy="0 0 0.3"/><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
      </link>
      <link name="tip"/>
      <link name="follower"><collision><geometry><box size="0.02 0.02 0.02"/></geometry></collision></link>
      <joint name="spin" type="continuous"><parent link="base"/><child link="l1"/>
        <origin xyz="0 0 0.05"/><axis xyz="0 0 1"/></joint>
      <joint name="slide" type="prismatic"><parent link="l1"/><child link="l2"/>
        <origin xyz="0 0 0.5"/><axis xyz="1 0 0"/><limit lower="-0.1" upper="0.2"/></joint>
      <joint name="to_tip" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0 0 0.1"/></joint>
      <joint name="mim" type="revolute"><parent link="l2"/><child link="follower"/>
        <origin xyz="0 0.1 0"/><axis xyz="0 0 1"/><limit lower="-9" upper="9"/>
        <mimic joint="spin" multiplier="2" offset="0.1"/></joint>
    </robot>"#;

    #[test]
    fn toy_arm_joint_kinds_mimic_and_primitive_hulls() -> Result<()> {
        let dir = TempDir::new("toy");
        let path = dir.0.join("toy.urdf");
        std::fs::write(&path, TOY_URDF).expect("write toy URDF");
        let arm = ArmModel::from_urdf(&path, "tip", 0.0)?;
        assert_eq!(arm.joint_names(), ["spin".to_string(), "slide".to_string()].as_slice());
        assert_eq!(arm.lower(), [-PI, -0.1].as_slice());
        assert_eq!(arm.upper(), [PI, 0.2].as_slice());
        let q = [0.5 * PI, 0.1];
        let ee = arm.end_effector(&Pose::IDENTITY, &q);
        let want = [0.0, 0.1, 0.65];
        for k in 0..3 {
            assert!((ee[k] - want[k]).abs() < 1e-12, "end effector {ee:?}, want {want:?}");
        }
        let frames = arm.link_frames(&Pose::IDENTITY, &q);
        let (_, follower) = frames.iter().find(|(n, _)| n == "follower").expect("follower frame");
        let want = Rotation::from_rotation_z(q[0] + 2.0 * q[0] + 0.1);
        assert!(follower.rotation.abs_diff_eq(want, 1e-12) || follower.rotation.abs_diff_eq(-want, 1e-12));
        assert!((follower.translation - Vector::new(-0.1, 0.1, 0.55)).length() < 1e-12);
        // Collision links, base link and pairs (adjacent pairs excluded).
        let names: Vec<&str> = arm.collision_links().iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["base", "l1", "l2", "follower"]);
        assert_eq!(arm.base_collision_link(), 0);
        assert_eq!(arm.self_collision_pairs(), [(0, 2), (0, 3), (1, 3)].as_slice());
        // The primitive hulls contain their primitives.
        let inside = |link: usize, p: Vector| {
            let hull = arm.collision_links()[link].shape.as_convex_polyhedron().expect("hull");
            let adj = hull.vertices_adj_to_face();
            hull.faces()
                .iter()
                .all(|f| f.normal.dot(p - hull.points()[adj[f.first_vertex_or_edge as usize] as usize]) <= 1e-12)
        };
        let mut rng = Rng::new(3);
        for _ in 0..500 {
            let d = Vector::new(rng.normal(), rng.normal(), rng.normal()).normalize();
            assert!(inside(2, d * 0.05), "sphere point {d:?} outside its hull");
            let a = rng.range(0.0, 2.0 * PI);
            let z = rng.range(0.0, 0.5);
            assert!(inside(1, Vector::new(0.05 * a.cos(), 0.05 * a.sin(), z)), "cylinder point outside");
        }
        // The box of l2 was placed by its origin (rotated corner).
        let r = Rotation::from_rotation_z(0.3);
        assert!(inside(2, Vector::new(0.1, 0.0, 0.0) + r * Vector::new(0.05, 0.05, 0.05)));
        Ok(())
    }

    /// Survey (run with `--ignored --nocapture`): the fraction of random configurations in which
    /// each self-collision pair's hulls overlap.
    #[test]
    #[ignore]
    fn survey_self_collision_pairs() -> Result<()> {
        const SAMPLES: usize = 30000;
        const SEED: u64 = 0x5e1f_c011;
        let arm = panda(0.0)?;
        let mut counts = vec![0usize; arm.self_collision_pairs().len()];
        let mut poses = Vec::new();
        let mut rng = Rng::new(SEED);
        let mut q = vec![0.0; arm.dof()];
        let mut free = 0;
        for _ in 0..SAMPLES {
            for (k, v) in q.iter_mut().enumerate() {
                *v = rng.range(arm.lower()[k], arm.upper()[k]);
            }
            let hits = colliding_pairs(&arm, &q, &mut poses);
            free += usize::from(hits.is_empty());
            for h in hits {
                let k = arm.self_collision_pairs().iter().position(|&p| p == h).expect("pair");
                counts[k] += 1;
            }
        }
        eprintln!("{free} of {SAMPLES} samples self-collision free");
        for ((a, b), c) in pair_names(&arm).iter().zip(&counts) {
            eprintln!("{a:>18} {b:<18} {:6.2}%", 100.0 * *c as f64 / SAMPLES as f64);
        }
        Ok(())
    }
}
