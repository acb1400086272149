//! Convex decomposition of a mesh with parry's V-HACD, cached on disk keyed by a hash of the
//! mesh and the parameters (`[vhacd]` in the library file).
//!
//! Cache folder: `[vhacd] cache_dir` (relative to the library file), else
//! `$SSGRASP_VHACD_CACHE`, else `$XDG_CACHE_HOME/ssgrasp/vhacd`, else
//! `$HOME/.cache/ssgrasp/vhacd`. A cache file that does not check out is recomputed and
//! rewritten (atomically).

use super::mesh::TriMeshData;
use crate::error::{write_atomic, Error, Result};
use rapier3d::parry::math::Vector as PVec;
use rapier3d::parry::transformation::vhacd::{VHACDParameters, VHACD};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"SSGVHAC1";

fn d_resolution() -> u32 {
    64
}
fn d_concavity() -> f32 {
    0.01
}
fn d_max_hulls() -> u32 {
    24
}
fn d_down() -> u32 {
    4
}
fn d_bias() -> f32 {
    0.05
}

/// V-HACD parameters (parry's, with a cap on the hull count) and the cache folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VhacdSettings {
    /// Voxel grid resolution along the longest axis (default 64).
    #[serde(default = "d_resolution")]
    pub resolution: u32,
    /// Largest concavity left in a part (default 0.01).
    #[serde(default = "d_concavity")]
    pub concavity: f32,
    /// Most convex parts (default 24).
    #[serde(default = "d_max_hulls")]
    pub max_convex_hulls: u32,
    /// Plane search downsampling (default 4).
    #[serde(default = "d_down")]
    pub plane_downsampling: u32,
    /// Hull downsampling while searching (default 4).
    #[serde(default = "d_down")]
    pub convex_hull_downsampling: u32,
    /// Bias towards symmetry planes (default 0.05).
    #[serde(default = "d_bias")]
    pub alpha: f32,
    /// Bias towards revolution axes (default 0.05).
    #[serde(default = "d_bias")]
    pub beta: f32,
    /// Cache folder (default: see the module doc).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cache_dir: Option<PathBuf>,
}

impl Default for VhacdSettings {
    fn default() -> Self {
        toml::from_str("").expect("all fields have defaults")
    }
}

/// Where a decomposition came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cached {
    /// Read from the cache.
    Hit,
    /// Computed and stored (no cache file yet).
    Computed,
    /// The cache file did not check out; computed again and rewritten.
    Replaced,
}

impl VhacdSettings {
    /// Checks the values; the error names the `vhacd.` key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(8..=512).contains(&self.resolution) {
            return Err(format!(
                "vhacd.resolution must be 8 to 512, got {}",
                self.resolution
            ));
        }
        if !(1..=1024).contains(&self.max_convex_hulls) {
            return Err(format!(
                "vhacd.max_convex_hulls must be 1 to 1024, got {}",
                self.max_convex_hulls
            ));
        }
        for (k, v) in [
            ("concavity", self.concavity),
            ("alpha", self.alpha),
            ("beta", self.beta),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(format!("vhacd.{k} must be in [0, 1], got {v}"));
            }
        }
        if self.plane_downsampling == 0 || self.convex_hull_downsampling == 0 {
            return Err("vhacd.*_downsampling must be at least 1".into());
        }
        Ok(())
    }

    /// The cache folder in force (see the module doc).
    pub fn cache_folder(&self) -> PathBuf {
        if let Some(d) = &self.cache_dir {
            return d.clone();
        }
        let env = |k: &str| {
            std::env::var_os(k)
                .filter(|v| !v.is_empty())
                .map(PathBuf::from)
        };
        if let Some(d) = env("SSGRASP_VHACD_CACHE") {
            return d;
        }
        if let Some(d) = env("XDG_CACHE_HOME") {
            return d.join("ssgrasp/vhacd");
        }
        match env("HOME") {
            Some(h) => h.join(".cache/ssgrasp/vhacd"),
            None => std::env::temp_dir().join("ssgrasp-vhacd"),
        }
    }

    fn params(&self) -> VHACDParameters {
        VHACDParameters {
            resolution: self.resolution,
            concavity: self.concavity,
            max_convex_hulls: self.max_convex_hulls,
            plane_downsampling: self.plane_downsampling,
            convex_hull_downsampling: self.convex_hull_downsampling,
            alpha: self.alpha,
            beta: self.beta,
            ..Default::default()
        }
    }

    /// The cache key of `mesh` under these parameters (hex of a 128-bit FNV-1a hash).
    pub fn key(&self, mesh: &TriMeshData) -> String {
        let mut bytes = Vec::with_capacity(12 * mesh.vertices.len() + 12 * mesh.triangles.len());
        for c in mesh.vertices.iter().flatten() {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        for k in mesh.triangles.iter().flatten() {
            bytes.extend_from_slice(&k.to_le_bytes());
        }
        let p = format!(
            "{MAGIC:?} {} {} {} {} {} {} {} {} {}",
            self.resolution,
            self.concavity,
            self.max_convex_hulls,
            self.plane_downsampling,
            self.convex_hull_downsampling,
            self.alpha,
            self.beta,
            mesh.vertices.len(),
            mesh.triangles.len()
        );
        bytes.extend_from_slice(p.as_bytes());
        format!(
            "{:016x}{:016x}",
            fnv1a(&bytes, 0xcbf2_9ce4_8422_2325),
            fnv1a(&bytes, 0x6c62_272e_07bb_0142)
        )
    }

    /// The convex parts of `mesh` as point sets: from the cache or computed (and stored).
    pub fn decompose(&self, mesh: &TriMeshData) -> Result<(Vec<Vec<[f32; 3]>>, Cached)> {
        let file = self
            .cache_folder()
            .join(format!("{}.hulls", self.key(mesh)));
        let mut outcome = Cached::Computed;
        if file.exists() {
            match std::fs::read(&file).map(|b| decode(&b)) {
                Ok(Some(h)) => return Ok((h, Cached::Hit)),
                _ => outcome = Cached::Replaced,
            }
        }
        let pts: Vec<PVec> = mesh
            .vertices
            .iter()
            .map(|v| PVec::new(v[0], v[1], v[2]))
            .collect();
        let d = VHACD::decompose(&self.params(), &pts, &mesh.triangles, true);
        let hulls: Vec<Vec<[f32; 3]>> = d
            .compute_exact_convex_hulls(&pts, &mesh.triangles)
            .into_iter()
            .map(|(v, _)| v.into_iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>())
            .filter(|v: &Vec<[f32; 3]>| v.len() >= 4)
            .collect();
        if hulls.is_empty() {
            return Err(Error::invalid(
                "mesh",
                "V-HACD found no convex part (is the mesh closed?)",
            ));
        }
        write_atomic(&file, &encode(&hulls))?;
        Ok((hulls, outcome))
    }
}

/// Whether `path` is a cache file that reads back (for tests and tools).
pub fn cache_file_ok(path: &Path) -> bool {
    std::fs::read(path).ok().and_then(|b| decode(&b)).is_some()
}

fn fnv1a(bytes: &[u8], offset: u64) -> u64 {
    bytes.iter().fold(offset, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// MAGIC, u32 hull count, per hull u32 point count and its points (3 × f32), FNV-1a of all.
fn encode(hulls: &[Vec<[f32; 3]>]) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&(hulls.len() as u32).to_le_bytes());
    for h in hulls {
        out.extend_from_slice(&(h.len() as u32).to_le_bytes());
        for c in h.iter().flatten() {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    let sum = fnv1a(&out, 0xcbf2_9ce4_8422_2325);
    out.extend_from_slice(&sum.to_le_bytes());
    out
}

/// The hulls of a cache file, or `None` when anything is off (sizes bounded by the bytes).
fn decode(b: &[u8]) -> Option<Vec<Vec<[f32; 3]>>> {
    let body = b.get(..b.len().checked_sub(8)?)?;
    let sum = u64::from_le_bytes(b[body.len()..].try_into().ok()?);
    if !body.starts_with(MAGIC) || fnv1a(body, 0xcbf2_9ce4_8422_2325) != sum {
        return None;
    }
    let mut at = MAGIC.len();
    let u32_at = |at: &mut usize| -> Option<u32> {
        let v = u32::from_le_bytes(body.get(*at..*at + 4)?.try_into().ok()?);
        *at += 4;
        Some(v)
    };
    let n = u32_at(&mut at)? as usize;
    if n == 0 || n > body.len() / 4 {
        return None;
    }
    let mut hulls = Vec::with_capacity(n);
    for _ in 0..n {
        let m = u32_at(&mut at)? as usize;
        if m < 4 || m > (body.len() - at) / 12 {
            return None;
        }
        let mut h = Vec::with_capacity(m);
        for _ in 0..m {
            let p = [0, 1, 2].map(|k| {
                let o = at + 4 * k;
                f32::from_le_bytes([body[o], body[o + 1], body[o + 2], body[o + 3]])
            });
            if p.iter().any(|v| !v.is_finite()) {
                return None;
            }
            at += 12;
            h.push(p);
        }
        hulls.push(h);
    }
    (at == body.len()).then_some(hulls)
}
