//! One dataset shard: N closing-region crops with their labels, as an `.npz` that
//! `numpy.load` reads as it is.
//!
//! | member | dtype | shape | meaning |
//! |---|---|---|---|
//! | `points` | f32 | [N, P, 3] | crop in the grasp frame (P = 1024) |
//! | `label` | u8 | [N] | 1 good, 0 bad |
//! | `mu` | f32 | [N] | score: smallest closing ladder μ; +inf = not closed at the largest μ |
//! | `pose` | f32 | [N, 4, 4] | `T_world_grasp`, row-major |
//! | `width` | f32 | [N] | distance between the finger pads at contact (m) |
//! | `scene` | u32 | [N] | scene id (see `manifest.json`) |
//! | `view` | u32 | [N] | index of the single view (frame of the scene's captures) |
//! | `normals` | f32 | [N, P, 3] | optional: unit normals of the crop points, grasp frame |

use super::npy::{NpyArray, NpyData};
use super::npz::{read_npz, write_npz};
use crate::error::{write_atomic, Error, Result};
use crate::math::{iso_from_rows, iso_to_rows, Iso3};
use std::path::Path;

/// One training example.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Crop points in the grasp frame.
    pub points: Vec<[f32; 3]>,
    /// Their normals in the grasp frame, if the shard stores normals.
    pub normals: Option<Vec<[f32; 3]>>,
    /// 1 good, 0 bad.
    pub label: u8,
    /// Score (+inf for a grasp not closed at the largest μ).
    pub mu: f32,
    /// `T_world_grasp`.
    pub pose: Iso3,
    /// Width between the finger pads at contact.
    pub width: f32,
    /// Scene id.
    pub scene: u32,
    /// View index within the scene.
    pub view: u32,
}

/// A shard's arrays, flat and C-ordered.
#[derive(Clone, Debug, PartialEq)]
pub struct Shard {
    /// Points per sample (P).
    pub points_per_sample: usize,
    /// [N, P, 3].
    pub points: Vec<f32>,
    /// [N, P, 3] when the shard stores normals.
    pub normals: Option<Vec<f32>>,
    /// [N].
    pub label: Vec<u8>,
    /// [N].
    pub mu: Vec<f32>,
    /// [N, 4, 4] row-major.
    pub pose: Vec<f32>,
    /// [N].
    pub width: Vec<f32>,
    /// [N].
    pub scene: Vec<u32>,
    /// [N].
    pub view: Vec<u32>,
}

impl Shard {
    /// An empty shard of `points_per_sample`-point crops, with or without normals.
    pub fn new(points_per_sample: usize, normals: bool) -> Shard {
        Shard {
            points_per_sample,
            points: Vec::new(),
            normals: normals.then(Vec::new),
            label: Vec::new(),
            mu: Vec::new(),
            pose: Vec::new(),
            width: Vec::new(),
            scene: Vec::new(),
            view: Vec::new(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.label.len()
    }

    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.label.is_empty()
    }

    /// Samples labelled good (1) and bad (0).
    pub fn class_counts(&self) -> (usize, usize) {
        let good = self.label.iter().filter(|&&l| l == 1).count();
        (good, self.len() - good)
    }

    /// Appends a sample; its point count (and normals) must match the shard's.
    pub fn push(&mut self, s: &Sample) -> Result<()> {
        let p = self.points_per_sample;
        let bad = |m: String| Err(Error::invalid("dataset sample", m));
        if s.points.len() != p {
            return bad(format!("{} points, the shard holds {p}", s.points.len()));
        }
        if s.label > 1 {
            return bad(format!("label {} (must be 0 or 1)", s.label));
        }
        match (&mut self.normals, &s.normals) {
            (Some(dst), Some(n)) if n.len() == p => dst.extend(n.iter().flatten()),
            (None, _) => {}
            (Some(_), _) => return bad(format!("the shard stores normals: need {p}")),
        }
        self.points.extend(s.points.iter().flatten());
        self.label.push(s.label);
        self.mu.push(s.mu);
        self.pose.extend(iso_to_rows(&s.pose).iter().flatten());
        self.width.push(s.width);
        self.scene.push(s.scene);
        self.view.push(s.view);
        Ok(())
    }

    /// Sample `i` (panics when out of range).
    pub fn sample(&self, i: usize) -> Sample {
        let p = self.points_per_sample;
        let pts = |v: &[f32]| -> Vec<[f32; 3]> {
            v[i * p * 3..(i + 1) * p * 3]
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        };
        let m = &self.pose[i * 16..(i + 1) * 16];
        let rows = [0, 1, 2, 3].map(|r| [m[4 * r], m[4 * r + 1], m[4 * r + 2], m[4 * r + 3]]);
        Sample {
            points: pts(&self.points),
            normals: self.normals.as_deref().map(pts),
            label: self.label[i],
            mu: self.mu[i],
            pose: iso_from_rows(&rows).unwrap_or_else(|_| Iso3::identity()),
            width: self.width[i],
            scene: self.scene[i],
            view: self.view[i],
        }
    }

    /// The `.npz` bytes.
    pub fn to_npz(&self) -> Vec<u8> {
        let (n, p) = (self.len(), self.points_per_sample);
        let arr = |shape: Vec<usize>, d: NpyData| NpyArray::new(shape, d).expect("consistent");
        let mut members = vec![
            (
                "points",
                arr(vec![n, p, 3], NpyData::F32(self.points.clone())),
            ),
            ("label", arr(vec![n], NpyData::U8(self.label.clone()))),
            ("mu", arr(vec![n], NpyData::F32(self.mu.clone()))),
            ("pose", arr(vec![n, 4, 4], NpyData::F32(self.pose.clone()))),
            ("width", arr(vec![n], NpyData::F32(self.width.clone()))),
            ("scene", arr(vec![n], NpyData::U32(self.scene.clone()))),
            ("view", arr(vec![n], NpyData::U32(self.view.clone()))),
        ];
        if let Some(nr) = &self.normals {
            members.push(("normals", arr(vec![n, p, 3], NpyData::F32(nr.clone()))));
        }
        let refs: Vec<(&str, &NpyArray)> = members.iter().map(|(k, a)| (*k, a)).collect();
        write_npz(&refs).expect("a shard stays far below 4 GiB")
    }

    /// Parses `.npz` bytes; `path` names the file in errors.
    pub fn from_npz(bytes: &[u8], path: &Path) -> Result<Shard> {
        let bad = |m: String| Error::parse(path, m);
        let members = read_npz(bytes).map_err(bad)?;
        let get = |name: &str| -> Result<&NpyArray> {
            members
                .iter()
                .find(|(k, _)| k == name)
                .map(|(_, a)| a)
                .ok_or_else(|| bad(format!("no `{name}` array")))
        };
        let points = get("points")?;
        if points.shape.len() != 3 || points.shape[2] != 3 {
            return Err(bad(format!(
                "points has shape {:?}, expected [N, P, 3]",
                points.shape
            )));
        }
        let (n, p) = (points.shape[0], points.shape[1]);
        let check = |name: &str, a: &NpyArray, shape: &[usize]| -> Result<()> {
            if a.shape != shape {
                return Err(bad(format!(
                    "{name} has shape {:?}, expected {shape:?}",
                    a.shape
                )));
            }
            Ok(())
        };
        let f32s = |name: &str, shape: &[usize]| -> Result<Vec<f32>> {
            let a = get(name)?;
            check(name, a, shape)?;
            a.as_f32()
                .map(<[f32]>::to_vec)
                .map_err(|m| bad(format!("{name}: {m}")))
        };
        let u32s = |name: &str| -> Result<Vec<u32>> {
            let a = get(name)?;
            check(name, a, &[n])?;
            a.as_u32()
                .map(<[u32]>::to_vec)
                .map_err(|m| bad(format!("{name}: {m}")))
        };
        let label_a = get("label")?;
        check("label", label_a, &[n])?;
        let label = label_a
            .as_u8()
            .map_err(|m| bad(format!("label: {m}")))?
            .to_vec();
        if let Some(i) = label.iter().position(|&l| l > 1) {
            return Err(bad(format!("label[{i}] = {} (must be 0 or 1)", label[i])));
        }
        let normals = match members.iter().any(|(k, _)| k == "normals") {
            true => Some(f32s("normals", &[n, p, 3])?),
            false => None,
        };
        Ok(Shard {
            points_per_sample: p,
            points: f32s("points", &[n, p, 3])?,
            normals,
            label,
            mu: f32s("mu", &[n])?,
            pose: f32s("pose", &[n, 4, 4])?,
            width: f32s("width", &[n])?,
            scene: u32s("scene")?,
            view: u32s("view")?,
        })
    }

    /// Writes the shard to `path` atomically (temporary file, then rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_npz())
    }

    /// Reads a shard file.
    pub fn read(path: &Path) -> Result<Shard> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Shard::from_npz(&bytes, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::npz::write_stored;
    use crate::rng::mutate::mutants;

    /// Seeded corruptions of a shard, of the whole archive (its CRCs catch most) and of single
    /// members re-zipped with valid CRCs (so they reach the array and shape checks): every read
    /// is Ok or an Err naming the file.
    #[test]
    fn mutated_shards_are_errors_naming_the_file() {
        let mut shard = Shard::new(8, true);
        for i in 0..3u32 {
            let pts: Vec<[f32; 3]> = (0..8).map(|k| [k as f32, i as f32, 0.5]).collect();
            shard
                .push(&Sample {
                    normals: Some(vec![[0.0, 0.0, 1.0]; 8]),
                    points: pts,
                    label: (i % 2) as u8,
                    mu: 0.5,
                    pose: Iso3::identity(),
                    width: 0.03,
                    scene: i,
                    view: 0,
                })
                .unwrap();
        }
        let valid = shard.to_npz();
        let path = Path::new("shards/train_00007.npz");
        assert_eq!(Shard::from_npz(&valid, path).unwrap(), shard);
        let members: Vec<(String, Vec<u8>)> = read_npz(&valid)
            .unwrap()
            .into_iter()
            .map(|(name, a)| (format!("{name}.npy"), a.to_bytes()))
            .collect();
        let (mut tried, mut errors) = (0, 0);
        let mut check = |bytes: &[u8]| {
            tried += 1;
            if let Err(e) = Shard::from_npz(bytes, path) {
                errors += 1;
                let e = e.to_string();
                assert!(e.contains("train_00007.npz"), "{e}");
            }
        };
        for m in mutants(&valid, &[], 29, 4_000) {
            check(&m);
        }
        for (k, (_, member)) in members.iter().enumerate() {
            for m in mutants(member, &[(8, 2)], 31 + k as u64, 1_000) {
                let mut zip = members.clone();
                zip[k].1 = m;
                check(&write_stored(&zip).unwrap());
            }
        }
        eprintln!("shard npz: {tried} malformed inputs, {errors} errors, 0 panics");
    }
}
