//! A small URDF reader (on roxmltree) and a Wavefront OBJ vertex reader.
//!
//! Reads what a kinematic chain with collision geometry needs: links with their `<collision>`
//! elements (origin and geometry: mesh filename/scale, box, cylinder, sphere), and joints
//! (revolute, continuous, prismatic, fixed) with origin xyz/rpy, axis, limit and mimic. Inertial,
//! visual, material, transmission and gazebo elements are ignored. Every error is a
//! [`PlanError::InvalidRobot`] naming the file and the element to fix.

use std::path::{Path, PathBuf};

use roxmltree::Node;

use crate::error::{PlanError, Result};

/// URDF default joint axis when `<axis>` is absent.
const DEFAULT_AXIS: [f64; 3] = [1.0, 0.0, 0.0];
/// URDF default mesh scale when `scale` is absent.
const DEFAULT_SCALE: [f64; 3] = [1.0, 1.0, 1.0];
/// URL scheme of ROS package paths, resolved against the URDF's directory.
const PACKAGE_SCHEME: &str = "package://";
/// URL scheme of plain file paths.
const FILE_SCHEME: &str = "file://";

/// An `<origin xyz rpy>`: translation and roll-pitch-yaw (fixed-axis X, then Y, then Z; the
/// rotation is `Rz(yaw) * Ry(pitch) * Rx(roll)`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Origin {
    pub xyz: [f64; 3],
    pub rpy: [f64; 3],
}

/// The geometry of a `<collision>` element.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// A mesh file; `filename` is as written in the URDF (see [`resolve_mesh_path`]).
    Mesh { filename: String, scale: [f64; 3] },
    /// A box with full side lengths `size`, centred on the element's origin.
    Box { size: [f64; 3] },
    /// A cylinder along the element's z axis, centred on its origin.
    Cylinder { radius: f64, length: f64 },
    /// A sphere centred on the element's origin.
    Sphere { radius: f64 },
}

/// One `<collision>` element of a link.
#[derive(Debug, Clone, PartialEq)]
pub struct Collision {
    /// Pose of the geometry in the link frame.
    pub origin: Origin,
    pub geometry: Geometry,
}

/// A `<link>`.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    pub collisions: Vec<Collision>,
}

/// The joint types this reader supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

/// A `<limit lower upper>` (other attributes ignored); absent attributes are 0 as in URDF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    pub lower: f64,
    pub upper: f64,
}

/// A `<mimic joint multiplier offset>`: value = multiplier * value(joint) + offset.
#[derive(Debug, Clone, PartialEq)]
pub struct Mimic {
    pub joint: String,
    pub multiplier: f64,
    pub offset: f64,
}

/// A `<joint>`.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub joint_type: JointType,
    pub parent: String,
    pub child: String,
    /// Pose of the child frame in the parent frame at joint value 0.
    pub origin: Origin,
    /// Unit axis in the joint (child) frame; URDF default (1, 0, 0) when absent.
    pub axis: [f64; 3],
    pub limit: Option<Limit>,
    pub mimic: Option<Mimic>,
}

/// A parsed URDF: links and joints in document order.
#[derive(Debug, Clone, PartialEq)]
pub struct Urdf {
    pub name: String,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
}

fn invalid(msg: String) -> PlanError {
    PlanError::InvalidRobot(msg)
}

/// Reads and parses a URDF file.
pub fn read_urdf(path: &Path) -> Result<Urdf> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| invalid(format!("cannot read URDF file {}: {e}; check the path", path.display())))?;
    parse_urdf(&text, &path.display().to_string())
}

/// Parses URDF text; `source` names the file in error messages.
pub fn parse_urdf(text: &str, source: &str) -> Result<Urdf> {
    let doc = roxmltree::Document::parse(text).map_err(|e| invalid(format!("URDF {source} is not valid XML: {e}")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "robot" {
        return Err(invalid(format!(
            "URDF {source}: the root element is <{}>, expected <robot>",
            root.tag_name().name()
        )));
    }
    let ctx = Ctx { source };
    let name = root.attribute("name").unwrap_or_default().to_string();
    let mut links = Vec::new();
    let mut joints = Vec::new();
    for node in root.children().filter(Node::is_element) {
        match node.tag_name().name() {
            "link" => links.push(ctx.link(node)?),
            "joint" => joints.push(ctx.joint(node)?),
            _ => {}
        }
    }
    if links.is_empty() {
        return Err(invalid(format!("URDF {source} has no <link> elements")));
    }
    Ok(Urdf { name, links, joints })
}

/// Error-message context: the file being parsed.
struct Ctx<'s> {
    source: &'s str,
}

impl Ctx<'_> {
    fn err(&self, node: Node, what: &str) -> PlanError {
        let pos = node.document().text_pos_at(node.range().start);
        invalid(format!("URDF {} line {}: <{}> {what}", self.source, pos.row, node.tag_name().name()))
    }

    fn required<'a>(&self, node: Node<'a, '_>, attr: &str) -> Result<&'a str> {
        node.attribute(attr).ok_or_else(|| self.err(node, &format!("is missing the attribute `{attr}`")))
    }

    fn number(&self, node: Node, attr: &str, text: &str) -> Result<f64> {
        let v: f64 = text
            .trim()
            .parse()
            .map_err(|_| self.err(node, &format!("attribute `{attr}` = {text:?} is not a number")))?;
        if !v.is_finite() {
            return Err(self.err(node, &format!("attribute `{attr}` = {text:?} is not finite")));
        }
        Ok(v)
    }

    fn number_or(&self, node: Node, attr: &str, default: f64) -> Result<f64> {
        match node.attribute(attr) {
            Some(t) => self.number(node, attr, t),
            None => Ok(default),
        }
    }

    fn vec3(&self, node: Node, attr: &str, text: &str) -> Result<[f64; 3]> {
        let parts: Vec<&str> = text.split_whitespace().collect();
        if parts.len() != 3 {
            return Err(
                self.err(node, &format!("attribute `{attr}` = {text:?} must have 3 numbers separated by spaces"))
            );
        }
        let mut out = [0.0; 3];
        for (o, p) in out.iter_mut().zip(parts) {
            *o = self.number(node, attr, p)?;
        }
        Ok(out)
    }

    fn vec3_or(&self, node: Node, attr: &str, default: [f64; 3]) -> Result<[f64; 3]> {
        match node.attribute(attr) {
            Some(t) => self.vec3(node, attr, t),
            None => Ok(default),
        }
    }

    fn origin(&self, parent: Node) -> Result<Origin> {
        match child(parent, "origin") {
            Some(o) => Ok(Origin { xyz: self.vec3_or(o, "xyz", [0.0; 3])?, rpy: self.vec3_or(o, "rpy", [0.0; 3])? }),
            None => Ok(Origin::default()),
        }
    }

    fn link(&self, node: Node) -> Result<Link> {
        let name = self.required(node, "name")?.to_string();
        let mut collisions = Vec::new();
        for c in node.children().filter(|n| n.has_tag_name("collision")) {
            let origin = self.origin(c)?;
            let g = child(c, "geometry").ok_or_else(|| self.err(c, &format!("of link {name} has no <geometry>")))?;
            collisions.push(Collision { origin, geometry: self.geometry(g, &name)? });
        }
        Ok(Link { name, collisions })
    }

    fn geometry(&self, g: Node, link: &str) -> Result<Geometry> {
        let shape = g.children().find(Node::is_element).ok_or_else(|| {
            self.err(g, &format!("of link {link} is empty; add a <mesh>, <box>, <cylinder> or <sphere>"))
        })?;
        let positive = |attr: &str| -> Result<f64> {
            let v = self.number(shape, attr, self.required(shape, attr)?)?;
            if v <= 0.0 {
                return Err(self.err(shape, &format!("of link {link}: `{attr}` must be positive")));
            }
            Ok(v)
        };
        match shape.tag_name().name() {
            "mesh" => Ok(Geometry::Mesh {
                filename: self.required(shape, "filename")?.to_string(),
                scale: self.vec3_or(shape, "scale", DEFAULT_SCALE)?,
            }),
            "box" => {
                let size = self.vec3(shape, "size", self.required(shape, "size")?)?;
                if size.iter().any(|s| *s <= 0.0) {
                    return Err(self.err(shape, &format!("of link {link}: `size` must be positive")));
                }
                Ok(Geometry::Box { size })
            }
            "cylinder" => Ok(Geometry::Cylinder { radius: positive("radius")?, length: positive("length")? }),
            "sphere" => Ok(Geometry::Sphere { radius: positive("radius")? }),
            other => Err(self.err(
                shape,
                &format!("of link {link}: unsupported geometry <{other}>; use mesh, box, cylinder or sphere"),
            )),
        }
    }

    fn joint(&self, node: Node) -> Result<Joint> {
        let name = self.required(node, "name")?.to_string();
        let type_name = self.required(node, "type")?;
        let joint_type = match type_name {
            "revolute" => JointType::Revolute,
            "continuous" => JointType::Continuous,
            "prismatic" => JointType::Prismatic,
            "fixed" => JointType::Fixed,
            other => {
                return Err(self.err(
                    node,
                    &format!("{name} has type {other:?}; supported: revolute, continuous, prismatic, fixed"),
                ))
            }
        };
        let link_of = |tag: &str| -> Result<String> {
            let n = child(node, tag).ok_or_else(|| self.err(node, &format!("{name} has no <{tag} link=...>")))?;
            Ok(self.required(n, "link")?.to_string())
        };
        let parent = link_of("parent")?;
        let child_link = link_of("child")?;
        let origin = self.origin(node)?;
        let axis = match child(node, "axis") {
            Some(a) => self.vec3_or(a, "xyz", DEFAULT_AXIS)?,
            None => DEFAULT_AXIS,
        };
        let moving = joint_type != JointType::Fixed;
        let axis = if moving {
            let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
            if n < 1e-12 {
                return Err(self.err(node, &format!("{name} has a zero <axis xyz>; give a direction")));
            }
            [axis[0] / n, axis[1] / n, axis[2] / n]
        } else {
            axis
        };
        let limit = match child(node, "limit") {
            Some(l) => {
                let lower = self.number_or(l, "lower", 0.0)?;
                let upper = self.number_or(l, "upper", 0.0)?;
                if lower > upper {
                    return Err(self.err(l, &format!("of joint {name}: lower {lower} > upper {upper}")));
                }
                Some(Limit { lower, upper })
            }
            None => None,
        };
        if limit.is_none() && matches!(joint_type, JointType::Revolute | JointType::Prismatic) {
            return Err(self.err(node, &format!("{name} ({type_name}) has no <limit lower upper>")));
        }
        let mimic = match child(node, "mimic") {
            Some(m) => Some(Mimic {
                joint: self.required(m, "joint")?.to_string(),
                multiplier: self.number_or(m, "multiplier", 1.0)?,
                offset: self.number_or(m, "offset", 0.0)?,
            }),
            None => None,
        };
        Ok(Joint { name, joint_type, parent, child: child_link, origin, axis, limit, mimic })
    }
}

fn child<'a, 'i>(node: Node<'a, 'i>, tag: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|n| n.has_tag_name(tag))
}

/// Resolves a mesh `filename` from a URDF in directory `urdf_dir`.
///
/// `package://X` and relative paths resolve to `urdf_dir/X`; when that file does not exist and
/// `X` starts with a ROS package name (`package://pkg/meshes/a.obj`), `urdf_dir/meshes/a.obj`
/// and `urdf_dir/../pkg/meshes/a.obj` are tried too. `file://` and absolute paths are used as
/// they are. Returns the first existing candidate, or the primary one if none exists (the
/// caller's read error then names it).
pub fn resolve_mesh_path(urdf_dir: &Path, filename: &str) -> PathBuf {
    if let Some(rest) = filename.strip_prefix(FILE_SCHEME) {
        return PathBuf::from(rest);
    }
    let rel = filename.strip_prefix(PACKAGE_SCHEME).unwrap_or(filename);
    let rel_path = Path::new(rel);
    if rel_path.is_absolute() {
        return rel_path.to_path_buf();
    }
    let primary = urdf_dir.join(rel_path);
    if primary.exists() || !filename.starts_with(PACKAGE_SCHEME) {
        return primary;
    }
    let mut parts = rel_path.components();
    parts.next();
    let candidates = [urdf_dir.join(parts.as_path()), urdf_dir.join("..").join(rel_path)];
    candidates.into_iter().find(|c| c.exists()).unwrap_or(primary)
}

/// Reads the vertices (`v x y z [w]` lines) of a Wavefront OBJ file; everything else (faces,
/// normals, texture coordinates, groups, materials) is ignored.
pub fn read_obj_vertices(path: &Path) -> Result<Vec<[f64; 3]>> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        invalid(format!("cannot read mesh file {}: {e}; check the mesh filename in the URDF", path.display()))
    })?;
    parse_obj_vertices(&text, &path.display().to_string())
}

/// Parses the vertices of OBJ text; `source` names the file in error messages.
pub fn parse_obj_vertices(text: &str, source: &str) -> Result<Vec<[f64; 3]>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        if words.next() != Some("v") {
            continue;
        }
        let mut v = [0.0; 3];
        for c in &mut v {
            let word = words.next().ok_or_else(|| {
                invalid(format!("mesh {source} line {}: vertex needs 3 coordinates: {line:?}", i + 1))
            })?;
            *c = word
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| invalid(format!("mesh {source} line {}: {word:?} is not a finite number", i + 1)))?;
        }
        out.push(v);
    }
    if out.is_empty() {
        return Err(invalid(format!("mesh {source} has no vertices (`v x y z` lines); is it an OBJ file?")));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI: &str = r#"<robot name="mini">
      <link name="base"><collision><origin xyz="0 0 0.1"/><geometry><box size="1 2 3"/></geometry></collision></link>
      <link name="arm"><collision><geometry><mesh filename="package://m/a.obj" scale="2 2 2"/></geometry></collision></link>
      <link name="tip"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
        <origin xyz="0 0 1" rpy="0 0 1.5"/><axis xyz="0 0 2"/><limit lower="-1" upper="1"/></joint>
      <joint name="j2" type="prismatic"><parent link="arm"/><child link="tip"/>
        <limit lower="0" upper="0.1"/><mimic joint="j1" multiplier="0.5"/></joint>
    </robot>"#;

    #[test]
    fn parses_links_joints_origin_axis_limit_mimic() -> Result<()> {
        let u = parse_urdf(MINI, "mini.urdf")?;
        assert_eq!(u.name, "mini");
        assert_eq!(u.links.len(), 3);
        assert_eq!(u.links[0].collisions[0].origin.xyz, [0.0, 0.0, 0.1]);
        assert_eq!(u.links[0].collisions[0].geometry, Geometry::Box { size: [1.0, 2.0, 3.0] });
        assert_eq!(
            u.links[1].collisions[0].geometry,
            Geometry::Mesh { filename: "package://m/a.obj".into(), scale: [2.0; 3] }
        );
        let j1 = &u.joints[0];
        assert_eq!(j1.joint_type, JointType::Revolute);
        assert_eq!(j1.axis, [0.0, 0.0, 1.0]);
        assert_eq!(j1.origin.rpy, [0.0, 0.0, 1.5]);
        assert_eq!(j1.limit, Some(Limit { lower: -1.0, upper: 1.0 }));
        let j2 = &u.joints[1];
        assert_eq!(j2.axis, DEFAULT_AXIS);
        assert_eq!(j2.mimic, Some(Mimic { joint: "j1".into(), multiplier: 0.5, offset: 0.0 }));
        Ok(())
    }

    #[test]
    fn bad_numbers_and_types_name_the_file_and_line() {
        let bad = MINI.replace("rpy=\"0 0 1.5\"", "rpy=\"0 zero 1.5\"");
        let e = parse_urdf(&bad, "mini.urdf").expect_err("bad number").to_string();
        assert!(e.contains("mini.urdf") && e.contains("rpy") && e.contains("line 6"), "{e}");
        let bad = MINI.replace("type=\"prismatic\"", "type=\"floating\"");
        let e = parse_urdf(&bad, "mini.urdf").expect_err("bad type").to_string();
        assert!(e.contains("floating"), "{e}");
    }

    #[test]
    fn obj_reads_only_vertex_lines() -> Result<()> {
        let text = "# c\nmtllib x.mtl\nv 1 2 3\nvn 0 0 1\nvt 0 0\nv -1 0.5 2e-1 1.0\nf 1 2 3\n";
        assert_eq!(parse_obj_vertices(text, "a.obj")?, vec![[1.0, 2.0, 3.0], [-1.0, 0.5, 0.2]]);
        let e = parse_obj_vertices("v 1 2\n", "a.obj").expect_err("short").to_string();
        assert!(e.contains("a.obj line 1"), "{e}");
        assert!(parse_obj_vertices("f 1 2 3\n", "a.obj").is_err());
        Ok(())
    }
}
