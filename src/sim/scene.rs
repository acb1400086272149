//! Scene files, the object library and arrangement from a seed.
//!
//! The object library (`scenes/objects.toml`) lists objects as `[[object]]` tables; a scene
//! file names a library, the table, which objects to use and how to arrange them. World frame
//! = robot base, z up; the table top is at `table.top_z`. [`arrange`] turns a scene and a seed
//! into initial object poses; settling is the physics world's job.

use crate::error::{Error, Result};
use crate::math::{Iso3, Pt3, Vec3};
use crate::rng::Rng;
use crate::sim::shapes::{rotation_from_rpy_deg, ObjectShape, ShapeSpec};
use nalgebra::{Translation3, UnitQuaternion, Vector2};
use serde::{Deserialize, Serialize};
use std::f32::consts::TAU;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Smallest clampable width allowed for a library object (m).
pub const MIN_CLAMP_WIDTH: f32 = 0.01;
/// Largest clampable width allowed for a library object (m); the gripper opens 7 cm.
pub const MAX_CLAMP_WIDTH: f32 = 0.06;
/// How far below the table top (m) an object's origin may sink and still count as on the table.
pub const ON_TABLE_DROP: f32 = 0.02;
/// How many times a packed arrangement starts over before giving up.
const PACK_RESTARTS: u32 = 20;

/// Object category of the paper's object set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Category {
    /// Fruit (round, irregular).
    Fruit,
    /// Boxes (flat faces).
    Box,
    /// Columns (cylinders and the like).
    Column,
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

fn default_friction() -> f32 {
    0.5
}

/// One `[[object]]` entry of the library file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Unique name (used by scene files).
    pub name: String,
    /// Category: fruit, box or column.
    pub category: Category,
    /// Split: data or test.
    pub split: Split,
    /// Density in kg/m³ (give this or `mass`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<f32>,
    /// Mass in kg (give this or `density`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass: Option<f32>,
    /// Coulomb friction coefficient (default 0.5).
    #[serde(default = "default_friction")]
    pub friction: f32,
    /// Orientation of the object frame when the object rests upright on the table: roll, pitch,
    /// yaw in degrees (default 0, i.e. the object frame's z is up).
    #[serde(default)]
    pub rest_rpy_deg: [f32; 3],
    /// The shape, in the object frame.
    pub shape: ShapeSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LibraryFile {
    #[serde(rename = "object")]
    objects: Vec<ObjectSpec>,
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
        self.spec.friction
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
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates library text; `path` is used in error messages and as [`Self::path`].
    pub fn from_toml_str(text: &str, path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file: LibraryFile =
            toml::from_str(text).map_err(|e| Error::parse(path, e.to_string()))?;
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
            if !(spec.friction.is_finite() && spec.friction >= 0.0) {
                return Err(bad(format!("friction must be ≥ 0, got {}", spec.friction)));
            }
            if spec.rest_rpy_deg.iter().any(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "rest_rpy_deg has a NaN or infinite entry: {:?}",
                    spec.rest_rpy_deg
                )));
            }
            let shape = ObjectShape::new(&spec.shape).map_err(bad)?;
            let mass = match (spec.density, spec.mass) {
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

fn default_thickness() -> f32 {
    0.05
}

/// The table: a slab whose top face is at `top_z`, centred at `center` with extent `size`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableSpec {
    /// Height of the table top in the world frame (m).
    #[serde(default)]
    pub top_z: f32,
    /// Centre of the top face in x, y (m).
    pub center: [f32; 2],
    /// Full extent in x, y (m).
    pub size: [f32; 2],
    /// Slab thickness below the top (m, default 0.05).
    #[serde(default = "default_thickness")]
    pub thickness: f32,
    /// Friction coefficient of the top (default 0.5).
    #[serde(default = "default_friction")]
    pub friction: f32,
}

impl TableSpec {
    /// Pose of the slab's centre (the table is an axis-aligned box).
    pub fn pose(&self) -> Iso3 {
        Iso3::translation(
            self.center[0],
            self.center[1],
            self.top_z - self.thickness * 0.5,
        )
    }

    /// Half extents of the slab.
    pub fn half_extents(&self) -> Vec3 {
        Vec3::new(self.size[0] * 0.5, self.size[1] * 0.5, self.thickness * 0.5)
    }

    /// Whether a point's x, y lie within the table's extent.
    pub fn contains_xy(&self, p: &Pt3) -> bool {
        (p.x - self.center[0]).abs() <= self.size[0] * 0.5
            && (p.y - self.center[1]).abs() <= self.size[1] * 0.5
    }

    /// Whether an object at `pose` is still on the table: its origin within the extent and not
    /// more than [`ON_TABLE_DROP`] below the top (objects that fell off fail this).
    pub fn on_table(&self, pose: &Iso3) -> bool {
        let p = Pt3::from(pose.translation.vector);
        self.contains_xy(&p) && p.z >= self.top_z - ON_TABLE_DROP
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let all = [
            self.top_z,
            self.center[0],
            self.center[1],
            self.size[0],
            self.size[1],
            self.thickness,
            self.friction,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err("table: a value is NaN or infinite".into());
        }
        if self.size[0] <= 0.0 || self.size[1] <= 0.0 {
            return Err(format!("table.size must be positive, got {:?}", self.size));
        }
        if self.thickness <= 0.0 {
            return Err(format!(
                "table.thickness must be positive, got {}",
                self.thickness
            ));
        }
        if self.friction < 0.0 {
            return Err(format!("table.friction must be ≥ 0, got {}", self.friction));
        }
        Ok(())
    }
}

/// Which objects a scene uses: an explicit list of names, or `draw` objects at random.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSelection {
    /// Library names (a name may repeat for several instances).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub names: Vec<String>,
    /// Number of distinct objects to draw at random from the library.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draw: Option<usize>,
    /// Restrict the draw to one split.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<Split>,
    /// Restrict the draw to one category.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub category: Option<Category>,
}

/// Orientation of a single object: uniformly random, or upright with a random yaw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    /// Uniformly random rotation; the world lets it settle.
    #[default]
    Random,
    /// The object's resting orientation with a random yaw.
    Upright,
}

fn default_clearance() -> f32 {
    0.002
}
fn default_drop_height() -> f32 {
    0.05
}
fn default_gap() -> f32 {
    0.01
}
fn default_max_tries() -> u32 {
    2000
}

/// How objects are placed; every mode works in a rectangular region of the table top given by
/// `center` and `size` (x, y, m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum Arrangement {
    /// One object in a random pose resting on the table within the region.
    Single {
        /// Region centre (x, y).
        center: [f32; 2],
        /// Region extent (x, y).
        size: [f32; 2],
        /// Random rotation or upright with random yaw.
        #[serde(default)]
        orientation: Orientation,
        /// Height of the object's lowest point above the table top (m).
        #[serde(default = "default_clearance")]
        clearance: f32,
    },
    /// Objects in random orientations above the region, stacked without overlap, to be
    /// dropped (VGN's pile scenes); the region is where their bounding-box centres fall.
    Pile {
        /// Region centre (x, y).
        center: [f32; 2],
        /// Region extent (x, y).
        size: [f32; 2],
        /// Height of the lowest object's bottom above the table top (m).
        #[serde(default = "default_drop_height")]
        drop_height: f32,
        /// Vertical gap between stacked bounding boxes (m).
        #[serde(default = "default_gap")]
        gap: f32,
    },
    /// Objects upright with random yaw, footprints (bounding circles) not overlapping.
    Packed {
        /// Region centre (x, y).
        center: [f32; 2],
        /// Region extent (x, y); footprints lie entirely inside.
        size: [f32; 2],
        /// Smallest gap between footprint circles (m).
        #[serde(default = "default_gap")]
        gap: f32,
        /// Position samples per object before a restart.
        #[serde(default = "default_max_tries")]
        max_tries: u32,
        /// Height of each object's lowest point above the table top (m).
        #[serde(default = "default_clearance")]
        clearance: f32,
    },
}

impl Arrangement {
    /// The mode's name as written in the file.
    pub fn mode(&self) -> &'static str {
        match self {
            Arrangement::Single { .. } => "single",
            Arrangement::Pile { .. } => "pile",
            Arrangement::Packed { .. } => "packed",
        }
    }

    /// The region's centre and size.
    pub fn region(&self) -> ([f32; 2], [f32; 2]) {
        match self {
            Arrangement::Single { center, size, .. }
            | Arrangement::Pile { center, size, .. }
            | Arrangement::Packed { center, size, .. } => (*center, *size),
        }
    }

    fn validate(&self, table: &TableSpec) -> std::result::Result<(), String> {
        let (c, s) = self.region();
        if c.iter().chain(s.iter()).any(|v| !v.is_finite()) {
            return Err("arrangement.center / arrangement.size: a value is NaN or infinite".into());
        }
        if s[0] <= 0.0 || s[1] <= 0.0 {
            return Err(format!("arrangement.size must be positive, got {s:?}"));
        }
        for k in 0..2 {
            let (lo, hi) = (c[k] - s[k] * 0.5, c[k] + s[k] * 0.5);
            let (tlo, thi) = (
                table.center[k] - table.size[k] * 0.5,
                table.center[k] + table.size[k] * 0.5,
            );
            if lo < tlo - 1e-6 || hi > thi + 1e-6 {
                let axis = ["x", "y"][k];
                return Err(format!(
                    "arrangement.center / arrangement.size: the region spans {axis} ∈ [{lo:.3}, {hi:.3}] m, \
                     beyond the table's [{tlo:.3}, {thi:.3}] m"
                ));
            }
        }
        let nonneg = |what: &str, v: f32| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("arrangement.{what} must be ≥ 0, got {v}"))
            }
        };
        match self {
            Arrangement::Single { clearance, .. } => nonneg("clearance", *clearance),
            Arrangement::Pile {
                drop_height, gap, ..
            } => {
                nonneg("gap", *gap)?;
                if !(drop_height.is_finite() && *drop_height > 0.0) {
                    return Err(format!(
                        "arrangement.drop_height must be positive, got {drop_height}"
                    ));
                }
                Ok(())
            }
            Arrangement::Packed {
                gap,
                max_tries,
                clearance,
                ..
            } => {
                nonneg("gap", *gap)?;
                nonneg("clearance", *clearance)?;
                if *max_tries == 0 {
                    return Err("arrangement.max_tries must be at least 1".into());
                }
                Ok(())
            }
        }
    }
}

fn default_library() -> PathBuf {
    PathBuf::from("objects.toml")
}

/// A scene file: library, table, objects, arrangement and default seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    /// Scene name (default: the file stem).
    #[serde(default)]
    pub name: String,
    /// Default seed for [`arrange`].
    pub seed: u64,
    /// Object library; a relative path is relative to the scene file (default `objects.toml`).
    #[serde(default = "default_library")]
    pub library: PathBuf,
    /// The table.
    pub table: TableSpec,
    /// Which objects.
    pub objects: ObjectSelection,
    /// How they are arranged.
    pub arrangement: Arrangement,
    /// The file this scene was read from (not a key of the file).
    #[serde(skip)]
    pub path: PathBuf,
}

impl SceneSpec {
    /// Loads a scene file, checks it and that its object names exist in its library; errors
    /// name the file and the field or object.
    /// (Only the library's names are read here; its geometry is built by
    /// [`ObjectLibrary::load`] or [`SceneSpec::load_with_library`].)
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let spec = Self::from_toml_str(&text, path)?;
        let lib_text =
            std::fs::read_to_string(&spec.library).map_err(|e| Error::io(&spec.library, e))?;
        let file: LibraryFile =
            toml::from_str(&lib_text).map_err(|e| Error::parse(&spec.library, e.to_string()))?;
        let entries: Vec<(&str, Split, Category)> = file
            .objects
            .iter()
            .map(|o| (o.name.as_str(), o.split, o.category))
            .collect();
        spec.check_entries(&entries, &spec.library)?;
        Ok(spec)
    }

    /// Loads a scene file and the library it names (checked against each other).
    pub fn load_with_library(path: impl AsRef<Path>) -> Result<(Self, ObjectLibrary)> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let spec = Self::from_toml_str(&text, path)?;
        let lib = ObjectLibrary::load(&spec.library)?;
        spec.check_names(&lib)?;
        Ok((spec, lib))
    }

    /// Parses and checks scene text (not the object names); `path` names the file in errors
    /// and anchors a relative `library` path.
    pub fn from_toml_str(text: &str, path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mut spec: SceneSpec =
            toml::from_str(text).map_err(|e| Error::parse(path, e.to_string()))?;
        spec.path = path.to_path_buf();
        if spec.name.is_empty() {
            spec.name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "scene".into());
        }
        if spec.library.is_relative() {
            let dir = path.parent().unwrap_or(Path::new(""));
            spec.library = dir.join(&spec.library);
        }
        spec.table.validate().map_err(|m| Error::parse(path, m))?;
        spec.arrangement
            .validate(&spec.table)
            .map_err(|m| Error::parse(path, m))?;
        let sel = &spec.objects;
        match (sel.names.is_empty(), sel.draw) {
            (true, None) => {
                return Err(Error::parse(
                    path,
                    "objects: give `names = [...]` or `draw = K`",
                ))
            }
            (false, Some(_)) => {
                return Err(Error::parse(
                    path,
                    "objects: give either `names` or `draw`, not both",
                ))
            }
            (_, Some(0)) => return Err(Error::parse(path, "objects.draw must be at least 1")),
            (false, None) if sel.split.is_some() || sel.category.is_some() => {
                return Err(Error::parse(
                    path,
                    "objects.split / objects.category only apply to `draw`",
                ))
            }
            _ => {}
        }
        let count = sel.draw.unwrap_or(sel.names.len());
        if matches!(spec.arrangement, Arrangement::Single { .. }) && count != 1 {
            return Err(Error::parse(path, format!("arrangement.mode = \"single\" needs exactly one object, objects selects {count}")));
        }
        Ok(spec)
    }

    /// Checks that every named object exists in `lib` and that a draw has enough candidates.
    pub fn check_names(&self, lib: &ObjectLibrary) -> Result<()> {
        let entries: Vec<(&str, Split, Category)> = lib
            .objects()
            .iter()
            .map(|o| (o.name(), o.split(), o.category()))
            .collect();
        self.check_entries(&entries, lib.path())
    }

    fn check_entries(&self, entries: &[(&str, Split, Category)], lib_path: &Path) -> Result<()> {
        for (i, name) in self.objects.names.iter().enumerate() {
            if !entries.iter().any(|e| e.0 == name) {
                return Err(Error::parse(
                    &self.path,
                    format!(
                        "objects.names[{i}]: unknown object '{name}' (not in {})",
                        lib_path.display()
                    ),
                ));
            }
        }
        if let Some(k) = self.objects.draw {
            let n = entries
                .iter()
                .filter(|e| self.objects.split.is_none_or(|s| s == e.1))
                .filter(|e| self.objects.category.is_none_or(|c| c == e.2))
                .count();
            if k > n {
                return Err(Error::parse(
                    &self.path,
                    format!(
                        "objects.draw = {k} but {} has only {n} matching objects",
                        lib_path.display()
                    ),
                ));
            }
        }
        Ok(())
    }

    fn candidates<'a>(&self, lib: &'a ObjectLibrary) -> Vec<&'a Arc<LibraryObject>> {
        lib.objects()
            .iter()
            .filter(|o| self.objects.split.is_none_or(|s| s == o.spec.split))
            .filter(|o| self.objects.category.is_none_or(|c| c == o.spec.category))
            .collect()
    }

    /// The objects this scene uses for `seed`, in id order.
    pub fn select(&self, lib: &ObjectLibrary, seed: u64) -> Result<Vec<Arc<LibraryObject>>> {
        self.check_names(lib)?;
        if let Some(k) = self.objects.draw {
            let mut c = self.candidates(lib);
            Rng::new(seed).fork(1).shuffle(&mut c);
            Ok(c.into_iter().take(k).cloned().collect())
        } else {
            Ok(self
                .objects
                .names
                .iter()
                .map(|n| lib.get(n).expect("checked").clone())
                .collect())
        }
    }
}

/// An object placed in a scene: library object, unique id and initial world pose.
#[derive(Clone, Debug)]
pub struct PlacedObject {
    /// Unique id within the scene, starting at 1 (0 can mean the table or background).
    pub id: u32,
    /// The library object.
    pub object: Arc<LibraryObject>,
    /// Initial pose `T_world_object`.
    pub pose: Iso3,
}

impl PlacedObject {
    /// The object's library name.
    pub fn name(&self) -> &str {
        self.object.name()
    }
}

/// Footprint of a shape under `rot`: centre of its x-y bounds (object-frame offset, rotated)
/// and the radius of a circle about it enclosing the shape.
fn footprint(obj: &LibraryObject, rot: &UnitQuaternion<f32>) -> (Vector2<f32>, f32) {
    let pts: Vec<Vector2<f32>> = obj
        .shape
        .mesh()
        .vertices
        .iter()
        .map(|v| {
            let p = rot * Vec3::new(v[0], v[1], v[2]);
            Vector2::new(p.x, p.y)
        })
        .collect();
    let (lo, hi) = pts.iter().fold(
        (
            Vector2::repeat(f32::INFINITY),
            Vector2::repeat(f32::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    );
    let c = (lo + hi) * 0.5;
    let r = pts.iter().map(|p| (p - c).norm()).fold(0.0, f32::max) + obj.shape.mesh_tolerance();
    (c, r)
}

/// Lowest z of the shape under `rot` (exact, from parry's bounding box).
fn lowest_z(obj: &LibraryObject, rot: &UnitQuaternion<f32>) -> f32 {
    obj.shape
        .aabb(&Iso3::from_parts(Translation3::identity(), *rot))
        .0
        .z
}

fn yaw(a: f32) -> UnitQuaternion<f32> {
    UnitQuaternion::from_axis_angle(&Vec3::z_axis(), a)
}

/// Initial poses for the scene's objects from `seed`: the same seed gives the same poses.
pub fn arrange(spec: &SceneSpec, lib: &ObjectLibrary, seed: u64) -> Result<Vec<PlacedObject>> {
    let objects = spec.select(lib, seed)?;
    let mut rng = Rng::new(seed).fork(2);
    let top = spec.table.top_z;
    let (center, size) = spec.arrangement.region();
    let poses: Vec<Iso3> = match &spec.arrangement {
        Arrangement::Single {
            orientation,
            clearance,
            ..
        } => {
            let obj = &objects[0];
            let rot = match orientation {
                Orientation::Random => rng.rotation(),
                Orientation::Upright => yaw(rng.range(0.0, TAU)) * obj.rest,
            };
            let (c, r) = footprint(obj, &rot);
            let sample = |rng: &mut Rng, k: usize| {
                let half = (size[k] * 0.5 - r).max(0.0);
                center[k] + rng.range(-half, half)
            };
            let (x, y) = (sample(&mut rng, 0), sample(&mut rng, 1));
            let z = top + clearance - lowest_z(obj, &rot);
            vec![Iso3::from_parts(
                Translation3::new(x - c.x, y - c.y, z),
                rot,
            )]
        }
        Arrangement::Pile {
            drop_height, gap, ..
        } => {
            let mut boxes: Vec<(Pt3, Pt3)> = Vec::new();
            let mut poses = Vec::new();
            for obj in &objects {
                let rot = rng.rotation();
                let (lo, hi) = obj
                    .shape
                    .aabb(&Iso3::from_parts(Translation3::identity(), rot));
                let half = (hi - lo) * 0.5;
                let mid = nalgebra::center(&lo, &hi);
                let cx = center[0] + rng.range(-size[0] * 0.5, size[0] * 0.5);
                let cy = center[1] + rng.range(-size[1] * 0.5, size[1] * 0.5);
                let mut bottom = top + drop_height;
                for (blo, bhi) in &boxes {
                    let apart_x = cx + half.x + gap <= blo.x || cx - half.x - gap >= bhi.x;
                    let apart_y = cy + half.y + gap <= blo.y || cy - half.y - gap >= bhi.y;
                    if !(apart_x || apart_y) {
                        bottom = bottom.max(bhi.z + gap);
                    }
                }
                let t = Vec3::new(cx - mid.x, cy - mid.y, bottom - lo.z);
                boxes.push((lo + t, hi + t));
                poses.push(Iso3::from_parts(t.into(), rot));
            }
            poses
        }
        Arrangement::Packed {
            gap,
            max_tries,
            clearance,
            ..
        } => pack(spec, &objects, &mut rng, *gap, *max_tries, *clearance)?,
    };
    Ok(objects
        .into_iter()
        .zip(poses)
        .enumerate()
        .map(|(i, (object, pose))| PlacedObject {
            id: i as u32 + 1,
            object,
            pose,
        })
        .collect())
}

/// Upright objects with random yaw and non-overlapping footprint circles inside the region.
fn pack(
    spec: &SceneSpec,
    objects: &[Arc<LibraryObject>],
    rng: &mut Rng,
    gap: f32,
    max_tries: u32,
    clearance: f32,
) -> Result<Vec<Iso3>> {
    let (center, size) = spec.arrangement.region();
    let what = || format!("packed arrangement of {}", spec.path.display());
    let prints: Vec<(Vector2<f32>, f32)> = objects.iter().map(|o| footprint(o, &o.rest)).collect();
    for (o, (_, r)) in objects.iter().zip(&prints) {
        if 2.0 * r > size[0].min(size[1]) {
            return Err(Error::invalid(
                what(),
                format!(
                    "'{}' has a footprint {:.3} m across, wider than the {:.3} × {:.3} m region",
                    o.name(),
                    2.0 * r,
                    size[0],
                    size[1]
                ),
            ));
        }
    }
    // Largest first: it is the hardest to fit.
    let mut order: Vec<usize> = (0..objects.len()).collect();
    order.sort_by(|&a, &b| prints[b].1.total_cmp(&prints[a].1));
    let mut worst = (0usize, 0usize);
    for _ in 0..PACK_RESTARTS {
        let mut placed: Vec<(usize, Vector2<f32>, f32, f32)> = Vec::new(); // index, centre, radius, yaw
        for (n, &i) in order.iter().enumerate() {
            let r = prints[i].1;
            let mut found = None;
            for _ in 0..max_tries {
                let x = center[0] + rng.range(-(size[0] * 0.5 - r), size[0] * 0.5 - r);
                let y = center[1] + rng.range(-(size[1] * 0.5 - r), size[1] * 0.5 - r);
                let p = Vector2::new(x, y);
                if placed
                    .iter()
                    .all(|(_, q, rq, _)| (p - q).norm() >= r + rq + gap)
                {
                    found = Some(p);
                    break;
                }
            }
            match found {
                Some(p) => placed.push((i, p, r, rng.range(0.0, TAU))),
                None => {
                    if n > worst.0 {
                        worst = (n, i);
                    }
                    break;
                }
            }
        }
        if placed.len() == objects.len() {
            let mut poses = vec![Iso3::identity(); objects.len()];
            for (i, p, _, a) in placed {
                let obj = &objects[i];
                let rot = yaw(a) * obj.rest;
                let c = yaw(a) * Vec3::new(prints[i].0.x, prints[i].0.y, 0.0);
                let z = spec.table.top_z + clearance - lowest_z(obj, &rot);
                poses[i] = Iso3::from_parts(Translation3::new(p.x - c.x, p.y - c.y, z), rot);
            }
            return Ok(poses);
        }
    }
    Err(Error::invalid(
        what(),
        format!(
            "could not place '{}' ({} of {} objects) without overlap in the {:.3} × {:.3} m region \
             (gap {gap} m) after {PACK_RESTARTS} restarts of {max_tries} tries each; use a larger \
             region, a smaller gap or fewer objects",
            objects[worst.1].name(),
            worst.0 + 1,
            objects.len(),
            size[0],
            size[1]
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rapier3d::parry::query::intersection_test;

    fn scenes_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
    }

    fn library() -> &'static ObjectLibrary {
        static LIB: std::sync::OnceLock<ObjectLibrary> = std::sync::OnceLock::new();
        LIB.get_or_init(|| ObjectLibrary::load(scenes_dir().join("objects.toml")).unwrap())
    }

    fn scene(name: &str) -> SceneSpec {
        let spec = SceneSpec::from_toml_str(
            &std::fs::read_to_string(scenes_dir().join(name)).unwrap(),
            scenes_dir().join(name),
        )
        .unwrap();
        spec.check_names(library()).unwrap();
        spec
    }

    fn temp_file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ssgrasp_scene_test_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn library_matches_the_paper() {
        let lib = library();
        assert_eq!(lib.len(), 18);
        for split in [Split::Data, Split::Test] {
            let objs = lib.with_split(split);
            assert_eq!(objs.len(), 9, "{split}");
            for cat in [Category::Fruit, Category::Box, Category::Column] {
                assert_eq!(
                    objs.iter().filter(|o| o.category() == cat).count(),
                    3,
                    "{split} {cat}"
                );
            }
        }
        for o in lib.objects() {
            let w = o.shape.clampable_width();
            assert!(
                (MIN_CLAMP_WIDTH..=MAX_CLAMP_WIDTH).contains(&w),
                "{}: clampable width {w}",
                o.name()
            );
            assert!(
                o.mass > 0.005 && o.mass < 0.5,
                "{}: mass {}",
                o.name(),
                o.mass
            );
            assert!(o.collider_density().is_finite() && o.collider_density() > 0.0);
            let v = o.shape.volume();
            assert!(
                v > 0.0 && v <= o.shape.collider_volume() * 1.001,
                "{}: volume {v}",
                o.name()
            );
        }
        let fruit_balls = lib
            .objects()
            .iter()
            .filter(|o| {
                o.category() == Category::Fruit && matches!(o.spec.shape, ShapeSpec::Ball { .. })
            })
            .count();
        assert!(fruit_balls < 6);
        assert!(lib.objects().iter().any(|o| o.shape.is_compound()));
    }

    #[test]
    fn rest_orientations_are_stable() {
        // Resting upright, the centre of mass lies over the support polygon (the mesh points
        // within 0.5 mm of the lowest one).
        for o in library().objects() {
            let com = o.shape.shared_shape().mass_properties(1.0).local_com;
            let com = o.rest * Vec3::new(com.x, com.y, com.z);
            let pts: Vec<Vec3> = o
                .shape
                .mesh()
                .vertices
                .iter()
                .map(|v| o.rest * Vec3::from(*v))
                .collect();
            let low = pts.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
            let contact: Vec<&Vec3> = pts.iter().filter(|p| p.z < low + 5e-4).collect();
            for k in 0..64 {
                let a = TAU * k as f32 / 64.0;
                let d = Vector2::new(a.cos(), a.sin());
                let reach = contact
                    .iter()
                    .map(|p| d.dot(&p.xy()))
                    .fold(f32::NEG_INFINITY, f32::max);
                assert!(
                    reach >= d.dot(&com.xy()) - 1e-3,
                    "{}: centre of mass outside the support",
                    o.name()
                );
            }
            if o.name() == "carambola" {
                // On two ridges, not balanced on one.
                let span = |f: fn(&Vec3) -> f32| {
                    let v: Vec<f32> = contact.iter().map(|p| f(p)).collect();
                    v.iter().cloned().fold(f32::NEG_INFINITY, f32::max)
                        - v.iter().cloned().fold(f32::INFINITY, f32::min)
                };
                assert!(
                    span(|p| p.x) > 0.02, // across the axis (y); along it the taper curves
                    "carambola rests on one ridge"
                );
            }
        }
    }

    #[test]
    fn meshes_enclose_the_collision_shapes() {
        // The surface mesh's volume matches a Monte Carlo estimate of the union of the pieces.
        let lib = library();
        let mut rng = Rng::new(5);
        for o in lib.objects() {
            let (lo, hi) = o.shape.aabb(&Iso3::identity());
            let n = 20_000;
            let inside = (0..n)
                .filter(|_| {
                    let p = Pt3::new(
                        rng.range(lo.x, hi.x),
                        rng.range(lo.y, hi.y),
                        rng.range(lo.z, hi.z),
                    );
                    o.shape.contains(&Iso3::identity(), &p)
                })
                .count();
            let mc = inside as f32 / n as f32 * (hi - lo).product();
            let v = o.shape.volume();
            assert!(
                (v - mc).abs() / mc < 0.03,
                "{}: mesh volume {v}, Monte Carlo {mc}",
                o.name()
            );
        }
    }

    #[test]
    fn every_scene_loads_and_arranges_deterministically() {
        for name in ["single.toml", "pile.toml", "packed.toml"] {
            let (spec, lib) = (scene(name), library());
            let a = arrange(&spec, lib, spec.seed).unwrap();
            let b = arrange(&spec, lib, spec.seed).unwrap();
            let c = arrange(&spec, lib, spec.seed + 1).unwrap();
            assert!(!a.is_empty());
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.id, y.id);
                assert_eq!(x.name(), y.name());
                assert_eq!(x.pose, y.pose, "{name}: same seed, different pose");
            }
            let same = a.len() == c.len()
                && a.iter()
                    .zip(&c)
                    .all(|(x, y)| x.name() == y.name() && x.pose == y.pose);
            assert!(!same, "{name}: a different seed gave the same arrangement");
            let mut ids: Vec<u32> = a.iter().map(|p| p.id).collect();
            ids.dedup();
            assert_eq!(ids.len(), a.len());
            for p in &a {
                assert!(
                    spec.table.on_table(&p.pose),
                    "{name}: {} starts off the table",
                    p.name()
                );
                let (lo, _) = p.object.shape.aabb(&p.pose);
                assert!(
                    lo.z >= spec.table.top_z - 1e-5,
                    "{name}: {} starts below the table top",
                    p.name()
                );
            }
            assert_no_overlap(&a, name);
        }
    }

    fn assert_no_overlap(objs: &[PlacedObject], what: &str) {
        for (i, a) in objs.iter().enumerate() {
            for b in &objs[i + 1..] {
                let hit = intersection_test(
                    &a.pose.into(),
                    &*a.object.shape.shared_shape(),
                    &b.pose.into(),
                    &*b.object.shape.shared_shape(),
                )
                .unwrap();
                assert!(
                    !hit.intersecting,
                    "{what}: {} and {} overlap",
                    a.name(),
                    b.name()
                );
            }
        }
    }

    #[test]
    fn packed_footprints_are_disjoint_and_upright() {
        let (spec, lib) = (scene("packed.toml"), library());
        let Arrangement::Packed {
            gap, center, size, ..
        } = spec.arrangement.clone()
        else {
            panic!("packed.toml is not packed")
        };
        for seed in 0..20 {
            let objs = arrange(&spec, lib, seed).unwrap();
            let circles: Vec<(Vector2<f32>, f32)> = objs
                .iter()
                .map(|p| {
                    let rot = p.pose.rotation;
                    let (c, r) = footprint(&p.object, &rot);
                    (
                        Vector2::new(p.pose.translation.x, p.pose.translation.y) + c,
                        r,
                    )
                })
                .collect();
            for (i, (c, r)) in circles.iter().enumerate() {
                for k in 0..2 {
                    assert!(
                        (c[k] - center[k]).abs() + r <= size[k] * 0.5 + 1e-4,
                        "seed {seed}: outside the region"
                    );
                }
                for (d, s) in &circles[i + 1..] {
                    assert!(
                        (c - d).norm() >= r + s + gap - 1e-4,
                        "seed {seed}: footprints overlap"
                    );
                }
            }
            for p in &objs {
                let up = p.pose.rotation * (p.object.rest.inverse() * Vec3::z());
                assert!(up.z > 0.9999, "seed {seed}: {} is not upright", p.name());
            }
            assert_no_overlap(&objs, "packed");
        }
    }

    #[test]
    fn packing_too_many_is_a_clear_error() {
        let lib_path = scenes_dir().join("objects.toml");
        let text = format!(
            "seed = 1\nlibrary = {:?}\n[table]\ncenter = [0.5, 0.0]\nsize = [0.6, 0.8]\n\
             [objects]\nnames = [\"napkin_pack\", \"napkin_pack\", \"napkin_pack\", \"napkin_pack\", \"napkin_pack\"]\n\
             [arrangement]\nmode = \"packed\"\ncenter = [0.5, 0.0]\nsize = [0.15, 0.15]\nmax_tries = 50\n",
            lib_path.to_str().unwrap()
        );
        let p = temp_file("crowded.toml", &text);
        let spec = SceneSpec::from_toml_str(&text, &p).unwrap();
        let e = arrange(&spec, library(), 1).unwrap_err().to_string();
        assert!(
            e.contains("crowded.toml")
                && e.contains("napkin_pack")
                && e.contains("could not place"),
            "{e}"
        );
    }

    #[test]
    fn errors_name_file_and_key() {
        let lib_path = scenes_dir().join("objects.toml");
        let good = std::fs::read_to_string(&lib_path).unwrap();
        // Unknown key in the library.
        let bad = good.replacen("friction = ", "colour = \"red\"\nfriction = ", 1);
        let p = temp_file("objects_bad_key.toml", &bad);
        let e = ObjectLibrary::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("objects_bad_key.toml") && e.contains("colour"),
            "{e}"
        );
        // Unknown key inside a shape table.
        let bad = good.replacen(
            "type = \"star_prism\"",
            "type = \"star_prism\"\nsharpness = 2",
            1,
        );
        let p = temp_file("objects_bad_shape.toml", &bad);
        let e = ObjectLibrary::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("objects_bad_shape.toml") && e.contains("sharpness"),
            "{e}"
        );
        // Malformed TOML.
        let p = temp_file(
            "objects_malformed.toml",
            "[[object]]\nname = \"kiwi\ncategory = ",
        );
        let e = ObjectLibrary::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("objects_malformed.toml") && e.contains("line"),
            "{e}"
        );

        let lib = lib_path.to_str().unwrap();
        let scene = |objects: &str, extra: &str| {
            format!(
                "seed = 3\nlibrary = {lib:?}\n{extra}[table]\ncenter = [0.5, 0.0]\nsize = [0.6, 0.8]\n\
                 [objects]\n{objects}\n[arrangement]\nmode = \"pile\"\ncenter = [0.5, 0.0]\nsize = [0.1, 0.1]\n"
            )
        };
        // The base scene is fine.
        let p = temp_file("scene_ok.toml", &scene("names = [\"kiwi\", \"pear\"]", ""));
        SceneSpec::load(&p).unwrap();
        // Unknown object.
        let p = temp_file(
            "scene_unknown_object.toml",
            &scene("names = [\"kiwi\", \"durian\"]", ""),
        );
        let e = SceneSpec::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_unknown_object.toml") && e.contains("durian"),
            "{e}"
        );
        // Unknown key.
        let p = temp_file(
            "scene_unknown_key.toml",
            &scene("names = [\"kiwi\"]", "gravity = 9.8\n"),
        );
        let e = SceneSpec::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_unknown_key.toml") && e.contains("gravity"),
            "{e}"
        );
        let p = temp_file(
            "scene_unknown_table_key.toml",
            &scene("names = [\"kiwi\"]", "").replace("[table]\n", "[table]\nheight = 0.7\n"),
        );
        let e = SceneSpec::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_unknown_table_key.toml") && e.contains("height"),
            "{e}"
        );
        let p = temp_file(
            "scene_unknown_mode_key.toml",
            &scene("names = [\"kiwi\"]", "")
                .replace("mode = \"pile\"\n", "mode = \"pile\"\nwobble = 1\n"),
        );
        let e = SceneSpec::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_unknown_mode_key.toml") && e.contains("wobble"),
            "{e}"
        );
        // Malformed TOML.
        let p = temp_file("scene_malformed.toml", "seed = [1,\n");
        let e = SceneSpec::load(&p).unwrap_err().to_string();
        assert!(e.contains("scene_malformed.toml"), "{e}");
        // Bad value: a field name in the message.
        let p = temp_file(
            "scene_bad_region.toml",
            &scene("names = [\"kiwi\"]", "").replace("size = [0.1, 0.1]", "size = [2.0, 0.1]"),
        );
        let e = SceneSpec::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_bad_region.toml") && e.contains("arrangement.size"),
            "{e}"
        );
        // Too many to draw.
        let p = temp_file("scene_draw.toml", &scene("draw = 10\nsplit = \"test\"", ""));
        let e = SceneSpec::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_draw.toml") && e.contains("objects.draw"),
            "{e}"
        );
    }

    #[test]
    fn table_extent() {
        let t = TableSpec {
            top_z: 0.0,
            center: [0.5, 0.0],
            size: [0.6, 0.8],
            thickness: 0.05,
            friction: 0.5,
        };
        assert!(t.on_table(&Iso3::translation(0.5, 0.1, 0.02)));
        assert!(!t.on_table(&Iso3::translation(0.85, 0.0, 0.02)));
        assert!(!t.on_table(&Iso3::translation(0.5, 0.0, -0.3)));
        assert!((t.pose().translation.z + 0.025).abs() < 1e-7);
    }
}
