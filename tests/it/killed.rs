//! `kill -9` (SIGKILL) at five points chosen from each run's own progress — its progress lines
//! or the files it has written so far, never a fixed delay — for `collect`, `merge`,
//! `train --resume` and `table`. Each kill is checked to have cut a partial run (killed by the
//! signal, its final output not there yet); each chain of kills and reruns ends where an
//! uninterrupted run of the same arguments ends. `table`'s chain is in `killed_table.rs`.

use ssgrasp::dataset::merge::json_close;
use std::io::Read;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

pub(crate) fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-killed-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub(crate) fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// How a run ended: killed by us, or on its own (`ok`: exit status 0), with its stderr.
#[derive(Debug)]
pub(crate) struct Ended {
    pub killed: bool,
    pub ok: bool,
    pub text: String,
}

/// Runs `ssgrasp args`, reading its stderr as it comes (lines end at `\n` or `\r`: progress
/// bars redraw with `\r`), and kills it (SIGKILL) right after the first line for which `at`
/// holds. A run that ends before any line matches is not killed.
pub(crate) fn run_until(args: &[String], at: &mut dyn FnMut(&str) -> bool) -> Ended {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = child.stderr.take().unwrap();
    let (mut text, mut line, mut byte) = (String::new(), Vec::new(), [0u8; 1]);
    let mut hit = false;
    while err.read(&mut byte).unwrap_or(0) == 1 {
        if byte[0] != b'\n' && byte[0] != b'\r' {
            line.push(byte[0]);
            continue;
        }
        let l = String::from_utf8_lossy(&line).into_owned();
        text.push_str(&l);
        text.push('\n');
        line.clear();
        if at(&l) {
            hit = true;
            let _ = child.kill(); // SIGKILL on unix
            break;
        }
    }
    let status = child.wait().unwrap();
    if !hit {
        text.push_str(&String::from_utf8_lossy(&line));
    }
    let killed = status.signal() == Some(9);
    assert!(
        hit == killed,
        "ssgrasp {args:?}: matched a line {hit}, {status:?} (a run that had already ended \
         cannot have been cut):\n{text}"
    );
    Ended {
        killed,
        ok: status.success(),
        text,
    }
}

/// Runs `ssgrasp args`, polling `at` while it runs, and kills it (SIGKILL) as soon as `at`
/// holds; `at` is given the child's pid.
pub(crate) fn run_polling(args: &[String], at: &dyn Fn(u32) -> bool) -> Ended {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut hit = false;
    while child.try_wait().unwrap().is_none() {
        if at(pid) {
            hit = true;
            let _ = child.kill();
            break;
        }
        // A poll interval, not a kill point: the kill follows the run's own files.
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let status = child.wait().unwrap();
    let mut text = String::new();
    let _ = child.stderr.take().unwrap().read_to_string(&mut text);
    let killed = status.signal() == Some(9);
    assert_eq!(hit, killed, "ssgrasp {args:?}: {status:?}\n{text}");
    Ended {
        killed,
        ok: status.success(),
        text,
    }
}

/// Every file under `dir` (relative paths, sorted), hidden ones included.
pub(crate) fn files(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut v = vec![];
    walk(dir, dir, &mut v);
    v.sort();
    v
}

/// Entries beside `dir` whose names start with `.NAME.` (locks, partial folders).
pub(crate) fn litter_beside(dir: &Path) -> Vec<String> {
    let prefix = format!(".{}.", dir.file_name().unwrap().to_string_lossy());
    std::fs::read_dir(dir.parent().unwrap())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn collect_args(out: &Path) -> Vec<String> {
    let mut a = strings(&[
        "collect",
        "--samples",
        "600",
        "--views",
        "6",
        "--set",
        "label.grasps=20",
        "--set",
        "label.max_views=4",
        "--pushes",
        "2",
        "--seed",
        "4",
        "--out",
    ]);
    a.push(out.display().to_string());
    a
}

/// The sample count of a collection progress line (`[   245/600 samples] …`).
fn samples_in(line: &str) -> Option<u64> {
    line.trim_start()
        .strip_prefix('[')?
        .split('/')
        .next()?
        .trim()
        .parse()
        .ok()
}

fn manifest_total(dir: &Path) -> u64 {
    let m = ssgrasp::dataset::Manifest::load(dir).unwrap();
    m.counts.train.total() + m.counts.test.total()
}

/// `collect`: killed after the first arrangement's progress line, and then in each resumed run
/// at the first progress line past 150, 300, 400 and 500 of 600 samples; the last resume ends
/// with the uninterrupted run's shards (byte for byte) and manifest.
#[test]
fn collect_killed_at_five_points_resumes_to_the_same_dataset() {
    let (a, b) = (tmp("collect-a"), tmp("collect-b"));
    let st = Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(collect_args(&a))
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let mut resume = false;
    let mut last = 0;
    for point in [1, 150, 300, 400, 500] {
        let mut args = collect_args(&b);
        if resume {
            args.push("--resume".into());
        }
        let end = run_until(&args, &mut |l| samples_in(l).is_some_and(|n| n >= point));
        assert!(end.killed, "not killed at {point} samples:\n{}", end.text);
        // Partial: no report yet, fewer samples than asked, more than before.
        assert!(!b.join("collect_report.json").exists(), "{}", end.text);
        let n = manifest_total(&b);
        assert!(
            n < 600 && n >= last,
            "killed at ≥ {point}: {n} samples on disk"
        );
        last = n;
        resume = true;
    }
    let mut args = collect_args(&b);
    args.push("--resume".into());
    let end = run_until(&args, &mut |_| false);
    assert!(end.ok, "{}", end.text);
    assert_eq!(manifest_total(&b), 600);
    let (ma, mb) = (
        json(&a.join("manifest.json")),
        json(&b.join("manifest.json")),
    );
    assert!(json_close(&ma, &mb), "resumed manifest differs");
    let shards = |d: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        files(d)
            .into_iter()
            .filter(|p| p.extension().is_some_and(|x| x == "npz"))
            .map(|p| (p.clone(), std::fs::read(d.join(&p)).unwrap()))
            .collect()
    };
    assert_eq!(shards(&a), shards(&b), "resumed shards differ");
    let (ra, rb) = (
        json(&a.join("collect_report.json")),
        json(&b.join("collect_report.json")),
    );
    // Every kill followed a progress line, which comes after the arrangement's log line: the
    // resumed log covers the whole dataset (it missed every earlier arrangement before the
    // fix in collect/records.rs), in another order (a resume rewrites it).
    assert_eq!(rb["unrecorded_arrangements"], 0, "{rb}");
    assert!(json_close(&untimed(&ra), &untimed(&rb)), "{ra}\n{rb}");
    assert_eq!(log_lines(&a), log_lines(&b), "collect_log.jsonl");
    assert!(litter_beside(&b).is_empty(), "{:?}", litter_beside(&b));
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

/// A collection log's lines without timings, sorted.
pub(crate) fn log_lines(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("collect_log.jsonl")).unwrap();
    let mut v: Vec<String> = text
        .lines()
        .map(|l| untimed(&serde_json::from_str(l).unwrap()).to_string())
        .collect();
    v.sort();
    v
}

/// Two dataset parts of 32 scenes each (one shard of 16 crops per scene), written through the
/// library: the merge then writes 64 shards, enough to be killed between any two.
fn merge_parts(root: &Path) -> Vec<PathBuf> {
    use ssgrasp::dataset::{DatasetWriter, Manifest, Sample, SceneEntry};
    let mut rng = ssgrasp::rng::Rng::new(19);
    (0..2)
        .map(|p| {
            let dir = root.join(format!("part{p}"));
            let m = Manifest::new(
                3,
                0.25,
                1024,
                false,
                1024,
                serde_json::json!({"fixture": 1}),
            );
            let mut w = DatasetWriter::create(&dir, m).unwrap();
            for s in 0..32 {
                let (id, _) = w.begin_scene(None).unwrap();
                for v in 0..16u32 {
                    let points = (0..1024)
                        .map(|_| [rng.f32(), rng.f32(), rng.f32()])
                        .collect();
                    w.push(&Sample {
                        points,
                        normals: None,
                        label: (v % 2) as u8,
                        mu: 0.3 + v as f32 * 0.05,
                        pose: ssgrasp::math::Iso3::translation(0.5, 0.0, rng.f32()),
                        width: 0.03,
                        scene: id,
                        view: v,
                    })
                    .unwrap();
                }
                w.end_scene(SceneEntry {
                    recon: format!("part{p}/scene{s}/recon"),
                    captures: format!("part{p}/scene{s}/captures"),
                    ..SceneEntry::default()
                })
                .unwrap();
            }
            w.finish().unwrap();
            dir
        })
        .collect()
}

/// `merge`: killed once the run has written 1, 12, 24, 36 and 48 of its 64 shards (counted in
/// its partial folder); each rerun starts over and the last one ends with the uninterrupted
/// merge's files byte for byte, and nothing of the killed runs left in or beside the output.
#[test]
fn merge_killed_at_five_points_reruns_to_the_same_dataset() {
    let root = tmp("merge");
    let parts = merge_parts(&root);
    let args = |out: &Path| {
        let mut a = strings(&["merge", "--out"]);
        a.push(out.display().to_string());
        a.extend(parts.iter().map(|p| p.display().to_string()));
        a
    };
    let (a, b) = (root.join("a"), root.join("b"));
    let end = run_until(&args(&a), &mut |_| false);
    assert!(end.ok, "{}", end.text);
    assert_eq!(
        files(&a)
            .iter()
            .filter(|p| p.extension().is_some_and(|x| x == "npz"))
            .count(),
        64
    );
    for point in [1, 12, 24, 36, 48] {
        let written = |pid: u32| {
            let partial = root.join(format!(".b.partial-{pid}"));
            std::fs::read_dir(partial).map_or(0, |d| {
                d.flatten()
                    .filter(|e| e.file_name().to_string_lossy().ends_with(".npz"))
                    .count()
            }) >= point
        };
        let end = run_polling(&args(&b), &written);
        assert!(end.killed, "not killed at {point} shards: {}", end.text);
        // Partial: no dataset in the output (shards are moved in only when all are written).
        assert!(!b.join("manifest.json").exists());
        assert!(!b.exists() || files(&b).is_empty(), "{:?}", files(&b));
    }
    let end = run_until(&args(&b), &mut |_| false);
    assert!(end.ok, "{}", end.text);
    assert_eq!(files(&a), files(&b));
    for f in files(&a) {
        assert!(
            std::fs::read(a.join(&f)).unwrap() == std::fs::read(b.join(&f)).unwrap(),
            "{} differs from the uninterrupted merge's",
            f.display()
        );
    }
    assert!(litter_beside(&b).is_empty(), "{:?}", litter_beside(&b));
    let _ = std::fs::remove_dir_all(&root);
}

/// The epoch a training progress line is about, and whether it is the epoch's summary line
/// (`epoch   3: train loss …`) rather than a step of the bar (`epoch   3/6 [###---] …`).
fn epoch_in(line: &str) -> Option<(usize, bool)> {
    let rest = line.trim_start().strip_prefix("epoch")?.trim_start();
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    let e = digits.parse().ok()?;
    match rest[digits.len()..].chars().next()? {
        ':' => Some((e, true)),
        '/' => Some((e, false)),
        _ => None,
    }
}

/// The weights of a model or checkpoint file, tensor by tensor (burn's parameter ids, which
/// are random, left out).
pub(crate) fn weights(path: &Path) -> Vec<Vec<f32>> {
    use burn::module::{Module, ModuleVisitor, Param};
    use burn::prelude::Tensor;
    struct W(Vec<Vec<f32>>);
    impl ModuleVisitor for W {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0
                .push(p.val().into_data().try_to_vec::<f32>().unwrap());
        }
    }
    // A model or a checkpoint: both hold the network's weights as their first blob.
    use ssgrasp::learn::file::{net_from_bytes, read_container};
    let (header, mut blobs) = read_container(path).unwrap();
    let net = net_from_bytes(
        path,
        &header.spec,
        blobs.swap_remove(0),
        &ssgrasp::learn::cpu(),
    )
    .unwrap();
    let mut w = W(vec![]);
    net.visit(&mut w);
    assert!(!w.0.is_empty());
    w.0
}

/// `json` without the keys that time a run (`seconds`, `train_seconds`, `pt_s`) or count only
/// what one process did (`*_this_run`, a collection's `resets`).
pub(crate) fn untimed(v: &serde_json::Value) -> serde_json::Value {
    use serde_json::Value as V;
    match v {
        V::Object(o) => V::Object(
            o.iter()
                .filter(|(k, _)| {
                    !(k.contains("seconds")
                        || *k == "pt_s"
                        || k.ends_with("this_run")
                        || *k == "resets")
                })
                .map(|(k, v)| (k.clone(), untimed(v)))
                .collect(),
        ),
        V::Array(a) => V::Array(a.iter().map(untimed).collect()),
        other => other.clone(),
    }
}

/// `train` (CPU preset, with dropout; 6 epochs of 6 steps): killed at a step of epoch 1
/// (before its first checkpoint: `--resume` then starts over), after epoch 2's summary, at a
/// step of epoch 4, after epoch 5's summary and at a step of epoch 6, each time resumed with
/// `--resume`; the last resume ends with the uninterrupted run's weights, metrics and curves.
#[test]
fn train_killed_at_five_points_resumes_to_the_same_weights() {
    let dir = tmp("train");
    let data = dir.join("data");
    let s = ssgrasp::learn::synthetic::grasp_crops(96, ssgrasp::learn::NUM_POINTS, 8, 5);
    super::learn::write_dataset(&data, &s, &[0, 1]);
    let args = |out: &Path, resume: bool| {
        let mut a = strings(&[
            "train",
            "--model",
            "pointnet",
            "--preset",
            "cpu",
            "--epochs",
            "6",
            "--seed",
            "2",
            "--batch-size",
            "8",
            "--max-train",
            "48",
            "--data",
        ]);
        a.extend([data.display().to_string(), "--out".into()]);
        a.push(out.join("model.bpk").display().to_string());
        if resume {
            a.push("--resume".into());
        }
        a
    };
    let (a, b) = (dir.join("a"), dir.join("b"));
    let end = run_until(&args(&a, false), &mut |_| false);
    assert!(end.ok, "{}", end.text);
    let points: [(usize, bool); 5] = [(1, false), (2, true), (4, false), (5, true), (6, false)];
    let mut first_without_checkpoint = false;
    for (k, &(epoch, summary)) in points.iter().enumerate() {
        let end = run_until(&args(&b, k > 0), &mut |l| {
            epoch_in(l).is_some_and(|(e, s)| e > epoch || (e == epoch && s == summary))
        });
        assert!(end.killed, "not killed at epoch {epoch}:\n{}", end.text);
        assert!(!b.join("metrics.json").exists(), "{}", end.text);
        let ckpt = b.join("model.bpk.ckpt");
        if k == 0 {
            // Killed at epoch 1's first step, five steps and a validation before its first
            // checkpoint: only a reader held back that long would see one.
            first_without_checkpoint = !ckpt.exists();
        } else {
            let (h, _) = ssgrasp::learn::file::read_container(&ckpt).unwrap();
            let done = h.info["history"].as_array().unwrap().len();
            assert!(
                done >= epoch.min(5) - usize::from(!summary) && done < 6,
                "{done}"
            );
        }
        if k == 1 {
            let said = match first_without_checkpoint {
                true => "no checkpoint yet: starting at epoch 1",
                false => "resuming after epoch 1",
            };
            assert!(end.text.contains(said), "{}", end.text);
        }
    }
    let end = run_until(&args(&b, true), &mut |_| false);
    assert!(
        end.ok && end.text.contains("resuming after epoch 5"),
        "{}",
        end.text
    );
    let (ma, mb) = (json(&a.join("metrics.json")), json(&b.join("metrics.json")));
    assert_eq!(untimed(&ma)["epochs"].as_array().unwrap().len(), 6);
    assert_eq!(untimed(&ma), untimed(&mb), "resumed metrics differ");
    for f in ["model.bpk", "model.bpk.ckpt"] {
        assert!(
            weights(&a.join(f)) == weights(&b.join(f)),
            "{f}: weights differ"
        );
    }
    assert_eq!(
        std::fs::read(a.join("curves.png")).unwrap(),
        std::fs::read(b.join("curves.png")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
