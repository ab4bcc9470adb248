//! Mesh files: where a `<mesh filename>` points (relative paths, `file://`, `package://`) and
//! reading its triangles (STL binary or ASCII through `stl_io`, Wavefront OBJ through `tobj`).

use nalgebra::Vector3;
use std::path::{Path, PathBuf};

/// Where `package://NAME/...` URIs point: `--package-path NAME=DIR` pairs first, then the
/// directories of `ROS_PACKAGE_PATH` (a directory named NAME in that list, or a NAME
/// sub-directory of one of them, as ROS 1's `rospack` finds packages).
#[derive(Clone, Debug, Default)]
pub struct PackagePaths {
    named: Vec<(String, PathBuf)>,
    search: Vec<PathBuf>,
}

impl PackagePaths {
    /// Only these `NAME → DIR` pairs (no environment).
    pub fn new(named: Vec<(String, PathBuf)>) -> Self {
        Self {
            named,
            search: Vec::new(),
        }
    }

    /// Adds the directories of a `ROS_PACKAGE_PATH`-style list (`:`-separated; empty entries
    /// skipped), searched after the named pairs.
    pub fn with_search_path(mut self, list: &str) -> Self {
        self.search
            .extend(std::env::split_paths(list).filter(|p| !p.as_os_str().is_empty()));
        self
    }

    /// The named pairs, then `ROS_PACKAGE_PATH` from the environment when it is set.
    pub fn from_env(named: Vec<(String, PathBuf)>) -> Self {
        let p = Self::new(named);
        match std::env::var("ROS_PACKAGE_PATH") {
            Ok(list) => p.with_search_path(&list),
            Err(_) => p,
        }
    }

    /// Directory of package `name`, if known.
    fn package_dir(&self, name: &str) -> Option<PathBuf> {
        if let Some((_, dir)) = self.named.iter().find(|(n, _)| n == name) {
            return Some(dir.clone());
        }
        for dir in &self.search {
            if dir.file_name().is_some_and(|f| f == name) && dir.is_dir() {
                return Some(dir.clone());
            }
            let sub = dir.join(name);
            if sub.is_dir() {
                return Some(sub);
            }
        }
        None
    }

    /// The path a `<mesh filename>` names. Relative paths are taken from `urdf_dir`, the folder
    /// of the URDF file.
    ///
    /// # Errors
    /// A sentence saying which package is unknown and how to name it.
    pub fn resolve(&self, filename: &str, urdf_dir: &Path) -> Result<PathBuf, String> {
        if let Some(rest) = filename.strip_prefix("package://") {
            let (name, inner) = rest.split_once('/').unwrap_or((rest, ""));
            return match self.package_dir(name) {
                Some(dir) => Ok(dir.join(inner)),
                None => Err(format!(
                    "package '{name}' is unknown: give `--package-path {name}=DIR` or list its parent folder in ROS_PACKAGE_PATH"
                )),
            };
        }
        let path = filename.strip_prefix("file://").unwrap_or(filename);
        let path = Path::new(path);
        Ok(if path.is_absolute() {
            path.to_path_buf()
        } else {
            urdf_dir.join(path)
        })
    }
}

/// Triangles of a mesh file: vertices and vertex-index triples, in the file's units and axes.
#[derive(Clone, Debug, Default)]
pub struct MeshData {
    /// Vertex positions.
    pub vertices: Vec<Vector3<f64>>,
    /// Triangles as indices into `vertices`, in the file's winding.
    pub triangles: Vec<[u32; 3]>,
}

/// Reads an STL (binary or ASCII) or OBJ file, chosen by its extension.
///
/// # Errors
/// A sentence saying what failed (unreadable, unsupported extension, no triangles, bad index).
pub fn read_mesh(path: &Path) -> Result<MeshData, String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let mesh = match ext.as_str() {
        "stl" => read_stl(path)?,
        "obj" => read_obj(path)?,
        other => {
            return Err(format!(
                "unsupported mesh format '.{other}' (STL and OBJ are read)"
            ))
        }
    };
    if mesh.triangles.is_empty() {
        return Err("the mesh has no triangles".into());
    }
    let n = mesh.vertices.len() as u64;
    if let Some(t) = mesh
        .triangles
        .iter()
        .find(|t| t.iter().any(|&i| i as u64 >= n))
    {
        return Err(format!(
            "a triangle {t:?} refers to a vertex beyond the {n} vertices"
        ));
    }
    if let Some(v) = mesh
        .vertices
        .iter()
        .find(|v| !v.iter().all(|x| x.is_finite()))
    {
        return Err(format!("vertex [{}, {}, {}] is not finite", v.x, v.y, v.z));
    }
    Ok(mesh)
}

fn read_stl(path: &Path) -> Result<MeshData, String> {
    let mut file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mesh = stl_io::read_stl(&mut file).map_err(|e| format!("not a valid STL file: {e}"))?;
    let as_u32 = |i: usize| u32::try_from(i).unwrap_or(u32::MAX);
    Ok(MeshData {
        vertices: mesh
            .vertices
            .iter()
            .map(|v| Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64))
            .collect(),
        triangles: mesh.faces.iter().map(|f| f.vertices.map(as_u32)).collect(),
    })
}

fn read_obj(path: &Path) -> Result<MeshData, String> {
    let opts = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ..Default::default()
    };
    // Materials (.mtl) do not matter for collision: their errors are not ours.
    let (models, _materials) =
        tobj::load_obj(path, &opts).map_err(|e| format!("not a valid OBJ file: {e}"))?;
    let mut out = MeshData::default();
    for m in &models {
        let base = out.vertices.len() as u32;
        out.vertices.extend(
            m.mesh
                .positions
                .chunks_exact(3)
                .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)),
        );
        out.triangles.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
    }
    Ok(out)
}
