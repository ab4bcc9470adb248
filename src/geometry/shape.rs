//! One collision shape in its body's frame, and the closed-form or parry queries on it.

use super::{MeshData, Projection, RayHit, SurfacePoint};
use crate::model::CollisionGeometry;
use crate::spatial::Transform;
use nalgebra::{Matrix3, Vector3};
use parry3d_f64::math::Vector;
use parry3d_f64::query::{PointQuery, PointQueryWithLocation, Ray};
use parry3d_f64::shape::{SharedShape, TriMesh, TriMeshFlags};

/// How mesh files are turned into parry shapes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MeshMode {
    /// The file's triangles, with a BVH (exact surface).
    #[default]
    TriMesh,
    /// The convex hull of the file's vertices.
    ConvexHull,
}

/// What a shape is, with its dimensions (for listings).
#[derive(Clone, Debug, PartialEq)]
pub enum ShapeKind {
    /// Box of full side lengths `size`.
    Box {
        /// Full side lengths (m).
        size: Vector3<f64>,
    },
    /// Cylinder along the shape frame's z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Full length (m).
        length: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A mesh file's triangles (or their convex hull).
    Mesh {
        /// The file read.
        path: String,
        /// Triangles kept (of the hull in [`MeshMode::ConvexHull`]).
        triangles: usize,
        /// How it is queried.
        mode: MeshMode,
    },
}

/// One collision shape of a body: its link, pose in the body frame, and parry geometry.
#[derive(Clone)]
pub struct Shape {
    link: String,
    pose: Transform,
    kind: ShapeKind,
    shape: SharedShape,
    /// Triangles of a mesh (or hull) in the shape frame, outward winding, with running areas.
    triangles: Vec<[Vector3<f64>; 3]>,
    cumulative_area: Vec<f64>,
    area: f64,
}

impl std::fmt::Debug for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shape")
            .field("link", &self.link)
            .field("pose", &self.pose)
            .field("kind", &self.kind)
            .field("area", &self.area)
            .finish()
    }
}

fn to_parry(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn to_na(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// Unit vector of `v`, or `fallback` when `v` is (near) zero.
fn unit_or(v: Vector3<f64>, fallback: Vector3<f64>) -> Vector3<f64> {
    let n = v.norm();
    if n > 1e-300 {
        v / n
    } else {
        fallback
    }
}

impl Shape {
    /// A box, cylinder or sphere at `pose` (body frame).
    ///
    /// # Panics
    /// On [`CollisionGeometry::Mesh`] (use [`Shape::mesh`]): a programming error.
    pub(crate) fn primitive(link: &str, pose: Transform, g: &CollisionGeometry) -> Shape {
        use std::f64::consts::PI;
        let (kind, shape, area) = match g {
            CollisionGeometry::Box { size } => {
                let h = size / 2.0;
                (
                    ShapeKind::Box { size: *size },
                    SharedShape::cuboid(h.x, h.y, h.z),
                    2.0 * (size.x * size.y + size.y * size.z + size.z * size.x),
                )
            }
            CollisionGeometry::Cylinder { radius, length } => (
                ShapeKind::Cylinder {
                    radius: *radius,
                    length: *length,
                },
                SharedShape::cylinder(length / 2.0, *radius),
                2.0 * PI * radius * length + 2.0 * PI * radius * radius,
            ),
            CollisionGeometry::Sphere { radius } => (
                ShapeKind::Sphere { radius: *radius },
                SharedShape::ball(*radius),
                4.0 * PI * radius * radius,
            ),
            CollisionGeometry::Mesh { .. } => unreachable!("meshes are built by Shape::mesh"),
        };
        Shape {
            link: link.to_string(),
            pose,
            kind,
            shape,
            triangles: Vec::new(),
            cumulative_area: Vec::new(),
            area,
        }
    }

    /// A mesh at `pose`, its vertices scaled per axis, as a trimesh or a convex hull.
    pub(crate) fn mesh(
        link: &str,
        pose: Transform,
        data: &MeshData,
        scale: &Vector3<f64>,
        mode: MeshMode,
        path: String,
    ) -> Result<Shape, String> {
        let vertices: Vec<Vector3<f64>> = data
            .vertices
            .iter()
            .map(|v| v.component_mul(scale))
            .collect();
        let (vertices, mut indices) = match mode {
            MeshMode::TriMesh => (vertices, data.triangles.clone()),
            MeshMode::ConvexHull => {
                let pts: Vec<Vector> = vertices.iter().map(to_parry).collect();
                let (v, i) = parry3d_f64::transformation::convex_hull(&pts);
                (v.into_iter().map(to_na).collect(), i)
            }
        };
        // Drop degenerate triangles; orient outward (positive enclosed volume), since STL
        // winding is not always right-handed and a negative scale flips it.
        indices.retain(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            (b - a).cross(&(c - a)).norm() > 0.0
        });
        if indices.is_empty() {
            return Err("the mesh has no triangle of non-zero area".into());
        }
        let volume: f64 = indices
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| vertices[i as usize]);
                a.dot(&b.cross(&c))
            })
            .sum();
        if volume < 0.0 {
            for t in indices.iter_mut() {
                t.swap(1, 2);
            }
        }
        let triangles: Vec<[Vector3<f64>; 3]> = indices
            .iter()
            .map(|t| t.map(|i| vertices[i as usize]))
            .collect();
        let mut cumulative_area = Vec::with_capacity(triangles.len());
        let mut area = 0.0;
        for [a, b, c] in &triangles {
            area += 0.5 * (b - a).cross(&(c - a)).norm();
            cumulative_area.push(area);
        }
        let pts: Vec<Vector> = vertices.iter().map(to_parry).collect();
        let shape = match mode {
            MeshMode::ConvexHull => SharedShape::convex_hull(&pts)
                .ok_or_else(|| "its convex hull is degenerate (flat or a line)".to_string())?,
            MeshMode::TriMesh => {
                let flags = TriMeshFlags::MERGE_DUPLICATE_VERTICES
                    | TriMeshFlags::DELETE_DEGENERATE_TRIANGLES
                    | TriMeshFlags::ORIENTED;
                // ORIENTED needs a consistent manifold; an open or non-manifold mesh is kept
                // without it (then "inside" comes from the nearest triangle's normal).
                let mesh = TriMesh::with_flags(pts.clone(), indices.clone(), flags)
                    .or_else(|_| TriMesh::new(pts, indices.clone()))
                    .map_err(|e| format!("not a usable triangle mesh: {e}"))?;
                SharedShape::new(mesh)
            }
        };
        Ok(Shape {
            link: link.to_string(),
            pose,
            kind: ShapeKind::Mesh {
                path,
                triangles: triangles.len(),
                mode,
            },
            shape,
            triangles,
            cumulative_area,
            area,
        })
    }

    /// The parry shape and its pose in the body frame (the shape frame turned to parry's axes),
    /// for the queries between two shapes ([`super::self_collision`]).
    pub(super) fn parry_shape(&self) -> (&SharedShape, Transform) {
        let pose = Transform::new(self.pose.rot * self.parry_to_shape(), self.pose.trans);
        (&self.shape, pose)
    }

    /// The URDF link whose `<collision>` this is.
    pub fn link(&self) -> &str {
        &self.link
    }

    /// Pose of the shape frame in the body frame (link placement ∘ `<collision><origin>`).
    pub fn pose(&self) -> &Transform {
        &self.pose
    }

    /// What it is.
    pub fn kind(&self) -> &ShapeKind {
        &self.kind
    }

    /// Surface area (m²).
    pub fn area(&self) -> f64 {
        self.area
    }

    /// The parry geometry and the pose of parry's local frame in the body frame (the shape
    /// pose, with the quarter turn of a cylinder), for the simulator's contact queries
    /// (`crate::sim::obstacle`, so only with the `sim` feature).
    #[cfg(feature = "sim")]
    pub(crate) fn parry(&self) -> (&SharedShape, Transform) {
        (
            &self.shape,
            Transform::new(self.pose.rot * self.parry_to_shape(), self.pose.trans),
        )
    }

    /// parry's cylinder runs along y, URDF's along z: the rotation parry → shape frame is a
    /// quarter turn about x.
    fn parry_to_shape(&self) -> Matrix3<f64> {
        match self.kind {
            ShapeKind::Cylinder { .. } => {
                Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
            }
            _ => Matrix3::identity(),
        }
    }

    /// Body-frame point → parry's local frame.
    fn to_local(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.parry_to_shape().transpose() * (self.pose.rot.transpose() * (p - self.pose.trans))
    }

    /// parry-local direction → body frame.
    fn dir_to_body(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.pose.rot * (self.parry_to_shape() * v)
    }

    fn point_to_body(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.dir_to_body(p) + self.pose.trans
    }

    /// Outward unit normal at `q`, a point on the surface (parry-local frame): closed form for
    /// the primitives, the face's normal for meshes (`tri`: parry's triangle of a trimesh).
    fn local_normal(&self, q: &Vector3<f64>, tri: Option<usize>) -> Vector3<f64> {
        match &self.kind {
            ShapeKind::Sphere { .. } => unit_or(*q, Vector3::z()),
            ShapeKind::Box { size } => {
                let h = size / 2.0;
                let r = q.component_div(&h).abs();
                let k = if r.x >= r.y && r.x >= r.z {
                    0
                } else if r.y >= r.z {
                    1
                } else {
                    2
                };
                let mut n = Vector3::zeros();
                n[k] = q[k].signum();
                n
            }
            ShapeKind::Cylinder { radius, length } => {
                // parry-local: axis y.
                let radial = Vector3::new(q.x, 0.0, q.z);
                let side = radial.norm() / radius;
                let cap = q.y.abs() / (length / 2.0);
                if side >= cap {
                    unit_or(radial, Vector3::x())
                } else {
                    Vector3::new(0.0, q.y.signum(), 0.0)
                }
            }
            ShapeKind::Mesh { .. } => {
                // `tri` numbers parry's own triangles (it may merge and drop some).
                let [a, b, c] = match (tri, self.shape.as_trimesh()) {
                    (Some(t), Some(mesh)) => {
                        let t = mesh.triangle(t as u32);
                        [to_na(t.a), to_na(t.b), to_na(t.c)]
                    }
                    _ => self.triangles[self.nearest_triangle(q)],
                };
                unit_or((b - a).cross(&(c - a)), Vector3::z())
            }
        }
    }

    /// Index of the triangle nearest to `q` (linear scan; used when parry does not say).
    fn nearest_triangle(&self, q: &Vector3<f64>) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, [a, b, c]) in self.triangles.iter().enumerate() {
            let tri = parry3d_f64::shape::Triangle::new(to_parry(a), to_parry(b), to_parry(c));
            let d = tri.distance_to_local_point(to_parry(q), true);
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    /// The triangle of the trimesh that parry projects onto, if it is a trimesh.
    fn trimesh_triangle(&self, q: Vector) -> Option<(usize, Vector)> {
        let mesh = self.shape.as_trimesh()?;
        let (proj, (tri, _)) = mesh.project_local_point_and_get_location(q, false);
        Some((tri as usize, proj.point))
    }

    /// The closest surface point to `p` (body frame).
    pub fn closest_point(&self, p: &Vector3<f64>) -> Projection {
        let local = self.to_local(p);
        let lp = to_parry(&local);
        let (surface, tri, inside_hint) = match self.trimesh_triangle(lp) {
            Some((tri, point)) => {
                let inside = self
                    .shape
                    .as_trimesh()
                    .and_then(|m| m.pseudo_normals_if_oriented().map(|_| m))
                    .map(|m| m.project_local_point(lp, false).is_inside);
                (to_na(point), Some(tri), inside)
            }
            None => {
                let pr = self.shape.project_local_point(lp, false);
                (to_na(pr.point), None, None)
            }
        };
        let d = local - surface;
        let distance = d.norm();
        let face = self.local_normal(&surface, tri);
        let inside = inside_hint.unwrap_or_else(|| match self.kind {
            ShapeKind::Mesh {
                mode: MeshMode::TriMesh,
                ..
            } => d.dot(&face) < 0.0,
            _ => self.shape.contains_local_point(lp),
        });
        // Off the surface the outward normal at the closest point is along ±(p − q) (exact at
        // edges and vertices too); on it, the face's.
        let normal = if distance > 1e-12 * (1.0 + local.norm()) {
            if inside {
                -d / distance
            } else {
                d / distance
            }
        } else {
            face
        };
        Projection {
            surface: SurfacePoint {
                point: self.point_to_body(&surface),
                normal: self.dir_to_body(&normal),
                shape: 0,
            },
            distance,
            inside,
        }
    }

    /// The first surface crossing of `origin + t·dir`, `0 ≤ t ≤ max_t` (body frame).
    pub fn cast_ray(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_t: f64,
    ) -> Option<RayHit> {
        let o = self.to_local(origin);
        let d = self.parry_to_shape().transpose() * (self.pose.rot.transpose() * dir);
        let ray = Ray::new(to_parry(&o), to_parry(&d));
        let hit = self
            .shape
            .cast_local_ray_and_get_normal(&ray, max_t, false)?;
        let q = o + d * hit.time_of_impact;
        let tri = self.trimesh_triangle(to_parry(&q)).map(|(t, _)| t);
        Some(RayHit {
            t: hit.time_of_impact,
            surface: SurfacePoint {
                point: self.point_to_body(&q),
                normal: self.dir_to_body(&self.local_normal(&q, tri)),
                shape: 0,
            },
        })
    }

    /// A point drawn uniformly over this shape's surface, with its outward normal (body frame).
    pub fn sample_surface<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> SurfacePoint {
        use std::f64::consts::TAU;
        let mut u = || rng.random::<f64>();
        let (q, n) = match &self.kind {
            ShapeKind::Sphere { radius } => {
                // Uniform on the sphere: z uniform in [−1, 1] (Archimedes), angle uniform.
                let z = 2.0 * u() - 1.0;
                let phi = TAU * u();
                let r = (1.0 - z * z).max(0.0).sqrt();
                let n = Vector3::new(r * phi.cos(), r * phi.sin(), z);
                (n * *radius, n)
            }
            ShapeKind::Box { size } => {
                let h = size / 2.0;
                let faces = [size.y * size.z, size.x * size.z, size.x * size.y];
                let pick = u() * 2.0 * (faces[0] + faces[1] + faces[2]);
                let (k, sign) = {
                    let mut acc = 0.0;
                    let mut found = (2, 1.0);
                    'outer: for k in 0..3 {
                        for s in [1.0, -1.0] {
                            acc += faces[k];
                            if pick < acc {
                                found = (k, s);
                                break 'outer;
                            }
                        }
                    }
                    found
                };
                let mut q = Vector3::new(
                    (2.0 * u() - 1.0) * h.x,
                    (2.0 * u() - 1.0) * h.y,
                    (2.0 * u() - 1.0) * h.z,
                );
                q[k] = sign * h[k];
                let mut n = Vector3::zeros();
                n[k] = sign;
                (q, n)
            }
            ShapeKind::Cylinder { radius, length } => {
                // parry-local, axis y.
                let (r, hl) = (*radius, length / 2.0);
                let side = TAU * r * length;
                let cap = std::f64::consts::PI * r * r;
                let pick = u() * (side + 2.0 * cap);
                let phi = TAU * u();
                if pick < side {
                    let y = (2.0 * u() - 1.0) * hl;
                    let n = Vector3::new(phi.cos(), 0.0, phi.sin());
                    (Vector3::new(r * n.x, y, r * n.z), n)
                } else {
                    let s = if pick < side + cap { 1.0 } else { -1.0 };
                    let rr = r * u().sqrt();
                    (
                        Vector3::new(rr * phi.cos(), s * hl, rr * phi.sin()),
                        Vector3::new(0.0, s, 0.0),
                    )
                }
            }
            ShapeKind::Mesh { .. } => {
                let pick = u() * self.area;
                let t = self
                    .cumulative_area
                    .partition_point(|&a| a <= pick)
                    .min(self.triangles.len() - 1);
                let [a, b, c] = self.triangles[t];
                // Uniform in a triangle: fold the unit square onto it.
                let (mut s1, mut s2) = (u(), u());
                if s1 + s2 > 1.0 {
                    s1 = 1.0 - s1;
                    s2 = 1.0 - s2;
                }
                let n = unit_or((b - a).cross(&(c - a)), Vector3::z());
                (a + (b - a) * s1 + (c - a) * s2, n)
            }
        };
        SurfacePoint {
            point: self.point_to_body(&q),
            normal: self.dir_to_body(&n),
            shape: 0,
        }
    }
}
