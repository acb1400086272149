//! The dataset directory of a collection: opening or resuming it, dropping a half-written
//! scene, cutting to exactly N samples.

use crate::dataset::merge::json_close;
use crate::dataset::{ClassCounts, DatasetWriter, Manifest, Shard, MANIFEST};
use crate::error::{Error, Result};
use crate::grasp::pipeline::LabelConfig;
use std::collections::HashSet;
use std::path::Path;

/// Opens the dataset in `out`: a new one holding `config`, or (with `resume`) the one there,
/// whose manifest must hold the same `config`; its half-written last scene is dropped.
pub(crate) fn open_dataset(
    out: &Path,
    config: serde_json::Value,
    seed: u64,
    label: &LabelConfig,
    resume: bool,
) -> Result<DatasetWriter> {
    if !out.join(MANIFEST).exists() {
        let m = Manifest::new(seed, 0.2, label.crop.points, false, 1024, config);
        return DatasetWriter::create(out, m);
    }
    if !resume {
        return Err(Error::invalid(
            "collect",
            format!(
                "{} already holds a dataset; resume it or choose another directory",
                out.display()
            ),
        ));
    }
    let m = Manifest::load(out)?;
    if !json_close(&m.config, &config) {
        return Err(Error::parse(
            out.join(MANIFEST),
            format!(
                "config differs from this run's in {}; resume with the arguments it was started with",
                differing_keys(&m.config, &config).join(", ")
            ),
        ));
    }
    drop_incomplete_scene(out)?;
    DatasetWriter::append(out)
}

/// What a collection found in its dataset folder before it started, so that a run failing
/// before it wrote any sample can leave the folder as it was.
pub(crate) struct Before {
    dir: bool,
    manifest: bool,
}

impl Before {
    /// The state of `out` now.
    pub(crate) fn of(out: &Path) -> Before {
        Before {
            dir: out.exists(),
            manifest: out.join(MANIFEST).exists(),
        }
    }

    /// After a failed run: a new dataset that got no shard is removed (its manifest, log and
    /// temporary files; the folder too when the run made it and nothing else is there) and `e`
    /// returned as it is; a dataset holding samples stays, resumable, and the error says so.
    pub(crate) fn failed(&self, out: &Path, e: Error) -> Error {
        if self.manifest {
            return e;
        }
        let Ok(m) = Manifest::load(out) else {
            return e;
        };
        if !m.shards.is_empty() {
            return Error::invalid(
                "collection",
                format!(
                    "{e} ({} samples written so far stay in {}; `--resume` continues them)",
                    total(&m),
                    out.display()
                ),
            );
        }
        let cleaned = remove_strays(out).and_then(|()| {
            for f in [super::run::LOG, MANIFEST] {
                remove_if_exists(&out.join(f))?;
            }
            Ok(())
        });
        if cleaned.is_ok() && !self.dir {
            // Only an empty folder goes: `remove_dir` refuses any other.
            let _ = std::fs::remove_dir(out);
        }
        e
    }
}

pub(crate) fn total(m: &Manifest) -> u64 {
    m.counts.train.total() + m.counts.test.total()
}

/// Names of the top-level (and `collect.*`) keys whose values differ.
pub(crate) fn differing_keys(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    let mut out = Vec::new();
    let (Some(ao), Some(bo)) = (a.as_object(), b.as_object()) else {
        return vec!["config".into()];
    };
    let keys: std::collections::BTreeSet<&String> = ao.keys().chain(bo.keys()).collect();
    for key in keys {
        match (ao.get(key), bo.get(key)) {
            (Some(x), Some(y)) if json_close(x, y) => {}
            (Some(x), Some(y)) if key == "collect" && x.is_object() && y.is_object() => {
                out.extend(
                    differing_keys(x, y)
                        .into_iter()
                        .map(|k| format!("collect.{k}")),
                );
            }
            _ => out.push(key.clone()),
        }
    }
    out
}

/// Removes the shards of a scene whose manifest entry was never written (a kill between the
/// scene's last shard and its entry), so a resume redoes that scene under the same id.
pub(crate) fn drop_incomplete_scene(dir: &Path) -> Result<()> {
    let mut m = Manifest::load(dir)?;
    let ids: HashSet<u32> = m.scenes.iter().map(|s| s.id).collect();
    let (keep, drop): (Vec<_>, Vec<_>) = m.shards.drain(..).partition(|s| ids.contains(&s.scene));
    m.shards = keep;
    if drop.is_empty() {
        return Ok(());
    }
    for s in &drop {
        let c = match s.split {
            crate::dataset::Split::Train => &mut m.counts.train,
            crate::dataset::Split::Test => &mut m.counts.test,
        };
        c.good -= s.samples.good.min(c.good);
        c.bad -= s.samples.bad.min(c.bad);
    }
    m.write(dir)?;
    for s in &drop {
        remove_if_exists(&dir.join(&s.file))?;
    }
    Ok(())
}

pub(crate) fn remove_if_exists(p: &Path) -> Result<()> {
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(p, e)),
        _ => Ok(()),
    }
}

/// Cuts the last samples (from the end of the last shards) so the dataset holds exactly `n`;
/// idempotent, so a kill part-way is repaired by running it again: every shard's new length
/// follows from the manifest alone.
pub(crate) fn cut_to(dir: &Path, n: u64) -> Result<()> {
    let mut m = Manifest::load(dir)?;
    let mut excess = total(&m).saturating_sub(n);
    if excess == 0 {
        return Ok(());
    }
    let mut i = m.shards.len();
    while excess > 0 && i > 0 {
        i -= 1;
        let e = m.shards[i].clone();
        let have = e.samples.total();
        let keep = have.saturating_sub(excess);
        excess -= have - keep;
        let path = dir.join(&e.file);
        let new = if keep == 0 {
            remove_if_exists(&path)?;
            m.shards.remove(i);
            ClassCounts::default()
        } else {
            let shard = Shard::read(&path)?;
            if (shard.len() as u64) < keep {
                return Err(Error::parse(
                    &path,
                    format!(
                        "{} samples, the manifest lists {have}; the dataset is damaged",
                        shard.len()
                    ),
                ));
            }
            let cut = prefix(&shard, keep as usize);
            if shard.len() as u64 > keep {
                cut.write(&path)?;
            }
            let (good, bad) = cut.class_counts();
            let c = ClassCounts {
                good: good as u64,
                bad: bad as u64,
            };
            m.shards[i].samples = c;
            c
        };
        let removed = ClassCounts {
            good: e.samples.good - new.good.min(e.samples.good),
            bad: e.samples.bad - new.bad.min(e.samples.bad),
        };
        let split = match e.split {
            crate::dataset::Split::Train => &mut m.counts.train,
            crate::dataset::Split::Test => &mut m.counts.test,
        };
        split.good -= removed.good.min(split.good);
        split.bad -= removed.bad.min(split.bad);
        if let Some(s) = m.scenes.iter_mut().find(|s| s.id == e.scene) {
            s.samples.good -= removed.good.min(s.samples.good);
            s.samples.bad -= removed.bad.min(s.samples.bad);
        }
    }
    m.write(dir)
}

/// The first `n` samples of a shard.
pub(crate) fn prefix(s: &Shard, n: usize) -> Shard {
    let p = s.points_per_sample;
    Shard {
        points_per_sample: p,
        points: s.points[..n * p * 3].to_vec(),
        normals: s.normals.as_ref().map(|v| v[..n * p * 3].to_vec()),
        label: s.label[..n].to_vec(),
        mu: s.mu[..n].to_vec(),
        pose: s.pose[..n * 16].to_vec(),
        width: s.width[..n].to_vec(),
        scene: s.scene[..n].to_vec(),
        view: s.view[..n].to_vec(),
    }
}

/// Removes what the dataset writer wrote and the manifest no longer lists: shards numbered past
/// the listed ones of their split (written just before a kill, then cut or never reached again)
/// and temporary files of interrupted writes. Anything else in the folder stays.
pub(crate) fn remove_strays(dir: &Path) -> Result<()> {
    let m = Manifest::load(dir)?;
    let listed = |split: &str| m.shards.iter().filter(|s| s.split.name() == split).count();
    let ours = |name: &str| {
        ["train", "test"].iter().any(|split| {
            name.strip_prefix(&format!("{split}_"))
                .and_then(|r| r.strip_suffix(".npz"))
                .filter(|k| k.len() == 5)
                .and_then(|k| k.parse::<usize>().ok())
                .is_some_and(|k| k >= listed(split))
        })
    };
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let tmp = name
            .strip_prefix('.')
            .and_then(|n| n.split_once(".tmp"))
            .is_some_and(|(n, _)| ours(n) || n == MANIFEST);
        if ours(&name) || tmp {
            remove_if_exists(&e.path())?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{Sample, SceneEntry};
    use crate::math::Iso3;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("ssgrasp-before-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// A new dataset in `out` (as a run opens it) with `samples` samples in one scene.
    fn started(out: &Path, samples: u32) {
        let label = LabelConfig::default();
        let mut w = open_dataset(out, serde_json::json!({}), 1, &label, false).unwrap();
        std::fs::write(out.join(super::super::run::LOG), "").unwrap();
        if samples > 0 {
            let (id, _) = w.begin_scene(None).unwrap();
            for i in 0..samples {
                w.push(&Sample {
                    points: vec![[0.0; 3]; label.crop.points],
                    normals: None,
                    label: (i % 2) as u8,
                    mu: 0.5,
                    pose: Iso3::identity(),
                    width: 0.03,
                    scene: id,
                    view: 0,
                })
                .unwrap();
            }
            w.end_scene(SceneEntry::default()).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn a_run_failing_before_any_sample_leaves_nothing_and_one_after_stays_resumable() {
        let e = || Error::invalid("collection", "the cell failed");
        // A new folder with no sample: gone.
        let out = tmp("new");
        let before = Before::of(&out);
        started(&out, 0);
        assert_eq!(before.failed(&out, e()).to_string(), e().to_string());
        assert!(!out.exists());
        // An existing folder with a file of someone else's: only the run's files go.
        let out = tmp("other");
        std::fs::create_dir_all(&out).unwrap();
        let before = Before::of(&out);
        started(&out, 0);
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        before.failed(&out, e());
        let left: Vec<_> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, vec![std::ffi::OsString::from("notes.txt")]);
        // Samples written: the dataset stays, and the error says how to go on.
        let out2 = tmp("samples");
        let before = Before::of(&out2);
        started(&out2, 4);
        let msg = before.failed(&out2, e()).to_string();
        assert!(
            msg.contains("the cell failed")
                && msg.contains("4 samples")
                && msg.contains("--resume"),
            "{msg}"
        );
        assert_eq!(total(&Manifest::load(&out2).unwrap()), 4);
        // A resumed dataset is never removed.
        let before = Before::of(&out2);
        assert_eq!(before.failed(&out2, e()).to_string(), e().to_string());
        assert!(out2.join(MANIFEST).exists());
        for d in [out, out2] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}
