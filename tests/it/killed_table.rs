//! `table` killed (SIGKILL) at five points of its own progress — while collecting each
//! dataset, after a training epoch, during a learned planner's trial and during the baseline's
//! trial — and rerun each time: the finished steps are kept, the interrupted ones continued
//! or redone, and the last rerun ends with the uninterrupted run's files (timings aside).

use super::killed::{files, litter_beside, log_lines, run_until, strings, tmp, untimed, weights};
use ssgrasp::dataset::merge::json_close;
use std::path::Path;

fn args(out: &Path) -> Vec<String> {
    let mut a = strings(&[
        "table",
        "--samples",
        "200",
        "--views",
        "4",
        "--epochs",
        "2",
        "--models",
        "pointnet",
        "--rounds",
        "1",
        "--sets",
        "0",
        "--seed",
        "1",
        "--set",
        "protocol.clutter_objects=2",
        "--set",
        "protocol.clutter_attempts=3",
        "--set",
        "label.grasps=16",
        "--set",
        "label.max_views=3",
        "--out",
    ]);
    a.push(out.display().to_string());
    a
}

/// Markdown with the cells of every column headed `PT …` masked (timings).
fn without_pt(md: &str) -> String {
    let mut pt: Vec<usize> = vec![];
    md.lines()
        .map(|l| {
            if !l.starts_with('|') {
                pt.clear();
                return l.to_string();
            }
            let mut cells: Vec<&str> = l.split('|').collect();
            if cells.iter().any(|c| c.contains("PT")) {
                pt = (0..cells.len())
                    .filter(|&i| cells[i].contains("PT"))
                    .collect();
            } else {
                for &i in &pt {
                    if i < cells.len() && !cells[i].starts_with("---") {
                        cells[i] = "PT";
                    }
                }
            }
            cells.join("|")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Asserts the two output trees hold the same files with the same content: shards and images
/// byte for byte, networks weight for weight, JSON up to float rounding, all without timings
/// and with each tree's own path replaced.
fn same_tree(a: &Path, b: &Path) {
    assert_eq!(files(a), files(b));
    let text = |root: &Path, f: &Path| {
        String::from_utf8(std::fs::read(root.join(f)).unwrap())
            .unwrap()
            .replace(&root.display().to_string(), "OUT")
    };
    let value = |s: &str| untimed(&serde_json::from_str(s).unwrap());
    for f in files(a) {
        let ext = f
            .extension()
            .map_or("".into(), |x| x.to_string_lossy().into_owned());
        let what = f.display();
        match ext.as_str() {
            "json" => assert!(
                json_close(&value(&text(a, &f)), &value(&text(b, &f))),
                "{what} differs"
            ),
            // A resumed collection rewrites its log in another order.
            "jsonl" => {
                let dir = f.parent().unwrap();
                assert_eq!(log_lines(&a.join(dir)), log_lines(&b.join(dir)), "{what}");
            }
            "md" => assert_eq!(without_pt(&text(a, &f)), without_pt(&text(b, &f)), "{what}"),
            "bpk" | "ckpt" => {
                assert!(weights(&a.join(&f)) == weights(&b.join(&f)), "{what}");
                let header = |root: &Path| {
                    let (h, _) = ssgrasp::learn::file::read_container(&root.join(&f)).unwrap();
                    untimed(&h.info)
                };
                assert!(json_close(&header(a), &header(b)), "{what}");
            }
            _ => assert!(
                std::fs::read(a.join(&f)).unwrap() == std::fs::read(b.join(&f)).unwrap(),
                "{what} differs"
            ),
        }
    }
}

/// Whether a line is a collection progress line.
fn collecting(l: &str) -> bool {
    l.trim_start().starts_with('[') && l.contains(" samples]")
}

#[test]
fn table_killed_at_five_points_reruns_to_the_same_table() {
    let root = tmp("table");
    let (a, b) = (root.join("a"), root.join("b"));
    let end = run_until(&args(&a), &mut |_| false);
    assert!(end.ok, "{}", end.text);
    assert!(a.join("results.md").exists());
    // Each point: the step whose header must have been printed in this run (if any) and the
    // progress line after it to kill at.
    type At = fn(&str) -> bool;
    let points: [(Option<&str>, At); 5] = [
        (None, collecting),
        (Some("== collect data_truth"), collecting),
        (Some("== train self_pointnet"), |l| {
            l.starts_with("epoch   1:")
        }),
        (Some("self_pointnet_clutter"), |l| {
            l.starts_with("round 0 attempt")
        }),
        (Some("geometric_clutter"), |l| {
            l.starts_with("round 0 attempt")
        }),
    ];
    let mut previous = String::new();
    for (k, (step, at)) in points.into_iter().enumerate() {
        let mut in_step = step.is_none();
        let end = run_until(&args(&b), &mut |l| {
            in_step |= step.is_some_and(|s| l.starts_with("== ") && l.contains(s));
            in_step && at(l)
        });
        assert!(end.killed, "point {k} not reached:\n{}", end.text);
        // Partial: no table yet.
        assert!(!b.join("results.md").exists(), "{}", end.text);
        // What the kill before left is continued, not redone.
        match k {
            2 => assert!(end.text.contains("keeping"), "{}", end.text),
            3 => assert!(end.text.contains("resuming after epoch 1"), "{}", end.text),
            _ => {}
        }
        previous = end.text;
    }
    let end = run_until(&args(&b), &mut |_| false);
    assert!(end.ok, "{}\n(killed run before it:)\n{previous}", end.text);
    assert!(
        end.text.contains("self_pointnet_clutter") && end.text.contains("keeping"),
        "{}",
        end.text
    );
    same_tree(&a, &b);
    assert!(litter_beside(&b).is_empty(), "{:?}", litter_beside(&b));
    let _ = std::fs::remove_dir_all(&root);
}
