//! Library folders: every `*.urdf` object file of a folder as a library entry, named by its
//! file stem, with a held-out (test) rule by name.

use super::library::{Category, ObjectSpec, Split};
use super::mesh_object::resolve;
use super::spec::ShapeSpec;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

fn one() -> f32 {
    1.0
}

/// A `[[folder]]` table of a library file (or a scene's `library = "DIR"`, all defaults).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FolderSpec {
    /// The folder of URDF object files; relative to the library file.
    pub path: PathBuf,
    /// Names (file stems) held out for testing.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub test: Vec<String>,
    /// Fraction of the other names held out for testing, chosen by a hash of the name
    /// (stable across machines and folder contents; default 0).
    #[serde(default)]
    pub test_fraction: f32,
    /// Category of every object (default `other`).
    #[serde(default)]
    pub category: Category,
    /// Uniform scale of every object (default 1).
    #[serde(default = "one")]
    pub scale: f32,
    /// Density (kg/m³) for objects whose URDF gives no mass.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<f32>,
}

/// Where `name` falls in [0, 1): FNV-1a of the name with a murmur3 finaliser, so a held-out
/// set depends on the name alone (not on order, machine or the folder's other files).
pub fn name_fraction(name: &str) -> f64 {
    let mut h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    });
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

impl FolderSpec {
    /// The folder's entries in name order; `lib_file` anchors a relative path. Errors name
    /// the library file and the `folder` key.
    pub fn entries(&self, lib_file: &Path) -> Result<Vec<ObjectSpec>> {
        let bad =
            |m: String| Error::parse(lib_file, format!("folder '{}': {m}", self.path.display()));
        if !(self.test_fraction.is_finite() && (0.0..=1.0).contains(&self.test_fraction)) {
            return Err(bad(format!(
                "test_fraction must be in [0, 1], got {}",
                self.test_fraction
            )));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(bad(format!("scale must be positive, got {}", self.scale)));
        }
        let dir = resolve(lib_file, &self.path);
        let read = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
        let mut files: Vec<PathBuf> = Vec::new();
        for e in read {
            let p = e.map_err(|e| Error::io(&dir, e))?.path();
            if p.extension()
                .is_some_and(|x| x.eq_ignore_ascii_case("urdf"))
            {
                files.push(p);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(bad(format!("{} holds no .urdf files", dir.display())));
        }
        let names: Vec<String> = files
            .iter()
            .map(|f| {
                f.file_stem()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        for t in &self.test {
            if !names.contains(t) {
                return Err(bad(format!("test: '{t}' is not an object of the folder")));
            }
        }
        Ok(files
            .into_iter()
            .zip(names)
            .map(|(file, name)| {
                let held =
                    self.test.contains(&name) || name_fraction(&name) < self.test_fraction as f64;
                ObjectSpec {
                    split: if held { Split::Test } else { Split::Data },
                    category: self.category,
                    density: self.density,
                    mass: None,
                    friction: None,
                    rest_rpy_deg: [0.0; 3],
                    // Relative to the library file, as every entry's file is.
                    shape: ShapeSpec::Urdf {
                        file: self.path.join(file.file_name().unwrap_or_default()),
                        scale: self.scale,
                    },
                    name,
                }
            })
            .collect())
    }
}
