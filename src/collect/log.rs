//! `collect_log.jsonl`: the per-arrangement and per-push records of a dataset, appended line
//! by line and kept across resumes, and the report built from them.

use super::records::*;
use super::resume::*;
use super::run::*;
use crate::dataset::Manifest;
use crate::error::{write_atomic, Error, Result};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `collect_log.jsonl`: records of the scenes in the manifest, appended line by line.
pub(crate) struct Log {
    path: PathBuf,
    arrangements: BTreeMap<u32, ArrangementRecord>,
    pushes: BTreeMap<u64, PushRecord>,
}

impl Log {
    /// Opens the log; on a resume keeps the records of the `scenes` scenes in the manifest
    /// (dropping a torn last line), on a fresh run starts it empty.
    pub(crate) fn open(dir: &Path, resume: bool, scenes: u64, shard: (u64, u64)) -> Result<Log> {
        let path = dir.join(LOG);
        let mut log = Log {
            path: path.clone(),
            arrangements: BTreeMap::new(),
            pushes: BTreeMap::new(),
        };
        if resume && path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
            for line in text.lines() {
                let Ok(l) = serde_json::from_str::<LogLine>(line) else {
                    break; // a line torn by a kill: it and anything after are dropped
                };
                match l {
                    LogLine::Arrangement(a) if (a.scene as u64) < scenes => {
                        log.arrangements.insert(a.scene, a);
                    }
                    // Kept when the arrangement the push made is in the dataset.
                    LogLine::Push(p)
                        if (p.k + 1) % shard.1 == shard.0 && (p.k + 1) / shard.1 < scenes =>
                    {
                        log.pushes.insert(p.k, p);
                    }
                    _ => {}
                }
            }
        }
        let mut text = String::new();
        for a in log.arrangements.values() {
            text += &serde_json::to_string(&LogLine::Arrangement(a.clone())).expect("serialises");
            text.push('\n');
        }
        for p in log.pushes.values() {
            text += &serde_json::to_string(&LogLine::Push(p.clone())).expect("serialises");
            text.push('\n');
        }
        write_atomic(&path, text.as_bytes())?;
        Ok(log)
    }

    pub(crate) fn has_push(&self, k: u64) -> bool {
        self.pushes.contains_key(&k)
    }

    pub(crate) fn append(&mut self, line: &LogLine) -> Result<()> {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(|e| Error::io(&self.path, e))?;
        let mut s = serde_json::to_string(line).expect("log lines serialise");
        s.push('\n');
        f.write_all(s.as_bytes())
            .and_then(|_| f.sync_data())
            .map_err(|e| Error::io(&self.path, e))?;
        match line {
            LogLine::Arrangement(a) => {
                self.arrangements.insert(a.scene, a.clone());
            }
            LogLine::Push(p) => {
                self.pushes.insert(p.k, p.clone());
            }
        }
        Ok(())
    }
}

/// The report from the final manifest and the log.
pub(crate) fn build_report(
    m: &Manifest,
    log: &Log,
    shard: (u64, u64),
    quota: u64,
) -> CollectReport {
    let mut r = CollectReport {
        shard: [shard.0, shard.1],
        target_samples: quota,
        arrangements: m.scenes.len() as u64,
        samples: total(m),
        good: m.counts.train.good + m.counts.test.good,
        bad: m.counts.train.bad + m.counts.test.bad,
        ..Default::default()
    };
    for s in &m.scenes {
        let Some(a) = log.arrangements.get(&s.id) else {
            r.unrecorded_arrangements += 1;
            continue;
        };
        let n = s.samples.total() as usize;
        for (t, l) in a.targets.iter().zip(&a.labels).take(n) {
            let key = match a.names.get(&(*t as u32)) {
                Some(name) if *t >= 0 => format!("{t:02} {name}"),
                _ => "none".to_string(),
            };
            let c = r.per_object.entry(key).or_default();
            if *l == 1 {
                c.good += 1;
            } else {
                c.bad += 1;
            }
        }
        r.label_agreement.push(a.agreement);
        r.acc_match_2mm.push(a.acc_match_2mm);
        r.seconds.add(&a.seconds);
        r.per_arrangement.push(ArrangementSummary {
            scene: s.id,
            k: a.k,
            episode: a.episode,
            step: a.step,
            samples: s.samples,
            agreement: a.agreement,
            acc_match_2mm: a.acc_match_2mm,
            objects_on_table: a.objects_on_table,
            clusters: a.clusters,
        });
    }
    for p in log.pushes.values() {
        if p.changed {
            r.pushes_changed += 1;
        } else {
            r.pushes_unchanged += 1;
        }
        r.pushes_failed += u64::from(p.push.is_some() && !p.executed);
        r.seconds.push += p.seconds;
    }
    let n = r.pushes_changed + r.pushes_unchanged;
    r.push_changed_share = (n > 0).then(|| r.pushes_changed as f64 / n as f64);
    let mean = |v: &[Option<f64>]| {
        let x: Vec<f64> = v.iter().flatten().copied().collect();
        (!x.is_empty()).then(|| x.iter().sum::<f64>() / x.len() as f64)
    };
    r.label_agreement_mean = mean(&r.label_agreement);
    r.acc_match_2mm_mean = mean(&r.acc_match_2mm);
    r
}
