//! The object library (`scenes/objects.toml`): objects as `[[object]]` tables with their shape,
//! category, split and physical properties.

use super::folder::FolderSpec;
use super::mesh_object::{load_mesh_object, resolve, PiecesFrom};
use super::shape::ObjectShape;
use super::spec::{rotation_from_rpy_deg, ShapeSpec};
use super::vhacd::VhacdSettings;
use crate::error::{Error, Result};
use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Smallest clampable width allowed for a library object (m).
pub const MIN_CLAMP_WIDTH: f32 = 0.01;
/// Largest clampable width allowed for a library object (m); the gripper opens 7 cm.
pub const MAX_CLAMP_WIDTH: f32 = 0.06;

/// Object category of the paper's object set (`other` for objects outside it, e.g. meshes).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Category {
    /// Fruit (round, irregular).
    Fruit,
    /// Boxes (flat faces).
    Box,
    /// Columns (cylinders and the like).
    Column,
    /// Anything else (the default of mesh folders).
    #[default]
    Other,
}

/// Which use an object is reserved for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Objects seen during data collection.
    Data,
    /// Unknown objects for grasp trials.
    Test,
}

impl std::fmt::Display for Category {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Category::Fruit => "fruit",
            Category::Box => "box",
            Category::Column => "column",
            Category::Other => "other",
        })
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Split::Data => "data",
            Split::Test => "test",
        })
    }
}

pub(super) fn default_friction() -> f32 {
    0.5
}

/// One `[[object]]` entry of the library file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Unique name (used by scene files).
    pub name: String,
    /// Category: fruit, box, column or other (default other).
    #[serde(default)]
    pub category: Category,
    /// Split: data or test.
    pub split: Split,
    /// Density in kg/m³ (give this or `mass`; for a URDF shape it applies when neither the
    /// entry nor the URDF gives a mass).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<f32>,
    /// Mass in kg (give this or `density`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass: Option<f32>,
    /// Coulomb friction coefficient (default: the URDF's `lateral_friction`, else 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<f32>,
    /// Orientation of the object frame when the object rests upright on the table: roll, pitch,
    /// yaw in degrees (default 0, i.e. the object frame's z is up).
    #[serde(default)]
    pub rest_rpy_deg: [f32; 3],
    /// The shape, in the object frame.
    pub shape: ShapeSpec,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LibraryFile {
    #[serde(rename = "object", default)]
    pub(super) objects: Vec<ObjectSpec>,
    #[serde(rename = "folder", default)]
    pub(super) folders: Vec<FolderSpec>,
    #[serde(default)]
    pub(super) vhacd: VhacdSettings,
}

impl LibraryFile {
    /// Reads a library file, or a folder of URDF objects (all defaults), without building
    /// geometry; `[[folder]]` tables become their entries. Returns the path objects resolve
    /// against (for a folder: a file inside it).
    pub(super) fn read(path: &Path) -> Result<(Self, PathBuf)> {
        let (mut file, base) = if path.is_dir() {
            let folder = FolderSpec {
                path: PathBuf::from("."),
                scale: 1.0,
                ..Default::default()
            };
            let file = LibraryFile {
                folders: vec![folder],
                ..Default::default()
            };
            (file, path.join("library"))
        } else {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            let file = toml::from_str(&text).map_err(|e| Error::parse(path, e.to_string()))?;
            (file, path.to_path_buf())
        };
        for f in std::mem::take(&mut file.folders) {
            file.objects.extend(f.entries(&base)?);
        }
        if let Some(d) = &file.vhacd.cache_dir {
            file.vhacd.cache_dir = Some(resolve(&base, d));
        }
        file.vhacd.validate().map_err(|m| Error::parse(path, m))?;
        Ok((file, base))
    }
}

/// A library object with its built geometry.
#[derive(Debug)]
pub struct LibraryObject {
    /// The entry as written in the library.
    pub spec: ObjectSpec,
    /// Collision shape, surface mesh and derived measures.
    pub shape: ObjectShape,
    /// Rotation of the object frame in its stable upright resting orientation.
    pub rest: UnitQuaternion<f32>,
    /// Mass in kg (given, or density × enclosed volume).
    pub mass: f32,
    /// Coulomb friction coefficient in force.
    pub friction: f32,
    /// Scale applied to the library geometry (1 unless a scene scaled it).
    pub scale: f32,
    /// For mesh objects: where the convex collision pieces came from.
    pub pieces_from: Option<PiecesFrom>,
}

impl LibraryObject {
    /// The object's name.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The object's category.
    pub fn category(&self) -> Category {
        self.spec.category
    }

    /// The object's split.
    pub fn split(&self) -> Split {
        self.spec.split
    }

    /// Friction coefficient of the object's collider.
    pub fn friction(&self) -> f32 {
        self.friction
    }

    /// A copy scaled uniformly by `s` (density kept, so the mass scales by s³).
    pub fn scaled(&self, s: f32) -> std::result::Result<LibraryObject, String> {
        Ok(LibraryObject {
            spec: self.spec.clone(),
            shape: self.shape.scaled(s)?,
            rest: self.rest,
            mass: self.mass * s * s * s,
            friction: self.friction,
            scale: self.scale * s,
            pieces_from: self.pieces_from,
        })
    }

    /// Density to give the rapier collider so that the body gets [`LibraryObject::mass`]
    /// (parry counts overlapping compound pieces twice; this corrects for it).
    pub fn collider_density(&self) -> f32 {
        self.mass / self.shape.collider_volume()
    }
}

/// The object library: every object a scene may use.
#[derive(Clone, Debug)]
pub struct ObjectLibrary {
    path: PathBuf,
    objects: Vec<Arc<LibraryObject>>,
}

impl ObjectLibrary {
    /// Loads and validates a library file; errors name the file and the object or key.
    /// A folder `path` is a library of its URDF object files (see [`FolderSpec`]).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let (file, base) = LibraryFile::read(path)?;
        Self::build(file, path, &base)
    }

    /// Parses and validates library text; `path` is used in error messages and as [`Self::path`].
    pub fn from_toml_str(text: &str, path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mut file: LibraryFile =
            toml::from_str(text).map_err(|e| Error::parse(path, e.to_string()))?;
        for f in std::mem::take(&mut file.folders) {
            file.objects.extend(f.entries(path)?);
        }
        if let Some(d) = &file.vhacd.cache_dir {
            file.vhacd.cache_dir = Some(resolve(path, d));
        }
        file.vhacd.validate().map_err(|m| Error::parse(path, m))?;
        Self::build(file, path, path)
    }

    fn build(file: LibraryFile, path: &Path, base: &Path) -> Result<Self> {
        let mut objects: Vec<Arc<LibraryObject>> = Vec::with_capacity(file.objects.len());
        for (i, spec) in file.objects.into_iter().enumerate() {
            let who = if spec.name.is_empty() {
                format!("object[{i}]")
            } else {
                format!("object '{}'", spec.name)
            };
            let bad = |msg: String| Error::parse(path, format!("{who}: {msg}"));
            if spec.name.trim().is_empty() {
                return Err(bad("name must not be empty".into()));
            }
            if objects.iter().any(|o| o.spec.name == spec.name) {
                return Err(bad("the name is used twice".into()));
            }
            if let Some(f) = spec.friction.filter(|f| !(f.is_finite() && *f >= 0.0)) {
                return Err(bad(format!("friction must be ≥ 0, got {f}")));
            }
            if spec.rest_rpy_deg.iter().any(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "rest_rpy_deg has a NaN or infinite entry: {:?}",
                    spec.rest_rpy_deg
                )));
            }
            let (shape, file_mass, file_friction, pieces_from) = match &spec.shape {
                ShapeSpec::Mesh { .. } | ShapeSpec::Urdf { .. } => {
                    let m = load_mesh_object(&spec.shape, base, &file.vhacd)
                        .map_err(|e| Error::parse(path, format!("{who}: {e}")))?;
                    (m.shape, m.mass, m.friction, Some(m.pieces_from))
                }
                _ => (
                    ObjectShape::new(&spec.shape).map_err(bad)?,
                    None,
                    None,
                    None,
                ),
            };
            let friction = spec
                .friction
                .or(file_friction)
                .unwrap_or(default_friction());
            let mass = match (spec.density, spec.mass.or(file_mass)) {
                (Some(_), Some(m)) if spec.mass.is_none() && m.is_finite() && m > 0.0 => m,
                (Some(d), None) if d.is_finite() && d > 0.0 => d * shape.volume(),
                (None, Some(m)) if m.is_finite() && m > 0.0 => m,
                (Some(_), Some(_)) => {
                    return Err(bad("give either density or mass, not both".into()))
                }
                (None, None) => return Err(bad("missing density (kg/m³) or mass (kg)".into())),
                (Some(d), None) => return Err(bad(format!("density must be positive, got {d}"))),
                (None, Some(m)) => return Err(bad(format!("mass must be positive, got {m}"))),
            };
            let rest = rotation_from_rpy_deg(spec.rest_rpy_deg);
            objects.push(Arc::new(LibraryObject {
                spec,
                shape,
                rest,
                mass,
                friction,
                scale: 1.0,
                pieces_from,
            }));
        }
        if objects.is_empty() {
            return Err(Error::parse(path, "the library has no [[object]] entries"));
        }
        Ok(ObjectLibrary {
            path: path.to_path_buf(),
            objects,
        })
    }

    /// The file the library was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// All objects in file order.
    pub fn objects(&self) -> &[Arc<LibraryObject>] {
        &self.objects
    }

    /// The object called `name`.
    pub fn get(&self, name: &str) -> Option<&Arc<LibraryObject>> {
        self.objects.iter().find(|o| o.spec.name == name)
    }

    /// The objects of one split, in file order.
    pub fn with_split(&self, split: Split) -> Vec<&Arc<LibraryObject>> {
        self.objects
            .iter()
            .filter(|o| o.spec.split == split)
            .collect()
    }

    /// Number of objects.
    pub fn len(&self) -> usize {
        self.objects.len()
    }

    /// Whether the library is empty (never true for a loaded library).
    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }
}
