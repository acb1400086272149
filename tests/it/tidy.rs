//! Tidy checks that keep the layout: every module imports only modules that ARCHITECTURE.md
//! places below it, and no source file grows past the size limit without a reason on record.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Lines a non-test source file may have before it needs an entry in [`LONG_FILES`].
const MAX_LINES: usize = 700;

/// Files allowed past [`MAX_LINES`], each with the reason it is one concept.
const LONG_FILES: &[(&str, &str)] = &[
    (
        "src/recon/tsdf.rs",
        "one volume: integration, the sparse block store and marching cubes share its layout",
    ),
    (
        "src/recon/truth.rs",
        "one check: the fused surface against the true meshes, with its report",
    ),
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The layers of ARCHITECTURE.md's ```layers block, lowest first; modules on one line are
/// peers (neither imports the other).
fn layers() -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let start = text
        .find("```layers\n")
        .expect("ARCHITECTURE.md has a ```layers block");
    let body = &text[start + "```layers\n".len()..];
    let end = body.find("```").expect("the ```layers block is closed");
    body[..end]
        .lines()
        .map(|l| l.split_whitespace().map(str::to_string).collect::<Vec<_>>())
        .filter(|l| !l.is_empty())
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a file of `src/` belongs to (`None` for `main.rs` and `lib.rs`).
fn module_of(rel: &Path) -> Option<String> {
    let mut parts = rel.components().skip(1); // "src"
    let first = parts.next()?.as_os_str().to_str()?.to_string();
    if parts.next().is_some() {
        return Some(first);
    }
    let stem = first.strip_suffix(".rs")?;
    (!matches!(stem, "main" | "lib")).then(|| stem.to_string())
}

/// The modules a file names as `crate::module`, outside comments, with a line number each.
fn imports(text: &str) -> Vec<(usize, String)> {
    let mut out = vec![];
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(at) = rest.find("crate::") {
            rest = &rest[at + "crate::".len()..];
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                out.push((i + 1, name));
            } else if let Some(braced) = rest.strip_prefix('{') {
                // `use crate::{a, b::c}`: every top-level name in the braces.
                let inner: String = braced.chars().take_while(|c| *c != '}').collect();
                for item in inner.split(',') {
                    let n: String = item
                        .trim()
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    if !n.is_empty() {
                        out.push((i + 1, n));
                    }
                }
            }
        }
    }
    out
}

fn is_test_file(rel: &Path) -> bool {
    let name = rel.file_name().unwrap().to_str().unwrap();
    name == "tests.rs" || name.ends_with("_tests.rs")
}

#[test]
fn modules_import_only_the_layers_below() {
    let layers = layers();
    let rank: BTreeMap<String, usize> = layers
        .iter()
        .enumerate()
        .flat_map(|(i, l)| l.iter().map(move |m| (m.clone(), i)))
        .collect();
    let mut files = vec![];
    rust_files(&root().join("src"), &mut files);
    files.sort();
    let mut bad = vec![];
    let mut seen = std::collections::BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(root()).unwrap();
        let Some(m) = module_of(rel) else { continue };
        seen.insert(m.clone());
        let Some(&mine) = rank.get(&m) else {
            bad.push(format!(
                "{}: module `{m}` is in no layer of ARCHITECTURE.md",
                rel.display()
            ));
            continue;
        };
        let text = std::fs::read_to_string(f).unwrap();
        for (line, dep) in imports(&text) {
            if dep == m || matches!(dep.as_str(), "Error" | "Result") {
                continue;
            }
            match rank.get(&dep) {
                None => bad.push(format!(
                    "{}:{line}: `crate::{dep}` is in no layer of ARCHITECTURE.md",
                    rel.display()
                )),
                Some(&theirs) if theirs >= mine => bad.push(format!(
                    "{}:{line}: `{m}` imports `{dep}`, which ARCHITECTURE.md places {}",
                    rel.display(),
                    if theirs == mine {
                        "beside it"
                    } else {
                        "above it"
                    }
                )),
                _ => {}
            }
        }
    }
    for m in rank.keys() {
        if !seen.contains(m) {
            bad.push(format!(
                "ARCHITECTURE.md names a module `{m}` that src/ does not have"
            ));
        }
    }
    assert!(bad.is_empty(), "layering:\n{}", bad.join("\n"));
}

#[test]
fn source_files_stay_short_or_say_why() {
    let mut files = vec![];
    rust_files(&root().join("src"), &mut files);
    files.sort();
    let mut bad = vec![];
    for f in &files {
        let rel = f.strip_prefix(root()).unwrap();
        if is_test_file(rel) {
            continue;
        }
        let n = std::fs::read_to_string(f).unwrap().lines().count();
        let key = rel.to_str().unwrap().replace('\\', "/");
        let allowed = LONG_FILES.iter().any(|(p, _)| *p == key);
        if n > MAX_LINES && !allowed {
            bad.push(format!(
                "{key}: {n} lines (limit {MAX_LINES}); split it into one concept per file, or add it to LONG_FILES with the reason"
            ));
        }
    }
    for (p, _) in LONG_FILES {
        let n = std::fs::read_to_string(root().join(p))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if n <= MAX_LINES {
            bad.push(format!(
                "{p}: in LONG_FILES but {n} lines; take it off the list"
            ));
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn the_import_scanner_sees_braced_and_inline_paths() {
    let text = "use crate::{grasp::Cloud, math};\nlet x = crate::plan::f(); // crate::trial\n";
    let got: Vec<String> = imports(text).into_iter().map(|(_, m)| m).collect();
    assert_eq!(got, ["grasp", "math", "plan"]);
}
