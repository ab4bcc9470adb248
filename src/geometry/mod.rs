//! Collision geometry of the robot, per moving body, for contact localisation: the shapes of
//! every link's `<collision>` (boxes, cylinders, spheres, STL/OBJ meshes), built once in the
//! body frame (fixed-joint-merged links carry their shapes into the body they merge into), and
//! the queries a contact pipeline needs — the closest surface point to a point, ray casts, the
//! outward surface normal there, and area-uniform surface samples (for a particle filter such as
//! the Contact Particle Filter, Manuelli & Tedrake 2016).
//!
//! A layer above [`crate::model`]: the model records `<collision>` as written
//! ([`crate::model::Collision`]); this module opens the mesh files and is the only place that
//! does. parry does the queries; as in [`crate::sim::contact`], no parry type appears in the
//! public API (nalgebra in, nalgebra out).
//!
//! # Meshes: triangle meshes, not convex hulls
//! A mesh is kept as a parry `TriMesh` (with a BVH) by default: its surface is the file's
//! surface. [`MeshMode::ConvexHull`] replaces it by its convex hull (faster, but a point in a
//! concavity projects onto the hull, off the real surface). Measured on the Panda's collision
//! STLs (`cargo test --release --lib geometry::tests::hull_or_trimesh -- --ignored --nocapture`,
//! 14 000 points 0–5 cm off links 1–7, a loaded shared machine): closest point 5.5 µs per query
//! on the trimesh against 60 µs on the hull (parry's support-map projection), ray cast 1.4 µs
//! against 25 µs, build 9 ms against 19 ms. These meshes are convex already (each hull keeps
//! all 200–300 triangles), so the hull's answer was within 0.38 mm of the real surface here; on
//! a concave mesh it would not be. Triangle meshes are faster and exact: they are the default.
//!
//! # Entry points
//! [`RobotGeometry::build`] (a [`crate::model::Model`] and [`PackagePaths`]), then per body
//! [`BodyGeometry::closest_point`], [`BodyGeometry::cast_ray`], [`BodyGeometry::ray_crossings`],
//! [`BodyGeometry::sample_surface`]. All points and directions are in the body frame (the frame
//! of [`crate::model::Body`]; [`RobotGeometry::base`] for links fixed to the world, in the root
//! frame).

mod mesh;
mod self_collision;
mod shape;

pub use mesh::{read_mesh, MeshData, PackagePaths};
pub use self_collision::{SelfCollision, ShapePair};
pub use shape::{MeshMode, Shape, ShapeKind};

use crate::model::Model;
use nalgebra::Vector3;
use std::path::Path;
use thiserror::Error;

/// Why the collision geometry could not be built.
#[derive(Debug, Error)]
pub enum GeometryError {
    /// A `<mesh>` names a file that cannot be found or read.
    #[error(
        "{urdf}: link '{link}' <collision> (line {line}): mesh '{filename}': {path}: {reason}"
    )]
    Mesh {
        /// The URDF file.
        urdf: String,
        /// The link whose `<collision>` names it.
        link: String,
        /// Line of that `<collision>`.
        line: u32,
        /// The filename as written.
        filename: String,
        /// The path it resolved to (or the filename when it did not resolve).
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// A point on a body's collision surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// The point (body frame).
    pub point: Vector3<f64>,
    /// Unit outward normal of the surface there (body frame).
    pub normal: Vector3<f64>,
    /// Index of the shape in [`BodyGeometry::shapes`].
    pub shape: usize,
}

/// The answer of [`BodyGeometry::closest_point`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// The closest surface point and its normal.
    pub surface: SurfacePoint,
    /// Distance from the query point to it (≥ 0).
    pub distance: f64,
    /// Whether the query point is inside that shape.
    pub inside: bool,
}

/// A ray meeting a body's surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// The ray parameter: the hit is at `origin + t·dir`.
    pub t: f64,
    /// The point hit and the outward normal there.
    pub surface: SurfacePoint,
}

/// The collision shapes of one moving body (or of the fixed base), in its frame.
#[derive(Clone, Debug, Default)]
pub struct BodyGeometry {
    shapes: Vec<Shape>,
    /// Running sum of the shapes' surface areas (for area-uniform sampling).
    cumulative_area: Vec<f64>,
}

impl BodyGeometry {
    fn push(&mut self, s: Shape) {
        let total = self.cumulative_area.last().copied().unwrap_or(0.0);
        self.cumulative_area.push(total + s.area());
        self.shapes.push(s);
    }

    /// Its shapes, each with its link and pose in the body frame.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// Whether the body has no collision shape.
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    /// Total surface area (m²).
    pub fn area(&self) -> f64 {
        self.cumulative_area.last().copied().unwrap_or(0.0)
    }

    /// The closest point of the body's surface to `p` (body frame), over all its shapes; `None`
    /// when it has none. A point inside a shape is projected onto that shape's surface.
    pub fn closest_point(&self, p: &Vector3<f64>) -> Option<Projection> {
        let mut best: Option<Projection> = None;
        for (i, s) in self.shapes.iter().enumerate() {
            let mut pr = s.closest_point(p);
            pr.surface.shape = i;
            if best.is_none_or(|b| pr.distance < b.distance) {
                best = Some(pr);
            }
        }
        best
    }

    /// The first surface crossing of the ray `origin + t·dir`, `0 ≤ t ≤ max_t` (body frame;
    /// `dir` need not be unit). Shapes are hollow here: a ray from inside a shape hits its
    /// surface on the way out.
    pub fn cast_ray(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_t: f64,
    ) -> Option<RayHit> {
        let mut best: Option<RayHit> = None;
        for (i, s) in self.shapes.iter().enumerate() {
            if let Some(mut h) = s.cast_ray(origin, dir, max_t) {
                h.surface.shape = i;
                if best.is_none_or(|b| h.t < b.t) {
                    best = Some(h);
                }
            }
        }
        best
    }

    /// Every surface crossing of the ray for `0 ≤ t ≤ max_t`, in order of `t` (at most
    /// `max_hits`): where a line of action enters and leaves the body.
    pub fn ray_crossings(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_t: f64,
        max_hits: usize,
    ) -> Vec<RayHit> {
        let mut hits = Vec::new();
        let step = 1e-9 * (1.0 + origin.norm()) / dir.norm().max(f64::MIN_POSITIVE);
        let mut t0 = 0.0;
        while hits.len() < max_hits {
            let from = origin + dir * t0;
            let Some(mut h) = self.cast_ray(&from, dir, max_t - t0) else {
                break;
            };
            h.t += t0;
            t0 = h.t + step;
            hits.push(h);
        }
        hits
    }

    /// A point drawn uniformly over the body's whole surface (area-weighted across shapes), with
    /// its outward normal; `None` when the body has no shape.
    pub fn sample_surface<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> Option<SurfacePoint> {
        let total = self.area();
        if self.shapes.is_empty() || total.is_nan() || total <= 0.0 {
            return None;
        }
        let u = rng.random::<f64>() * total;
        let i = self
            .cumulative_area
            .partition_point(|&a| a <= u)
            .min(self.shapes.len() - 1);
        let mut s = self.shapes[i].sample_surface(rng);
        s.shape = i;
        Some(s)
    }
}

/// Build options.
#[derive(Clone, Debug, Default)]
pub struct GeometryOptions {
    /// Where `package://` meshes are.
    pub packages: PackagePaths,
    /// Triangle mesh (default) or convex hull for mesh files.
    pub mesh_mode: MeshMode,
}

/// The robot's collision geometry: one [`BodyGeometry`] per moving body (same indices as
/// [`Model::bodies`]) and one for the links fixed to the world.
#[derive(Clone, Debug)]
pub struct RobotGeometry {
    bodies: Vec<BodyGeometry>,
    base: BodyGeometry,
}

impl RobotGeometry {
    /// Loads every link's collision shapes and places them in the frame of the body the link
    /// moves with (`frame placement ∘ collision origin`). Meshes are read once per file.
    ///
    /// # Errors
    /// [`GeometryError::Mesh`] naming the link, the line, the file as written and the path it
    /// resolved to, when a mesh cannot be found or read.
    pub fn build(model: &Model, opts: &GeometryOptions) -> Result<RobotGeometry, GeometryError> {
        let urdf_dir = Path::new(&model.file)
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        let mut cache: std::collections::HashMap<std::path::PathBuf, MeshData> =
            std::collections::HashMap::new();
        let mut bodies = vec![BodyGeometry::default(); model.nbodies()];
        let mut base = BodyGeometry::default();
        for (link, frame) in model.links.iter().zip(&model.frames) {
            debug_assert_eq!(link.name, frame.name);
            for c in &link.collisions {
                let pose = frame.placement.compose(&c.origin);
                let shape = match &c.geometry {
                    crate::model::CollisionGeometry::Mesh { filename, scale } => {
                        let err = |path: String, reason: String| GeometryError::Mesh {
                            urdf: model.file.clone(),
                            link: link.name.clone(),
                            line: c.line,
                            filename: filename.clone(),
                            path,
                            reason,
                        };
                        let path = opts
                            .packages
                            .resolve(filename, &urdf_dir)
                            .map_err(|r| err(filename.clone(), r))?;
                        if !cache.contains_key(&path) {
                            if !path.is_file() {
                                return Err(err(path.display().to_string(), "no such file".into()));
                            }
                            let data =
                                read_mesh(&path).map_err(|r| err(path.display().to_string(), r))?;
                            cache.insert(path.clone(), data);
                        }
                        Shape::mesh(
                            &link.name,
                            pose,
                            &cache[&path],
                            scale,
                            opts.mesh_mode,
                            path.display().to_string(),
                        )
                        .map_err(|r| err(path.display().to_string(), r))?
                    }
                    g => Shape::primitive(&link.name, pose, g),
                };
                match frame.body {
                    Some(b) => bodies[b].push(shape),
                    None => base.push(shape),
                }
            }
        }
        Ok(RobotGeometry { bodies, base })
    }

    /// The shapes of moving body `i` (index into [`Model::bodies`]).
    pub fn body(&self, i: usize) -> &BodyGeometry {
        &self.bodies[i]
    }

    /// Every moving body's shapes.
    pub fn bodies(&self) -> &[BodyGeometry] {
        &self.bodies
    }

    /// The shapes of links fixed to the world (root frame).
    pub fn base(&self) -> &BodyGeometry {
        &self.base
    }
}

#[cfg(test)]
mod tests;
