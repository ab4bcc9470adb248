//! A link's `<collision>` elements as the URDF writes them: plain data, read once by the URDF
//! reader. Building query-ready shapes (meshes loaded, parry shapes per moving body) is the job of
//! [`crate::geometry`], which is the only place that opens mesh files.

use crate::spatial::Transform;
use nalgebra::Vector3;

/// One `<collision>` element of a link.
#[derive(Clone, Debug, PartialEq)]
pub struct Collision {
    /// Its `name` attribute, if any.
    pub name: Option<String>,
    /// `<origin>`: pose of the geometry in the link frame.
    pub origin: Transform,
    /// `<geometry>`.
    pub geometry: CollisionGeometry,
    /// Line of the `<collision>` element in the URDF (for messages).
    pub line: u32,
}

/// The shape inside `<geometry>`, in the geometry's own frame (URDF conventions).
#[derive(Clone, Debug, PartialEq)]
pub enum CollisionGeometry {
    /// `<box size="x y z">`: a box of these full side lengths, centred on the origin.
    Box {
        /// Full side lengths (m), each > 0.
        size: Vector3<f64>,
    },
    /// `<cylinder radius length>`: axis along z, centred on the origin.
    Cylinder {
        /// Radius (m), > 0.
        radius: f64,
        /// Full length along z (m), > 0.
        length: f64,
    },
    /// `<sphere radius>`, centred on the origin.
    Sphere {
        /// Radius (m), > 0.
        radius: f64,
    },
    /// `<mesh filename scale>`: a triangle mesh file (STL or OBJ), vertices scaled per axis.
    Mesh {
        /// The file name as written: a path relative to the URDF, an absolute path, a
        /// `file://` URI or a `package://NAME/...` URI.
        filename: String,
        /// Per-axis scale (default `1 1 1`), each non-zero.
        scale: Vector3<f64>,
    },
}

impl CollisionGeometry {
    /// `box`, `cylinder`, `sphere` or `mesh`.
    pub fn kind(&self) -> &'static str {
        match self {
            CollisionGeometry::Box { .. } => "box",
            CollisionGeometry::Cylinder { .. } => "cylinder",
            CollisionGeometry::Sphere { .. } => "sphere",
            CollisionGeometry::Mesh { .. } => "mesh",
        }
    }

    /// The dimensions in words, e.g. `size 0.1 0.2 0.3`, `radius 0.05 length 0.2`.
    pub fn describe(&self) -> String {
        match self {
            CollisionGeometry::Box { size } => format!("size {} {} {}", size.x, size.y, size.z),
            CollisionGeometry::Cylinder { radius, length } => {
                format!("radius {radius} length {length}")
            }
            CollisionGeometry::Sphere { radius } => format!("radius {radius}"),
            CollisionGeometry::Mesh { filename, scale } => {
                if *scale == Vector3::new(1.0, 1.0, 1.0) {
                    filename.clone()
                } else {
                    format!("{filename} scale {} {} {}", scale.x, scale.y, scale.z)
                }
            }
        }
    }
}
