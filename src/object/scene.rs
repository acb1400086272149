//! Scene files: a library, the table, which objects to use and how to arrange them. World
//! frame = robot base, z up; the table top is at `table.top_z`.

use super::library::*;
use crate::error::{Error, Result};
use crate::math::{Iso3, Pt3, Vec3};
use crate::rng::Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How far below the table top (m) an object's origin may sink and still count as on the table.
pub const ON_TABLE_DROP: f32 = 0.02;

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
fn default_vgn_drop_height() -> f32 {
    0.2
}
fn default_box_size() -> [f32; 2] {
    [0.26, 0.26]
}
fn default_box_height() -> f32 {
    0.13
}
fn default_drop_settle() -> f32 {
    1.0
}
fn default_max_attempts() -> u32 {
    12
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
    /// VGN's pile: objects drawn with replacement, dropped one at a time in random
    /// orientations from `drop_height` at x, y in the region into a box around it, each
    /// settling for up to `drop_settle_s`; then the box is removed and the pile settles.
    VgnPile {
        /// Region centre (x, y); the box is centred on it.
        center: [f32; 2],
        /// Where the objects' origins are dropped (x, y extent; VGN: the middle third of its
        /// 0.3 m workspace).
        size: [f32; 2],
        /// Height of the objects' origins above the table top when dropped (m).
        #[serde(default = "default_vgn_drop_height")]
        drop_height: f32,
        /// Inside extent of the box (x, y, m).
        #[serde(default = "default_box_size")]
        box_size: [f32; 2],
        /// Height of the box walls (m).
        #[serde(default = "default_box_height")]
        box_height: f32,
        /// Longest settling after each drop (simulated s).
        #[serde(default = "default_drop_settle")]
        drop_settle_s: f32,
    },
    /// VGN's packed: up to `max_attempts` tries, each an object drawn with replacement,
    /// upright with a random yaw at x, y in the region (its origin), its lowest point
    /// `clearance` above the table; a try that overlaps an object already there is dropped,
    /// and the scene stops at `objects.draw` objects.
    VgnPacked {
        /// Region centre (x, y).
        center: [f32; 2],
        /// Where the objects' origins fall (x, y extent).
        size: [f32; 2],
        /// Tries per scene.
        #[serde(default = "default_max_attempts")]
        max_attempts: u32,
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
            Arrangement::VgnPile { .. } => "vgn_pile",
            Arrangement::VgnPacked { .. } => "vgn_packed",
        }
    }

    /// How many objects a draw of `k` picks, with replacement, in VGN's modes (pile: `k`,
    /// packed: one per try); `None` for the modes that draw `k` distinct objects.
    pub fn tries(&self, k: usize) -> Option<usize> {
        match self {
            Arrangement::VgnPile { .. } => Some(k),
            Arrangement::VgnPacked { max_attempts, .. } => Some(*max_attempts as usize),
            _ => None,
        }
    }

    /// The region's centre and size.
    pub fn region(&self) -> ([f32; 2], [f32; 2]) {
        match self {
            Arrangement::Single { center, size, .. }
            | Arrangement::Pile { center, size, .. }
            | Arrangement::Packed { center, size, .. }
            | Arrangement::VgnPile { center, size, .. }
            | Arrangement::VgnPacked { center, size, .. } => (*center, *size),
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
            Arrangement::VgnPile {
                drop_height,
                box_size,
                box_height,
                drop_settle_s,
                ..
            } => {
                let positive = |what: &str, v: f32| {
                    if v.is_finite() && v > 0.0 {
                        Ok(())
                    } else {
                        Err(format!("arrangement.{what} must be positive, got {v}"))
                    }
                };
                positive("drop_height", *drop_height)?;
                positive("box_size[0]", box_size[0])?;
                positive("box_size[1]", box_size[1])?;
                positive("box_height", *box_height)?;
                positive("drop_settle_s", *drop_settle_s)?;
                if box_size[0] < s[0] || box_size[1] < s[1] {
                    return Err(format!(
                        "arrangement.box_size {box_size:?} must enclose the drop region {s:?}"
                    ));
                }
                for k in 0..2 {
                    let (lo, hi) = (c[k] - box_size[k] * 0.5, c[k] + box_size[k] * 0.5);
                    let (tlo, thi) = (
                        table.center[k] - table.size[k] * 0.5,
                        table.center[k] + table.size[k] * 0.5,
                    );
                    if lo < tlo - 1e-6 || hi > thi + 1e-6 {
                        return Err(format!(
                            "arrangement.box_size: the box spans {} ∈ [{lo:.3}, {hi:.3}] m, beyond \
                             the table's [{tlo:.3}, {thi:.3}] m",
                            ["x", "y"][k]
                        ));
                    }
                }
                Ok(())
            }
            Arrangement::VgnPacked {
                max_attempts,
                clearance,
                ..
            } => {
                nonneg("clearance", *clearance)?;
                if *max_attempts == 0 {
                    return Err("arrangement.max_attempts must be at least 1".into());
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
    /// Range `[lo, hi]` each object's scale is drawn from (uniform, seeded; default none:
    /// objects keep their library size). Density is kept, so mass scales by s³.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<[f32; 2]>,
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
        let (file, _) = LibraryFile::read(&spec.library)
            .map_err(|e| Error::parse(path, format!("library: {e}")))?;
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
        if let Some([lo, hi]) = spec.scale {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 100.0) {
                return Err(Error::parse(
                    path,
                    format!("scale = [{lo}, {hi}]: give 0 < lo ≤ hi ≤ 100"),
                ));
            }
        }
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
            if k > n || n == 0 {
                if self.arrangement.tries(k).is_some() && n > 0 {
                    return Ok(());
                }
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
            let mut rng = Rng::new(seed).fork(1);
            Ok(match self.arrangement.tries(k) {
                // VGN draws with replacement.
                Some(n) => (0..n).map(|_| c[rng.below(c.len())].clone()).collect(),
                None => {
                    rng.shuffle(&mut c);
                    c.into_iter().take(k).cloned().collect()
                }
            })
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
