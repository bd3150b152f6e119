//! An arm prepared for collision queries, built once per process per URDF and finger opening
//! ([`ArmRobot::panda_shared`]): the kinematic model, each link's [`FastHull`] and enclosing
//! sphere, and the reach bounds the certified motion check uses. A world
//! ([`crate::world::ArmWorld`]) adds only its obstacles.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::SystemTime;

use super::arm::ArmModel;
use super::geometry::{enclosing_sphere, slab_cover, FastHull};
use crate::error::{PlanError, Result};
use parry3d_f64::math::Vector;
use parry3d_f64::query::PointQuery;

/// Most planned joints an [`ArmRobot`] may have.
pub const MAX_DOF: usize = 16;
/// Most spheres in a link's cover.
pub const COVER_SPHERES: usize = 4;
/// Most robots kept by [`ArmRobot::panda_shared`] (distinct URDFs and finger openings).
const CACHE_SIZE: usize = 16;

/// The collision geometry of one link.
pub struct LinkGeometry {
    pub hull: FastHull,
    /// A sphere enclosing the hull (centre in the link frame, radius).
    pub sphere: (Vector, f64),
    /// Spheres whose union contains the hull ([`slab_cover`], at most [`COVER_SPHERES`]), a
    /// tighter prefilter than the enclosing sphere.
    pub cover: Vec<(Vector, f64)>,
    /// A point inside the hull (the sphere's centre if it is inside, else the vertices' mean):
    /// its distance to anything is an upper bound on the hull's.
    pub core: Vector,
    /// Metres the link's points move in the world per radian of each planned joint
    /// ([`ArmModel::base_reach`]), zero for joints that do not move it.
    pub reach: [f64; MAX_DOF],
}

/// A serial arm ready for the arm world: model, link geometry and reach bounds.
pub struct ArmRobot {
    model: ArmModel,
    links: Vec<LinkGeometry>,
    /// For each self-collision pair (in [`ArmModel::self_collision_pairs`] order): metres per
    /// radian the second link moves relative to the first ([`ArmModel::pair_reach`]), or the
    /// sum of both links' world reach when no relative bound exists.
    pair_reach: Vec<[f64; MAX_DOF]>,
    /// For each self-collision pair with a relative bound: the link that moves relative to the
    /// other (the descendant).
    pair_moving: Vec<Option<usize>>,
    /// Whether the distance-from-axis reach bound applies ([`ArmModel::simple_revolute_chain`]).
    axis_bounds: bool,
}

fn reach_array(reach: &[(usize, f64)]) -> [f64; MAX_DOF] {
    let mut out = [0.0; MAX_DOF];
    for &(k, r) in reach {
        out[k] += r;
    }
    out
}

impl ArmRobot {
    /// Prepares `model`: hulls, covers and reach bounds (tens of milliseconds for the Panda).
    pub fn new(model: ArmModel) -> Result<ArmRobot> {
        if model.dof() > MAX_DOF {
            return Err(PlanError::InvalidRobot(format!(
                "the arm has {} planned joints; at most {MAX_DOF} are supported",
                model.dof()
            )));
        }
        let mut links = Vec::with_capacity(model.collision_links().len());
        for (l, link) in model.collision_links().iter().enumerate() {
            let hull = link.shape.as_convex_polyhedron().ok_or_else(|| {
                PlanError::InvalidRobot(format!("link {}: its collision shape is not a convex hull", link.name))
            })?;
            let reach = model.base_reach(l, 0.0).ok_or_else(|| {
                PlanError::InvalidRobot(format!(
                    "link {}: moved by a planned prismatic joint; the certified motion check supports revolute \
                     and continuous planned joints only",
                    link.name
                ))
            })?;
            let sphere = enclosing_sphere(hull.points());
            let core = if hull.contains_local_point(sphere.0) {
                sphere.0
            } else {
                hull.points().iter().fold(Vector::ZERO, |a, p| a + *p) / hull.points().len() as f64
            };
            // Slabs about as long as the hull is thick (a sphere per slab).
            let ext = hull.local_aabb().extents();
            let slabs = (ext.max_element() / ext.min_element().max(1e-9)).round() as usize;
            let cover = slab_cover(hull, slabs.clamp(1, COVER_SPHERES));
            links.push(LinkGeometry { hull: FastHull::new(hull), sphere, cover, core, reach: reach_array(&reach) });
        }
        let (pair_reach, pair_moving) = model
            .self_collision_pairs()
            .iter()
            .map(|&(i, j)| match (model.pair_reach(i, j, 0.0), model.pair_reach(j, i, 0.0)) {
                (Some(r), _) => (reach_array(&r), Some(j)),
                (None, Some(r)) => (reach_array(&r), Some(i)),
                (None, None) => (std::array::from_fn(|k| links[i].reach[k] + links[j].reach[k]), None),
            })
            .unzip();
        let axis_bounds = model.simple_revolute_chain();
        Ok(ArmRobot { model, links, pair_reach, pair_moving, axis_bounds })
    }

    /// The Panda of [`ArmModel::panda`], prepared once per process for each URDF file (path,
    /// size and modification time) and finger opening, and shared by every world after that.
    pub fn panda_shared(urdf: &Path, finger_opening: f64) -> Result<Arc<ArmRobot>> {
        type Key = (PathBuf, u64, Option<SystemTime>, u64);
        type Cache = Mutex<Vec<(Key, Arc<ArmRobot>)>>;
        static CACHE: OnceLock<Cache> = OnceLock::new();
        let meta = std::fs::metadata(urdf).ok();
        let key: Key = (
            std::fs::canonicalize(urdf).unwrap_or_else(|_| urdf.to_path_buf()),
            meta.as_ref().map_or(0, |m| m.len()),
            meta.as_ref().and_then(|m| m.modified().ok()),
            finger_opening.to_bits(),
        );
        let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
        if let Some(robot) = cache.lock().ok().and_then(|c| c.iter().find(|(k, _)| *k == key).map(|(_, r)| r.clone())) {
            return Ok(robot);
        }
        // Built outside the lock (a failed build is not cached: its error names the problem).
        let robot = Arc::new(ArmRobot::new(ArmModel::panda(urdf, finger_opening)?)?);
        if let Ok(mut c) = cache.lock() {
            if let Some((_, r)) = c.iter().find(|(k, _)| *k == key) {
                return Ok(r.clone());
            }
            if c.len() >= CACHE_SIZE {
                c.remove(0);
            }
            c.push((key, robot.clone()));
        }
        Ok(robot)
    }

    pub fn model(&self) -> &ArmModel {
        &self.model
    }
    pub fn links(&self) -> &[LinkGeometry] {
        &self.links
    }
    /// Relative reach of each self-collision pair (see the field).
    pub fn pair_reach(&self) -> &[[f64; MAX_DOF]] {
        &self.pair_reach
    }
    /// The link of each self-collision pair that moves relative to the other, when the pair
    /// has a relative reach bound.
    pub fn pair_moving(&self) -> &[Option<usize>] {
        &self.pair_moving
    }
    /// Whether reach bounds may use the links' distances from the joint axes at a
    /// configuration ([`ArmModel::simple_revolute_chain`]).
    pub fn axis_bounds(&self) -> bool {
        self.axis_bounds
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn panda() -> Arc<ArmRobot> {
        let data = std::env::var_os("PYBULLET_DATA").expect("set PYBULLET_DATA to pybullet_data's directory");
        let urdf = std::path::PathBuf::from(data).join("franka_panda").join("panda.urdf");
        ArmRobot::panda_shared(&urdf, 0.04).expect("panda")
    }

    #[test]
    fn panda_link_geometry_is_exact_and_covered() {
        let robot = panda();
        let mut rng = Rng::new(4);
        for (link, g) in robot.model().collision_links().iter().zip(robot.links()) {
            let hull = link.shape.as_convex_polyhedron().expect("hull");
            assert_eq!(g.hull.points(), hull.points(), "{}", link.name);
            for _ in 0..3000 {
                let d = Vector::new(rng.normal(), rng.normal(), rng.normal());
                let (i, j) = (g.hull.support_index(d), g.hull.scan_support(d));
                let (a, b) = (g.hull.points()[i].dot(d), g.hull.points()[j].dot(d));
                assert!(a >= b - 1e-12, "{}: climb {a} < scan {b}", link.name);
            }
            let (c, r) = g.sphere;
            assert!(hull.points().iter().all(|p| (*p - c).length() <= r), "{}", link.name);
            for _ in 0..3000 {
                let pts = hull.points();
                let w: [f64; 3] = [rng.uniform(), rng.uniform(), rng.uniform()];
                let sum = w.iter().sum::<f64>();
                let p = (0..3).fold(Vector::ZERO, |acc, k| acc + pts[rng.below(pts.len())] * (w[k] / sum));
                assert!(g.cover.iter().any(|&(c, r)| (p - c).length() <= r), "{}: {p:?} outside the cover", link.name);
            }
            assert!(hull.contains_local_point(g.core), "{}", link.name);
            eprintln!(
                "{}: core is the centre: {}; sphere radius {:.1} mm, reach {:?}",
                link.name,
                g.core == g.sphere.0,
                g.sphere.1 * 1e3,
                &g.reach[..7]
            );
        }
    }
}
