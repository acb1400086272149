//! Joining the datasets written by `ssgrasp collect --shard I/N` processes (or any datasets of
//! the same settings) into one: shards rewritten under new names with scene ids made unique,
//! manifest counts summed, every scene's split kept.
//!
//! Parts must agree on everything that decides the samples (seed, test fraction, points per
//! sample, normals, shard size and the `config`, except `config.collect.shard`'s index). Parts
//! of a sharded collection must be the distinct shards `0..N` of the same run, each complete
//! (holding exactly its [`shard_quota`]). Merged scenes are numbered by arrangement for
//! collection parts (`k = local id · N + I`), else part by part in the order given.

use super::manifest::{
    ClassCounts, Manifest, SceneEntry, ShardEntry, Split, SplitCounts, MANIFEST,
};
use super::shard::Shard;
use crate::error::{Error, Result};
use crate::outputs::{discard_partial, move_into_place, partial_dir, Owned};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

/// Samples shard `i` of `n` collects out of `total`: ⌊total / n⌋, plus one for the first
/// `total mod n` shards, so the shards together hold exactly `total`.
pub fn shard_quota(total: u64, (i, n): (u64, u64)) -> u64 {
    if n == 0 || i >= n {
        return 0;
    }
    total / n + u64::from(i < total % n)
}

/// Whether two JSON values are equal up to float rounding (relative 1e-9): serde_json's
/// parser may read a float back one ulp off what it wrote.
pub fn json_close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value as V;
    match (a, b) {
        (V::Number(x), V::Number(y)) => match (x.as_f64(), y.as_f64()) {
            (Some(x), Some(y)) => x == y || (x - y).abs() <= 1e-9 * x.abs().max(y.abs()),
            _ => x == y,
        },
        (V::Array(x), V::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(x, y)| json_close(x, y))
        }
        (V::Object(x), V::Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, v)| y.get(k).is_some_and(|w| json_close(v, w)))
        }
        _ => a == b,
    }
}

/// What [`merge`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct MergeSummary {
    /// Parts joined.
    pub parts: usize,
    /// Scenes in the merged dataset.
    pub scenes: usize,
    /// Shard files written.
    pub shards: usize,
    /// Samples per split.
    pub counts: SplitCounts,
}

/// One part, checked.
struct Part {
    dir: PathBuf,
    manifest: Manifest,
    /// `(I, N)` for a collection shard.
    shard: Option<(u64, u64)>,
}

/// The collection shard `(I, N)` and sample total recorded in a manifest's config, if any.
fn collect_shard(m: &Manifest, path: &Path) -> Result<Option<((u64, u64), u64)>> {
    let Some(c) = m.config.get("collect") else {
        return Ok(None);
    };
    let bad = |f: &str| {
        Error::parse(
            path,
            format!("config.collect.{f}: missing or not a non-negative integer"),
        )
    };
    let s = c
        .get("shard")
        .and_then(|v| v.as_array())
        .ok_or_else(|| bad("shard"))?;
    let (i, n) = match s.as_slice() {
        [i, n] => (
            i.as_u64().ok_or_else(|| bad("shard"))?,
            n.as_u64().ok_or_else(|| bad("shard"))?,
        ),
        _ => return Err(bad("shard")),
    };
    let total = c
        .get("samples")
        .and_then(|v| v.as_u64())
        .ok_or_else(|| bad("samples"))?;
    if n == 0 || i >= n {
        return Err(Error::parse(
            path,
            format!("config.collect.shard: {i}/{n} is not a part 0 ≤ I < N"),
        ));
    }
    Ok(Some(((i, n), total)))
}

/// The config without the shard index, for comparing parts.
fn comparable(config: &serde_json::Value) -> serde_json::Value {
    let mut c = config.clone();
    if let Some(s) = c
        .get_mut("collect")
        .and_then(|x| x.get_mut("shard"))
        .and_then(|x| x.as_array_mut())
    {
        if let Some(first) = s.first_mut() {
            *first = serde_json::Value::Null;
        }
    }
    c
}

/// Loads a part and checks it is whole: every shard listed belongs to a finished scene, the
/// counts add up, a collection shard holds its quota.
fn load_part(dir: &Path) -> Result<Part> {
    let manifest = Manifest::load(dir)?;
    let path = dir.join(MANIFEST);
    let ids: HashSet<u32> = manifest.scenes.iter().map(|s| s.id).collect();
    if ids.len() != manifest.scenes.len() {
        return Err(Error::parse(&path, "scene ids repeat"));
    }
    if let Some(s) = manifest.shards.iter().find(|s| !ids.contains(&s.scene)) {
        return Err(Error::invalid(
            format!("{}", dir.display()),
            format!(
                "incomplete: shard {} belongs to scene {}, which the manifest does not list as done (resume the collection to finish it)",
                s.file, s.scene
            ),
        ));
    }
    let mut sum = SplitCounts::default();
    for s in &manifest.shards {
        let c = match s.split {
            Split::Train => &mut sum.train,
            Split::Test => &mut sum.test,
        };
        c.good += s.samples.good;
        c.bad += s.samples.bad;
    }
    if sum != manifest.counts {
        return Err(Error::parse(
            &path,
            format!(
                "counts {:?} are not the sum {:?} of the shards",
                manifest.counts, sum
            ),
        ));
    }
    for sc in &manifest.scenes {
        if sc.split.is_none() {
            return Err(Error::parse(&path, format!("scene {} has no split", sc.id)));
        }
    }
    let shard = match collect_shard(&manifest, &path)? {
        Some((shard, total)) => {
            let want = shard_quota(total, shard);
            let have = manifest.counts.train.total() + manifest.counts.test.total();
            if have != want {
                return Err(Error::invalid(
                    format!("{}", dir.display()),
                    format!(
                        "incomplete: shard {}/{} holds {have} of its {want} samples (resume its collection)",
                        shard.0, shard.1
                    ),
                ));
            }
            Some(shard)
        }
        None => None,
    };
    Ok(Part {
        dir: dir.to_path_buf(),
        manifest,
        shard,
    })
}

/// Checks the parts agree and form one run: same settings, distinct shards `0..N`, no scene in
/// two parts.
fn check_parts(parts: &[Part]) -> Result<()> {
    let first = &parts[0];
    let name = |p: &Part| p.dir.display().to_string();
    for p in &parts[1..] {
        let (a, b) = (&first.manifest, &p.manifest);
        let field = if a.seed != b.seed {
            Some(format!("seed {} vs {}", a.seed, b.seed))
        } else if a.test_fraction != b.test_fraction {
            Some(format!(
                "test_fraction {} vs {}",
                a.test_fraction, b.test_fraction
            ))
        } else if a.points_per_sample != b.points_per_sample {
            Some(format!(
                "points_per_sample {} vs {}",
                a.points_per_sample, b.points_per_sample
            ))
        } else if a.normals != b.normals {
            Some(format!("normals {} vs {}", a.normals, b.normals))
        } else if a.shard_size != b.shard_size {
            Some(format!("shard_size {} vs {}", a.shard_size, b.shard_size))
        } else if !json_close(&comparable(&a.config), &comparable(&b.config)) {
            Some("config (labelling or collection settings)".to_string())
        } else {
            None
        };
        if let Some(f) = field {
            return Err(Error::invalid(
                "merge",
                format!(
                    "{} and {} differ in {f}; only parts of one run can be merged",
                    name(first),
                    name(p)
                ),
            ));
        }
    }
    // Collection shards: all or none, the same N, each index once, all of 0..N.
    let shards: Vec<Option<(u64, u64)>> = parts.iter().map(|p| p.shard).collect();
    if shards.iter().any(|s| s.is_some()) {
        let mut seen: BTreeMap<u64, &Part> = BTreeMap::new();
        let mut n_all = None;
        for p in parts {
            let Some((i, n)) = p.shard else {
                return Err(Error::invalid(
                    "merge",
                    format!("{} is not a collection shard but other parts are", name(p)),
                ));
            };
            if n_all.is_some_and(|m| m != n) {
                return Err(Error::invalid(
                    "merge",
                    format!(
                        "{} is shard {i}/{n} but other parts are of {} shards",
                        name(p),
                        n_all.unwrap_or(0)
                    ),
                ));
            }
            n_all = Some(n);
            if let Some(q) = seen.insert(i, p) {
                return Err(Error::invalid(
                    "merge",
                    format!(
                        "{} and {} are both shard {i}/{n}: the parts overlap",
                        name(q),
                        name(p)
                    ),
                ));
            }
        }
        let n = n_all.unwrap_or(0);
        let missing: Vec<String> = (0..n)
            .filter(|i| !seen.contains_key(i))
            .map(|i| format!("{i}/{n}"))
            .collect();
        if !missing.is_empty() {
            return Err(Error::invalid(
                "merge",
                format!(
                    "shard(s) {} missing: a merged run needs all {n} parts",
                    missing.join(", ")
                ),
            ));
        }
    }
    // The same scene (by what it was labelled from) in two parts.
    let mut sources: HashMap<(&str, &str), &Part> = HashMap::new();
    for p in parts {
        for s in &p.manifest.scenes {
            if let Some(q) = sources.insert((&s.recon, &s.captures), p) {
                return Err(Error::invalid(
                    "merge",
                    format!(
                        "scene `{}` is in both {} and {}: the parts overlap",
                        s.recon,
                        name(q),
                        name(p)
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Merges dataset directories `parts` into a new dataset in `out` (which must not hold one).
pub fn merge(out: &Path, parts: &[PathBuf]) -> Result<MergeSummary> {
    if parts.is_empty() {
        return Err(Error::invalid("merge", "no parts given"));
    }
    if out.join(MANIFEST).exists() {
        return Err(Error::invalid(
            "merge",
            format!(
                "{} already holds a dataset; choose another --out",
                out.display()
            ),
        ));
    }
    let mut canon: HashMap<PathBuf, &PathBuf> = HashMap::new();
    for p in parts {
        let c = std::fs::canonicalize(p).map_err(|e| Error::io(p, e))?;
        if let Some(q) = canon.insert(c, p) {
            return Err(Error::invalid(
                "merge",
                format!(
                    "{} and {} are the same directory: the parts overlap",
                    q.display(),
                    p.display()
                ),
            ));
        }
    }
    if let Ok(o) = std::fs::canonicalize(out) {
        if canon.contains_key(&o) {
            return Err(Error::invalid(
                "merge",
                format!("--out {} is one of the parts", out.display()),
            ));
        }
    }
    let parts: Vec<Part> = parts.iter().map(|p| load_part(p)).collect::<Result<_>>()?;
    check_parts(&parts)?;
    // Scene order: by arrangement for collection shards, else part by part.
    let mut order: Vec<(u64, usize, usize)> = Vec::new(); // (key, part, scene index)
    for (pi, p) in parts.iter().enumerate() {
        for (si, s) in p.manifest.scenes.iter().enumerate() {
            let key = match p.shard {
                Some((i, n)) => s.id as u64 * n + i,
                None => ((pi as u64) << 32) | s.id as u64,
            };
            order.push((key, pi, si));
        }
    }
    order.sort_unstable();
    let first = &parts[0].manifest;
    let mut config = first.config.clone();
    if let Some(c) = config.get_mut("collect").and_then(|c| c.as_object_mut()) {
        let n = parts[0].shard.map_or(1, |s| s.1);
        c.insert("shard".into(), serde_json::json!([0, 1]));
        c.insert("merged_from_shards".into(), serde_json::json!(n));
    }
    let mut m = Manifest::new(
        first.seed,
        first.test_fraction,
        first.points_per_sample,
        first.normals,
        first.shard_size,
        config,
    );
    // Written into a partial folder beside `out` and moved in whole: a killed merge leaves no
    // shards in `out`, and a rerun removes the partial folder the killed one left.
    let tmp = partial_dir(out, "")?;
    let written = write_merged(&tmp, &parts, &order, &mut m)
        .and_then(|()| move_into_place(&tmp, out, &MERGED));
    if written.is_err() {
        discard_partial(&tmp);
    }
    written?;
    Ok(MergeSummary {
        parts: parts.len(),
        scenes: m.scenes.len(),
        shards: m.shards.len(),
        counts: m.counts,
    })
}

/// What a merge writes into its output folder.
const MERGED: Owned = Owned {
    marker: MANIFEST,
    what: "a dataset",
    entries: &[MANIFEST, "train_*.npz", "test_*.npz"],
};

/// Writes the merged shards, in `order`, and then the manifest `m` into `out`.
fn write_merged(
    out: &Path,
    parts: &[Part],
    order: &[(u64, usize, usize)],
    m: &mut Manifest,
) -> Result<()> {
    let mut per_split: HashMap<Split, usize> = HashMap::new();
    for (new_id, &(_, pi, si)) in order.iter().enumerate() {
        let p = &parts[pi];
        let scene: &SceneEntry = &p.manifest.scenes[si];
        let new_id =
            u32::try_from(new_id).map_err(|_| Error::invalid("merge", "more than 2³² scenes"))?;
        let split = scene.split.expect("checked");
        for e in p.manifest.shards.iter().filter(|e| e.scene == scene.id) {
            let src = p.dir.join(&e.file);
            let mut shard = Shard::read(&src)?;
            let (good, bad) = shard.class_counts();
            if (good as u64, bad as u64) != (e.samples.good, e.samples.bad) {
                return Err(Error::parse(
                    &src,
                    format!(
                        "{good} good / {bad} bad samples, the manifest lists {} / {}",
                        e.samples.good, e.samples.bad
                    ),
                ));
            }
            if let Some(i) = shard.scene.iter().position(|&s| s != scene.id) {
                return Err(Error::parse(
                    &src,
                    format!(
                        "scene[{i}] = {}, the manifest says {}",
                        shard.scene[i], scene.id
                    ),
                ));
            }
            if e.split != split {
                return Err(Error::parse(
                    p.dir.join(MANIFEST),
                    format!(
                        "shard {} is {:?} but its scene {} is {:?}",
                        e.file, e.split, scene.id, split
                    ),
                ));
            }
            shard.scene.iter_mut().for_each(|s| *s = new_id);
            let k = per_split.entry(split).or_insert(0);
            let file = format!("{}_{:05}.npz", split.name(), *k);
            *k += 1;
            shard.write(&out.join(&file))?;
            m.shards.push(ShardEntry {
                file,
                split,
                scene: new_id,
                samples: e.samples,
            });
            let c: &mut ClassCounts = match split {
                Split::Train => &mut m.counts.train,
                Split::Test => &mut m.counts.test,
            };
            c.good += e.samples.good;
            c.bad += e.samples.bad;
        }
        let mut entry = scene.clone();
        entry.id = new_id;
        m.scenes.push(entry);
    }
    m.write(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quotas_add_up_to_the_total() {
        for total in [0u64, 1, 7, 600, 1001] {
            for n in 1..6u64 {
                let q: Vec<u64> = (0..n).map(|i| shard_quota(total, (i, n))).collect();
                assert_eq!(q.iter().sum::<u64>(), total, "{total} over {n}");
                assert!(q.iter().max().unwrap() - q.iter().min().unwrap() <= 1);
            }
        }
        assert_eq!(shard_quota(10, (2, 2)), 0);
    }

    #[test]
    fn comparable_ignores_only_the_shard_index() {
        let a = serde_json::json!({"x": 1, "collect": {"shard": [0, 2], "samples": 10}});
        let b = serde_json::json!({"x": 1, "collect": {"shard": [1, 2], "samples": 10}});
        let c = serde_json::json!({"x": 1, "collect": {"shard": [1, 3], "samples": 10}});
        assert_eq!(comparable(&a), comparable(&b));
        assert_ne!(comparable(&a), comparable(&c));
        let x = serde_json::json!({"h": 0.014999999664723871f64, "v": [1, 2]});
        let y = serde_json::json!({"h": 0.014999999664723873f64, "v": [1, 2]});
        let z = serde_json::json!({"h": 0.015000001f64, "v": [1, 2]});
        assert!(json_close(&x, &y));
        assert!(!json_close(&x, &z));
    }
}
