//! Queries against primitives with known answers, meshes against the primitives they tessellate
//! exactly (a cube), and the URDF robots under `robots/`.

use super::*;
use crate::model::{BuildOptions, CollisionGeometry};
use nalgebra::Vector3;
use rand::{rngs::StdRng, SeedableRng};

fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
    (a - b).norm() <= tol
}

fn body(shapes: Vec<Shape>) -> BodyGeometry {
    let mut b = BodyGeometry::default();
    for s in shapes {
        b.push(s);
    }
    b
}

fn prim(g: CollisionGeometry, pose: Transform) -> Shape {
    Shape::primitive("l", pose, &g)
}

fn box_shape(size: Vector3<f64>, pose: Transform) -> Shape {
    prim(CollisionGeometry::Box { size }, pose)
}

use crate::spatial::Transform;

#[test]
fn box_closest_points_normals_inside() {
    // 0.4 × 0.2 × 0.1 box centred at (1, 0, 0), turned a quarter about z: its long side along y.
    let pose = Transform::new(
        Transform::rotation_about(&Vector3::z(), std::f64::consts::FRAC_PI_2),
        v(1.0, 0.0, 0.0),
    );
    let b = body(vec![box_shape(v(0.4, 0.2, 0.1), pose)]);
    let p = b.closest_point(&v(1.0, 1.0, 0.0)).unwrap();
    assert!(close(&p.surface.point, &v(1.0, 0.2, 0.0), 1e-12), "{p:?}");
    assert!(close(&p.surface.normal, &v(0.0, 1.0, 0.0), 1e-12), "{p:?}");
    assert!((p.distance - 0.8).abs() < 1e-12 && !p.inside);
    // inside, nearest to the +z face (0.05 away, against 0.1 and 0.2)
    let p = b.closest_point(&v(1.0, 0.0, 0.04)).unwrap();
    assert!(p.inside, "{p:?}");
    assert!(close(&p.surface.point, &v(1.0, 0.0, 0.05), 1e-12), "{p:?}");
    assert!(close(&p.surface.normal, &Vector3::z(), 1e-12), "{p:?}");
    // beyond a corner: the normal points from the corner to the query point
    let p = b.closest_point(&v(2.0, 1.2, 1.05)).unwrap();
    assert!(close(&p.surface.point, &v(1.1, 0.2, 0.05), 1e-12), "{p:?}");
    assert!(
        close(&p.surface.normal, &v(0.9, 1.0, 1.0).normalize(), 1e-12),
        "{p:?}"
    );
}

#[test]
fn urdf_cylinders_run_along_z() {
    let pose = Transform::new(nalgebra::Matrix3::identity(), v(0.0, 0.0, 0.5));
    let b = body(vec![prim(
        CollisionGeometry::Cylinder {
            radius: 0.1,
            length: 0.2,
        },
        pose,
    )]);
    let p = b.closest_point(&v(0.0, 0.0, 2.0)).unwrap();
    assert!(close(&p.surface.point, &v(0.0, 0.0, 0.6), 1e-12), "{p:?}");
    assert!(close(&p.surface.normal, &Vector3::z(), 1e-12), "{p:?}");
    let p = b.closest_point(&v(0.0, 3.0, 0.45)).unwrap();
    assert!(close(&p.surface.point, &v(0.0, 0.1, 0.45), 1e-12), "{p:?}");
    assert!(close(&p.surface.normal, &Vector3::y(), 1e-12), "{p:?}");
    // a ray along the axis enters the bottom cap and leaves by the top one
    let hits = b.ray_crossings(&v(0.0, 0.0, -1.0), &Vector3::z(), 10.0, 8);
    assert_eq!(hits.len(), 2, "{hits:?}");
    assert!(
        (hits[0].t - 1.4).abs() < 1e-9 && (hits[1].t - 1.6).abs() < 1e-9,
        "{hits:?}"
    );
    assert!(close(&hits[0].surface.normal, &-Vector3::z(), 1e-12));
    assert!(close(&hits[1].surface.normal, &Vector3::z(), 1e-12));
    assert!(
        (b.area() - (2.0 * std::f64::consts::PI * 0.1 * 0.2 + 2.0 * std::f64::consts::PI * 0.01))
            .abs()
            < 1e-12
    );
}

#[test]
fn sphere_rays_and_the_nearest_of_two_shapes() {
    let b = body(vec![
        prim(
            CollisionGeometry::Sphere { radius: 0.5 },
            Transform::IDENTITY,
        ),
        box_shape(
            v(0.2, 0.2, 0.2),
            Transform::new(nalgebra::Matrix3::identity(), v(3.0, 0.0, 0.0)),
        ),
    ]);
    let h = b
        .cast_ray(&v(-2.0, 0.0, 0.0), &v(2.0, 0.0, 0.0), 100.0)
        .unwrap();
    assert!((h.t - 0.75).abs() < 1e-12 && h.surface.shape == 0, "{h:?}");
    assert!(close(&h.surface.normal, &-Vector3::x(), 1e-12));
    let hits = b.ray_crossings(&v(-2.0, 0.0, 0.0), &Vector3::x(), 100.0, 16);
    let ts: Vec<f64> = hits.iter().map(|h| h.t).collect();
    assert_eq!(ts.len(), 4, "{ts:?}");
    for (t, want) in ts.iter().zip([1.5, 2.5, 4.9, 5.1]) {
        assert!((t - want).abs() < 1e-9, "{ts:?}");
    }
    assert_eq!(b.closest_point(&v(2.5, 0.0, 0.0)).unwrap().surface.shape, 1);
    assert!(b.cast_ray(&v(-2.0, 0.0, 0.0), &Vector3::x(), 1.0).is_none());
    assert!(b
        .cast_ray(&v(-2.0, 0.0, 0.0), &Vector3::y(), 100.0)
        .is_none());
}

/// Surface samples lie on the surface, carry the surface's normal there, and are spread by
/// area: the share of samples on each shape and the mean position match the geometry.
#[test]
fn surface_samples_are_on_the_surface_and_area_uniform() {
    let pose = Transform::new(
        Transform::rotation_about(&v(1.0, 2.0, 3.0).normalize(), 0.7),
        v(0.1, -0.2, 0.3),
    );
    let b = body(vec![
        box_shape(v(0.4, 0.2, 0.1), pose),
        prim(
            CollisionGeometry::Cylinder {
                radius: 0.1,
                length: 0.3,
            },
            pose,
        ),
        prim(
            CollisionGeometry::Sphere { radius: 0.2 },
            Transform::IDENTITY,
        ),
    ]);
    let mut rng = StdRng::seed_from_u64(7);
    let n = 20_000;
    let mut on = [0usize; 3];
    let mut box_top = 0usize;
    for _ in 0..n {
        let s = b.sample_surface(&mut rng).unwrap();
        on[s.shape] += 1;
        let own = b.shapes()[s.shape].closest_point(&s.point);
        assert!(own.distance < 1e-12, "{s:?} {own:?}");
        assert!(close(&own.surface.normal, &s.normal, 1e-9), "{s:?} {own:?}");
        if s.shape == 0 {
            let local = pose.inverse().act_point(&s.point);
            box_top += usize::from((local.z - 0.05).abs() < 1e-12);
        }
    }
    for (i, s) in b.shapes().iter().enumerate() {
        let share = on[i] as f64 / n as f64;
        let want = s.area() / b.area();
        // binomial standard deviation sqrt(p(1-p)/n) < 0.0036: 5 sigma
        assert!((share - want).abs() < 0.018, "shape {i}: {share} vs {want}");
    }
    let top_share = box_top as f64 / on[0] as f64;
    let want = 0.4 * 0.2 / b.shapes()[0].area();
    assert!((top_share - want).abs() < 0.03, "{top_share} vs {want}");
}

/// ASCII STL of the unit cube centred at the origin, every triangle wound inside-out when
/// `reversed` (the reader orients a consistently wound mesh by its enclosed volume).
fn cube_stl(reversed: bool) -> String {
    let corners = |i: usize| {
        v(
            (i & 1) as f64 - 0.5,
            ((i >> 1) & 1) as f64 - 0.5,
            ((i >> 2) & 1) as f64 - 0.5,
        )
    };
    // faces as corner quads, counter-clockwise seen from outside
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut s = String::from("solid cube\n");
    for q in quads {
        for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
            let t = if reversed { [t[0], t[2], t[1]] } else { t };
            s.push_str("facet normal 0 0 0\nouter loop\n");
            for i in t {
                let p = corners(i);
                s.push_str(&format!("vertex {} {} {}\n", p.x, p.y, p.z));
            }
            s.push_str("endloop\nendfacet\n");
        }
    }
    s + "endsolid cube\n"
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("sensorless-geometry-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A cube as ASCII STL (wound inside-out), binary STL and OBJ, scaled to 0.4 × 0.2 × 0.1:
/// every query agrees with the box primitive of that size.
#[test]
fn cube_meshes_agree_with_the_box() {
    let dir = temp_dir("cube");
    std::fs::write(dir.join("cube.stl"), cube_stl(true)).unwrap();
    let ascii = read_mesh(&dir.join("cube.stl")).unwrap();
    let tris: Vec<stl_io::Triangle> = ascii
        .triangles
        .iter()
        .map(|t| stl_io::Triangle {
            normal: stl_io::Vector::new([0.0; 3]),
            vertices: t.map(|i| {
                let p = ascii.vertices[i as usize];
                stl_io::Vector::new([p.x as f32, p.y as f32, p.z as f32])
            }),
        })
        .collect();
    let mut bin = std::fs::File::create(dir.join("cube_bin.stl")).unwrap();
    stl_io::write_stl(&mut bin, tris.iter()).unwrap();
    drop(bin);
    let mut obj = String::new();
    for p in &ascii.vertices {
        obj.push_str(&format!("v {} {} {}\n", p.x, p.y, p.z));
    }
    for t in &ascii.triangles {
        obj.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    std::fs::write(dir.join("cube.obj"), obj).unwrap();

    let scale = v(0.4, 0.2, 0.1);
    let pose = Transform::new(
        Transform::rotation_about(&v(0.3, -1.0, 0.5).normalize(), 1.1),
        v(0.2, 0.1, -0.3),
    );
    let reference = body(vec![box_shape(scale, pose)]);
    let mut rng = StdRng::seed_from_u64(3);
    for file in ["cube.stl", "cube_bin.stl", "cube.obj"] {
        let data = read_mesh(&dir.join(file)).unwrap();
        for mode in [MeshMode::TriMesh, MeshMode::ConvexHull] {
            let mesh = body(vec![Shape::mesh(
                "l",
                pose,
                &data,
                &scale,
                mode,
                file.into(),
            )
            .unwrap()]);
            assert!(
                (mesh.area() - reference.area()).abs() < 1e-6,
                "{file} {mode:?}"
            );
            for _ in 0..300 {
                use rand::Rng;
                let p = pose.act_point(&v(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.2..0.2),
                ));
                let (a, b) = (
                    mesh.closest_point(&p).unwrap(),
                    reference.closest_point(&p).unwrap(),
                );
                assert!(
                    (a.distance - b.distance).abs() < 1e-6,
                    "{file} {mode:?} {p}: {a:?} {b:?}"
                );
                assert_eq!(a.inside, b.inside, "{file} {mode:?} {p}: {a:?} {b:?}");
                assert!(
                    close(&a.surface.normal, &b.surface.normal, 1e-6),
                    "{file} {mode:?} {p}: {a:?} {b:?}"
                );
                let d = v(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                let o = p - d * 2.0;
                match (
                    mesh.cast_ray(&o, &d, 10.0),
                    reference.cast_ray(&o, &d, 10.0),
                ) {
                    (Some(a), Some(b)) => {
                        assert!((a.t - b.t).abs() < 1e-6, "{file} {mode:?}: {a:?} {b:?}");
                        assert!(
                            close(&a.surface.normal, &b.surface.normal, 1e-6),
                            "{file} {mode:?}: {a:?} {b:?}"
                        );
                    }
                    (a, b) => assert!(a.is_none() && b.is_none(), "{file} {mode:?}: {a:?} {b:?}"),
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn mesh_paths_resolve_and_missing_meshes_name_link_and_path() {
    let dir = temp_dir("paths");
    std::fs::create_dir_all(dir.join("pkgs/my_robot/meshes")).unwrap();
    std::fs::write(dir.join("pkgs/my_robot/meshes/cube.stl"), cube_stl(false)).unwrap();
    let urdf = |filename: &str| {
        format!(
            r#"<robot name="r"><link name="base"/>
            <link name="arm"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
              <collision><origin xyz="0 0 1"/><geometry><mesh filename="{filename}" scale="2 2 2"/></geometry></collision></link>
            <joint name="j" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/></joint></robot>"#
        )
    };
    let load = |filename: &str, packages: PackagePaths| {
        let file = dir.join("r.urdf");
        std::fs::write(&file, urdf(filename)).unwrap();
        let m = Model::from_urdf_file(file.to_str().unwrap(), &BuildOptions::default()).unwrap();
        RobotGeometry::build(
            &m,
            &GeometryOptions {
                packages,
                mesh_mode: MeshMode::TriMesh,
            },
        )
    };
    let top = |g: RobotGeometry| {
        g.body(0)
            .closest_point(&v(0.0, 0.0, 5.0))
            .unwrap()
            .surface
            .point
    };
    let g = load("pkgs/my_robot/meshes/cube.stl", PackagePaths::default()).unwrap();
    assert!(close(&top(g), &v(0.0, 0.0, 2.0), 1e-9));
    let named = PackagePaths::new(vec![("my_robot".into(), dir.join("pkgs/my_robot"))]);
    let g = load("package://my_robot/meshes/cube.stl", named).unwrap();
    assert!(close(&top(g), &v(0.0, 0.0, 2.0), 1e-9));
    let search = PackagePaths::default()
        .with_search_path(&format!("/nonexistent:{}", dir.join("pkgs").display()));
    load("package://my_robot/meshes/cube.stl", search).unwrap();
    let abs = format!(
        "file://{}",
        dir.join("pkgs/my_robot/meshes/cube.stl").display()
    );
    load(&abs, PackagePaths::default()).unwrap();

    let e = load("package://other/meshes/cube.stl", PackagePaths::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("link 'arm'")
            && e.contains("package 'other'")
            && e.contains("--package-path other=DIR"),
        "{e}"
    );
    let e = load("meshes/nothing.stl", PackagePaths::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("link 'arm'")
            && e.contains("meshes/nothing.stl")
            && e.contains("no such file")
            && e.contains("line 3"),
        "{e}"
    );
    std::fs::write(
        dir.join("bad.stl"),
        "solid x\nfacet normal 0 0 0\nouter loop\nvertex 1 2\n",
    )
    .unwrap();
    let e = load("bad.stl", PackagePaths::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("link 'arm'") && e.contains("bad.stl") && e.contains("STL"),
        "{e}"
    );
    let e = load("thing.dae", PackagePaths::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("thing.dae"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

fn repo(path: &str) -> String {
    format!("{}/{path}", env!("CARGO_MANIFEST_DIR"))
}

/// The tool welded to the flange brings its sphere into the flange's body at the weld's pose;
/// the base's cylinder stays with the world.
#[test]
fn merged_links_carry_their_shapes_into_the_moving_body() {
    let m = Model::from_urdf_file(&repo("robots/primitive_arm.urdf"), &BuildOptions::default())
        .unwrap();
    let g = RobotGeometry::build(&m, &GeometryOptions::default()).unwrap();
    assert_eq!(g.bodies().len(), 6);
    assert_eq!(g.base().shapes().len(), 1);
    let flange = m.bodies().iter().position(|b| b.name == "flange").unwrap();
    let shapes = g.body(flange).shapes();
    assert_eq!(shapes.len(), 2);
    let tool = shapes.iter().find(|s| s.link() == "tool").unwrap();
    // weld at x = 0.04, a quarter turn about z, then the sphere 0.05 along the tool's x
    assert!(
        close(&tool.pose().trans, &v(0.04, 0.05, 0.0), 1e-12),
        "{tool:?}"
    );
    let p = g.body(flange).closest_point(&v(0.04, 1.0, 0.0)).unwrap();
    assert!(close(&p.surface.point, &v(0.04, 0.07, 0.0), 1e-12), "{p:?}");
    let upper = m
        .bodies()
        .iter()
        .position(|b| b.name == "upper_arm")
        .unwrap();
    assert_eq!(g.body(upper).shapes().len(), 2);
}

/// The Panda under robots/ is the reference Panda with its collision meshes: the same model,
/// and a shape on every link that has one.
#[test]
fn the_panda_loads_with_its_meshes_and_the_reference_dynamics() {
    let opts = BuildOptions::default();
    let m = Model::from_urdf_file(&repo("robots/panda/panda.urdf"), &opts).unwrap();
    let r =
        Model::from_urdf_file(&repo("tests/fixtures/reference/urdf/panda.urdf"), &opts).unwrap();
    assert_eq!(m.params(), r.params());
    assert_eq!(m.coord_names(), r.coord_names());
    for (a, b) in m.bodies().iter().zip(r.bodies()) {
        assert_eq!(
            (a.parent, a.parent_from_joint, a.axis),
            (b.parent, b.parent_from_joint, b.axis)
        );
    }
    let g = RobotGeometry::build(&m, &GeometryOptions::default()).unwrap();
    assert_eq!(g.base().shapes().len(), 1);
    let count = |name: &str| {
        g.body(m.bodies().iter().position(|b| b.name == name).unwrap())
            .shapes()
            .len()
    };
    for l in 1..=6 {
        assert_eq!(count(&format!("panda_link{l}")), 1);
    }
    assert_eq!(count("panda_link7"), 2, "link7 and the hand welded to it");
    assert_eq!(count("panda_leftfinger"), 4);
    for b in g.bodies() {
        assert!(b.area() > 0.0);
    }
    // the reference file's package:// URIs fail with the package named
    let e = RobotGeometry::build(&r, &GeometryOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("package 'example-robot-data'") && e.contains("panda_link0"),
        "{e}"
    );
}

/// Convex hull or triangle mesh for the Panda's collision STLs: query time and how far the hull's
/// answer lies from the real surface. Prints the figures (in the module docs).
#[test]
#[ignore = "a measurement: cargo test --release --lib geometry::tests::hull_or_trimesh -- --ignored --nocapture"]
fn hull_or_trimesh() {
    use rand::Rng;
    let m =
        Model::from_urdf_file(&repo("robots/panda/panda.urdf"), &BuildOptions::default()).unwrap();
    let build = |mesh_mode| {
        RobotGeometry::build(
            &m,
            &GeometryOptions {
                packages: PackagePaths::default(),
                mesh_mode,
            },
        )
        .unwrap()
    };
    let t0 = std::time::Instant::now();
    let tri = build(MeshMode::TriMesh);
    let t_tri_build = t0.elapsed();
    let t0 = std::time::Instant::now();
    let hull = build(MeshMode::ConvexHull);
    let t_hull_build = t0.elapsed();
    let mut rng = StdRng::seed_from_u64(11);
    let (mut n, mut t_tri, mut t_hull, mut t_ray_tri, mut t_ray_hull) =
        (0usize, 0.0, 0.0, 0.0, 0.0);
    let (mut err_sum, mut err_max, mut err_on_sum, mut err_on_max) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (b, (gt, gh)) in tri.bodies().iter().zip(hull.bodies()).enumerate() {
        let Some(mesh) = gt
            .shapes()
            .iter()
            .position(|s| matches!(s.kind(), ShapeKind::Mesh { .. }))
        else {
            continue;
        };
        let (st, sh) = (&gt.shapes()[mesh], &gh.shapes()[mesh]);
        // query points: surface samples pushed 0–5 cm out along their normal
        let pts: Vec<Vector3<f64>> = (0..2000)
            .map(|_| {
                let s = st.sample_surface(&mut rng);
                s.point + s.normal * rng.random_range(0.0..0.05)
            })
            .collect();
        let t0 = std::time::Instant::now();
        let a: Vec<Projection> = pts.iter().map(|p| st.closest_point(p)).collect();
        t_tri += t0.elapsed().as_secs_f64();
        let t0 = std::time::Instant::now();
        let h: Vec<Projection> = pts.iter().map(|p| sh.closest_point(p)).collect();
        t_hull += t0.elapsed().as_secs_f64();
        for (pa, ph) in a.iter().zip(&h) {
            // distance of the hull's surface point from the real surface
            let e = st.closest_point(&ph.surface.point).distance;
            err_sum += e;
            err_max = err_max.max(e);
            let d = (pa.distance - ph.distance).abs();
            err_on_sum += d;
            err_on_max = err_on_max.max(d);
        }
        let t0 = std::time::Instant::now();
        for p in &pts {
            std::hint::black_box(st.cast_ray(&(p + Vector3::z()), &-Vector3::z(), 2.0));
        }
        t_ray_tri += t0.elapsed().as_secs_f64();
        let t0 = std::time::Instant::now();
        for p in &pts {
            std::hint::black_box(sh.cast_ray(&(p + Vector3::z()), &-Vector3::z(), 2.0));
        }
        t_ray_hull += t0.elapsed().as_secs_f64();
        n += pts.len();
        let ShapeKind::Mesh { triangles, .. } = st.kind() else {
            unreachable!()
        };
        let ShapeKind::Mesh { triangles: ht, .. } = sh.kind() else {
            unreachable!()
        };
        println!("body {b} {}: {triangles} triangles, hull {ht}", st.link());
    }
    let us = |t: f64| 1e6 * t / n as f64;
    println!("build: trimesh {t_tri_build:?}, hull {t_hull_build:?}");
    println!(
        "closest point: trimesh {:.2} us, hull {:.2} us per query ({n} queries)",
        us(t_tri),
        us(t_hull)
    );
    println!(
        "ray cast: trimesh {:.2} us, hull {:.2} us",
        us(t_ray_tri),
        us(t_ray_hull)
    );
    println!(
        "hull surface point off the mesh surface: mean {:.2} mm, max {:.2} mm; distance error mean {:.2} mm, max {:.2} mm",
        1e3 * err_sum / n as f64, 1e3 * err_max, 1e3 * err_on_sum / n as f64, 1e3 * err_on_max
    );
}
