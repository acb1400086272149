//! Mesh geometry of URDF links: `package://`, `file://` and relative paths resolved through
//! search folders; OBJ and STL read and scaled; convex pieces as for mesh objects (OBJ groups,
//! the hull of a convex mesh, else V-HACD with its on-disk cache).

use crate::math::Iso3;
use crate::object::mesh_io::read_mesh;
use crate::object::mesh_object::{convex_pieces, place};
use crate::object::urdf_object::MeshRef;
use crate::object::vhacd::VhacdSettings;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Finds and reads the meshes a URDF names.
#[derive(Clone, Debug, Default)]
pub struct MeshResolver {
    /// The URDF's folder (relative paths, and the last place `package://` looks).
    pub urdf_dir: PathBuf,
    /// Folders searched for `package://` paths, in order.
    pub package_paths: Vec<PathBuf>,
    /// Decomposition of non-convex link meshes.
    pub vhacd: VhacdSettings,
}

impl MeshResolver {
    /// The file a URDF `filename` names, or why none was found.
    pub fn resolve(&self, filename: &str) -> std::result::Result<PathBuf, String> {
        if let Some(rest) = filename.strip_prefix("package://") {
            let (package, inner) = rest
                .split_once('/')
                .ok_or_else(|| format!("mesh `{filename}`: expected package://PACKAGE/PATH"))?;
            let mut tried = vec![];
            for dir in self.package_paths.iter().chain([&self.urdf_dir]) {
                let mut candidates = vec![dir.join(package).join(inner)];
                if dir.file_name().is_some_and(|n| n == package) {
                    candidates.push(dir.join(inner));
                }
                if dir == &self.urdf_dir {
                    // pybullet's URDFs write package://meshes/… for the folder beside the file.
                    candidates.push(dir.join(rest));
                }
                for c in candidates {
                    if c.is_file() {
                        return Ok(c);
                    }
                    tried.push(c.display().to_string());
                }
            }
            tried.dedup();
            return Err(format!(
                "mesh `{filename}` not found (tried {}); add its package's parent folder to \
                 the robot file's `model.package_paths`",
                tried.join(", ")
            ));
        }
        let path = match filename.strip_prefix("file://") {
            Some(p) => PathBuf::from(p),
            None => PathBuf::from(filename),
        };
        let path = if path.is_relative() {
            self.urdf_dir.join(path)
        } else {
            path
        };
        if path.is_file() {
            Ok(path)
        } else {
            Err(format!(
                "mesh `{filename}`: no such file {}",
                path.display()
            ))
        }
    }

    /// Checks that a mesh `filename` has a format this reader takes and exists.
    pub fn check(&self, filename: &str) -> std::result::Result<PathBuf, String> {
        let ext = Path::new(filename)
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "obj" | "stl" => self.resolve(filename),
            "dae" => Err(format!(
                "mesh `{filename}`: COLLADA (.dae) is not read; convert it to .obj or .stl (e.g. `assimp export in.dae out.obj`) and point the URDF at the result"
            )),
            _ => Err(format!(
                "mesh `{filename}`: unknown mesh format `.{ext}` (use .obj or .stl)"
            )),
        }
    }

    /// The convex pieces of a mesh `filename` scaled by `scale`, in the mesh's frame.
    pub fn pieces(
        &self,
        filename: &str,
        scale: [f32; 3],
    ) -> std::result::Result<Vec<Arc<[[f32; 3]]>>, String> {
        let path = self.check(filename)?;
        if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(format!(
                "mesh `{filename}`: scale {scale:?} must be positive"
            ));
        }
        let (file, _) = read_mesh(&path).map_err(|e| e.to_string())?;
        let r = MeshRef {
            path: path.clone(),
            scale,
            origin: Iso3::identity(),
        };
        let placed = place(&file.mesh, &r);
        let (hulls, _) =
            convex_pieces(&file, &placed, &path, &self.vhacd).map_err(|e| e.to_string())?;
        Ok(hulls.into_iter().map(Arc::from).collect())
    }
}

/// The folder of a URDF file (`""` for a bare name).
pub fn folder_of(path: &Path) -> PathBuf {
    path.parent().map(Path::to_path_buf).unwrap_or_default()
}
