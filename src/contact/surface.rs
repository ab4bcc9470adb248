//! The collision surface of one moving body as a dense set of surface samples (point + outward
//! normal, body frame) and a neighbour graph over them.
//!
//! Localization searches over these samples instead of querying the meshes on every tick: the
//! per-tick cost is then a handful of 3×3 products per sample, whatever the mesh (the Contact
//! Particle Filter of Manuelli & Tedrake, IROS 2016, also moves its particles over a
//! pre-sampled surface). The samples come from triangles (any parry shape through
//! `to_trimesh`, or a mesh's own triangles), area-weighted, from a fixed seed so that a run is
//! reproducible.

use crate::geometry::{BodyGeometry, RobotGeometry};
use nalgebra::Vector3;
use parry3d_f64::math::Vector as PVector;
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Shape, TriMesh};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// How many neighbours each sample keeps (the moves of the filters).
pub const NEIGHBOURS: usize = 8;

/// One surface sample, body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// Position on the surface (m, body frame).
    pub point: Vector3<f64>,
    /// Unit outward normal (body frame).
    pub normal: Vector3<f64>,
}

/// The sampled collision surface of one moving body.
#[derive(Clone, Debug)]
pub struct LinkSurface {
    /// URDF link name (what `contact_link` prints).
    pub link: String,
    /// Index of the moving body in [`crate::model::Model::bodies`].
    pub body: usize,
    /// The samples.
    pub samples: Vec<SurfacePoint>,
    /// For each sample, its nearest other samples (indices into `samples`).
    pub neighbours: Vec<[u32; NEIGHBOURS]>,
    /// Target spacing of the samples (m).
    pub spacing: f64,
}

/// Triangles in body-frame coordinates: vertices and index triples, wound counter-clockwise
/// seen from outside.
#[derive(Clone, Debug, Default)]
pub struct Triangles {
    /// Vertices (m, body frame).
    pub vertices: Vec<Vector3<f64>>,
    /// Index triples into `vertices`.
    pub indices: Vec<[u32; 3]>,
}

/// A primitive (or mesh) placed in a body frame, for building a [`LinkSurface`] without a URDF.
#[derive(Clone, Debug)]
pub enum Primitive {
    /// Box with these half extents, centred at `center`.
    Box {
        /// Half extents along the body axes (m).
        half: [f64; 3],
        /// Centre (m, body frame).
        center: [f64; 3],
    },
    /// Sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
        /// Centre (m, body frame).
        center: [f64; 3],
    },
    /// Capsule between two points.
    Capsule {
        /// First end (m, body frame).
        a: [f64; 3],
        /// Second end (m, body frame).
        b: [f64; 3],
        /// Radius (m).
        radius: f64,
    },
    /// Cylinder along the body z axis, centred at `center`.
    CylinderZ {
        /// Half length (m).
        half_length: f64,
        /// Radius (m).
        radius: f64,
        /// Centre (m, body frame).
        center: [f64; 3],
    },
}

fn to_na(v: PVector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

fn pv(v: [f64; 3]) -> PVector {
    PVector::new(v[0], v[1], v[2])
}

impl Triangles {
    /// Appends another set of triangles.
    pub fn extend(&mut self, other: &Triangles) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.indices.extend(
            other
                .indices
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    /// The triangles of a parry shape given as vertices and indices in its own frame, moved by
    /// `rot`, `trans` into the body frame.
    pub fn from_parts(
        vertices: &[Vector3<f64>],
        indices: &[[u32; 3]],
        rot: &nalgebra::Matrix3<f64>,
        trans: &Vector3<f64>,
    ) -> Triangles {
        Triangles {
            vertices: vertices.iter().map(|v| rot * v + trans).collect(),
            indices: indices.to_vec(),
        }
    }

    /// The triangles of a parry triangle mesh (body frame).
    pub fn from_trimesh(mesh: &TriMesh) -> Triangles {
        Triangles {
            vertices: mesh.vertices().iter().map(|v| to_na(*v)).collect(),
            indices: mesh.indices().to_vec(),
        }
    }

    /// Tessellates a primitive (parry's `to_trimesh`, fine enough for 1 mm of chord error on
    /// arm-sized shapes).
    pub fn from_primitive(p: &Primitive) -> Triangles {
        let (v, i, shift) = match p {
            Primitive::Box { half, center } => {
                let (v, i) = Cuboid::new(pv(*half)).to_trimesh();
                (v, i, Vector3::from(*center))
            }
            Primitive::Sphere { radius, center } => {
                let (v, i) = Ball::new(*radius).to_trimesh(24, 12);
                (v, i, Vector3::from(*center))
            }
            Primitive::Capsule { a, b, radius } => {
                let (v, i) = Capsule::new(pv(*a), pv(*b), *radius).to_trimesh(24, 8);
                (v, i, Vector3::zeros())
            }
            Primitive::CylinderZ {
                half_length,
                radius,
                center,
            } => {
                // parry's cylinder is along its y axis: turn it onto z
                let (v, i) = Cylinder::new(*half_length, *radius).to_trimesh(32);
                let v: Vec<PVector> = v
                    .into_iter()
                    .map(|p| PVector::new(p.x, -p.z, p.y))
                    .collect();
                (v, i, Vector3::from(*center))
            }
        };
        Triangles {
            vertices: v.into_iter().map(|p| to_na(p) + shift).collect(),
            indices: i,
        }
    }

    /// Signed volume (positive when wound outward).
    pub fn signed_volume(&self) -> f64 {
        self.indices
            .iter()
            .map(|t| {
                let (a, b, c) = (
                    self.vertices[t[0] as usize],
                    self.vertices[t[1] as usize],
                    self.vertices[t[2] as usize],
                );
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }
}

/// A parry shape's own bounding radius, for messages and spacing choices.
pub fn bounding_radius(shape: &dyn Shape) -> f64 {
    shape.compute_local_bounding_sphere().radius()
}

impl LinkSurface {
    /// Samples `tris` (body frame) at about `spacing` metres between samples (area-weighted
    /// random points from a fixed seed, at least 64, at most `max_samples`), with outward
    /// normals from the winding (flipped as a whole when the mesh is wound inward).
    ///
    /// Returns `None` when the triangles have no area.
    pub fn sample(
        link: &str,
        body: usize,
        tris: &Triangles,
        spacing: f64,
        max_samples: usize,
    ) -> Option<LinkSurface> {
        let flip = if tris.signed_volume() < 0.0 {
            -1.0
        } else {
            1.0
        };
        let mut areas = Vec::with_capacity(tris.indices.len());
        let mut total = 0.0;
        for t in &tris.indices {
            let (a, b, c) = (
                tris.vertices[t[0] as usize],
                tris.vertices[t[1] as usize],
                tris.vertices[t[2] as usize],
            );
            let area = 0.5 * (b - a).cross(&(c - a)).norm();
            total += area;
            areas.push(total);
        }
        if total.is_nan() || total <= 0.0 {
            return None;
        }
        let count = ((total / (spacing * spacing)).ceil() as usize).clamp(64, max_samples.max(64));
        let mut rng = StdRng::seed_from_u64(0x5eed_0000 + body as u64);
        let mut samples = Vec::with_capacity(count);
        while samples.len() < count {
            let u: f64 = rng.random::<f64>() * total;
            let k = areas.partition_point(|&c| c < u).min(areas.len() - 1);
            let t = tris.indices[k];
            let (a, b, c) = (
                tris.vertices[t[0] as usize],
                tris.vertices[t[1] as usize],
                tris.vertices[t[2] as usize],
            );
            let n = (b - a).cross(&(c - a));
            let len = n.norm();
            if len <= 1e-15 {
                continue;
            }
            let (mut r1, mut r2): (f64, f64) = (rng.random(), rng.random());
            if r1 + r2 > 1.0 {
                r1 = 1.0 - r1;
                r2 = 1.0 - r2;
            }
            samples.push(SurfacePoint {
                point: a + (b - a) * r1 + (c - a) * r2,
                normal: n * (flip / len),
            });
        }
        let neighbours = neighbour_graph(&samples);
        Some(LinkSurface {
            link: link.to_string(),
            body,
            samples,
            neighbours,
            spacing: (total / count as f64).sqrt(),
        })
    }
}

/// The `NEIGHBOURS` nearest samples of each sample (brute force: built once, a few thousand
/// samples per link), preferring samples whose normal does not point the opposite way (so that a
/// move does not jump through a thin wall).
fn neighbour_graph(samples: &[SurfacePoint]) -> Vec<[u32; NEIGHBOURS]> {
    let n = samples.len();
    let mut out = Vec::with_capacity(n);
    let mut best: Vec<(f64, u32)> = Vec::with_capacity(NEIGHBOURS + 1);
    for i in 0..n {
        best.clear();
        let si = &samples[i];
        for j in 0..n {
            if j == i {
                continue;
            }
            let sj = &samples[j];
            let mut d = (sj.point - si.point).norm_squared();
            if si.normal.dot(&sj.normal) < -0.5 {
                d *= 16.0;
            }
            if best.len() < NEIGHBOURS || d < best[best.len() - 1].0 {
                let pos = best.partition_point(|e| e.0 <= d);
                best.insert(pos, (d, j as u32));
                best.truncate(NEIGHBOURS);
            }
        }
        let mut row = [i as u32; NEIGHBOURS];
        for (k, e) in best.iter().enumerate() {
            row[k] = e.1;
        }
        out.push(row);
    }
    out
}

impl LinkSurface {
    /// Samples a body's collision geometry (area-uniform points of [`BodyGeometry`], normals
    /// from the shapes), about `spacing` metres apart, at most `max_samples`.
    ///
    /// Returns `None` when the body has no collision shape.
    pub fn from_geometry(
        link: &str,
        body: usize,
        geo: &BodyGeometry,
        spacing: f64,
        max_samples: usize,
    ) -> Option<LinkSurface> {
        let area = geo.area();
        if geo.is_empty() || area.is_nan() || area <= 0.0 {
            return None;
        }
        let count = ((area / (spacing * spacing)).ceil() as usize).clamp(64, max_samples.max(64));
        let mut rng = StdRng::seed_from_u64(0x5eed_0000 + body as u64);
        let mut samples = Vec::with_capacity(count);
        while samples.len() < count {
            let s = geo.sample_surface(&mut rng)?;
            samples.push(SurfacePoint {
                point: s.point,
                normal: s.normal,
            });
        }
        let neighbours = neighbour_graph(&samples);
        Some(LinkSurface {
            link: link.to_string(),
            body,
            samples,
            neighbours,
            spacing: (area / count as f64).sqrt(),
        })
    }
}

/// Default spacing of the surface samples (m): below the 2 cm localization target with room
/// for the noise.
pub const DEFAULT_SPACING: f64 = 0.006;

/// Default cap on samples per body.
pub const DEFAULT_MAX_SAMPLES: usize = 4000;

/// The surfaces of every moving body of `model` that has collision geometry.
pub fn robot_surfaces(
    model: &crate::model::Model,
    geo: &RobotGeometry,
    spacing: f64,
    max_samples: usize,
) -> Vec<LinkSurface> {
    model
        .bodies()
        .iter()
        .enumerate()
        .filter_map(|(i, b)| {
            LinkSurface::from_geometry(&b.name, i, geo.body(i), spacing, max_samples)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_samples_lie_on_the_box_with_outward_normals() {
        let tris = Triangles::from_primitive(&Primitive::Box {
            half: [0.1, 0.05, 0.2],
            center: [0.0, 0.0, 0.1],
        });
        assert!(tris.signed_volume() > 0.0);
        let s = LinkSurface::sample("l", 0, &tris, 0.01, 10_000).unwrap();
        assert!(s.samples.len() > 500);
        for p in &s.samples {
            let c = p.point - Vector3::new(0.0, 0.0, 0.1);
            // on a face: one coordinate at its half extent, the normal along it, outward
            let half = [0.1, 0.05, 0.2];
            let on: Vec<usize> = (0..3)
                .filter(|&k| (c[k].abs() - half[k]).abs() < 1e-9)
                .collect();
            assert!(!on.is_empty(), "{c:?} not on the box");
            assert!(on.iter().any(|&k| p.normal[k] * c[k].signum() > 0.99));
        }
        // neighbours are close
        let mean: f64 = s
            .neighbours
            .iter()
            .enumerate()
            .map(|(i, nb)| (s.samples[nb[0] as usize].point - s.samples[i].point).norm())
            .sum::<f64>()
            / s.samples.len() as f64;
        assert!(
            mean < 2.0 * s.spacing,
            "mean nearest {mean} vs {}",
            s.spacing
        );
    }

    #[test]
    fn cylinder_normals_point_away_from_the_axis() {
        let tris = Triangles::from_primitive(&Primitive::CylinderZ {
            half_length: 0.2,
            radius: 0.05,
            center: [0.0; 3],
        });
        let s = LinkSurface::sample("l", 0, &tris, 0.01, 10_000).unwrap();
        for p in &s.samples {
            if p.point.z.abs() < 0.19 {
                let radial = Vector3::new(p.point.x, p.point.y, 0.0);
                assert!((radial.norm() - 0.05).abs() < 2e-3);
                assert!(p.normal.dot(&radial.normalize()) > 0.95);
            }
        }
    }
}
