//! Output folders: the rule every command follows before writing (a new or empty folder, or its
//! own earlier output, replaced only with `--overwrite` and then only its own files; never one of
//! its inputs), whole-folder writes renamed into place, and an advisory lock per output folder
//! (the holder's pid; a stale lock from a dead process is taken over).

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// What a command writes into its output folder.
#[derive(Clone, Copy, Debug)]
pub struct Owned {
    /// The file whose presence says the folder holds this command's output (e.g. `camera.json`).
    pub marker: &'static str,
    /// What that output is called in messages (e.g. `a capture`).
    pub what: &'static str,
    /// Names of the entries it writes; `*` matches any run of characters (`depth_*.png`).
    pub entries: &'static [&'static str],
}

impl Owned {
    /// Whether the entry `name` is one this command writes (or a temporary file of its writes).
    pub fn owns(&self, name: &str) -> bool {
        self.entries.iter().any(|p| glob(p, name))
            || (name.starts_with('.') && name.contains(".tmp"))
    }
}

/// `pattern` with `*` wildcards matches all of `name`.
fn glob(pattern: &str, name: &str) -> bool {
    match pattern.split_once('*') {
        None => pattern == name,
        Some((head, rest)) => {
            let Some(tail) = name.strip_prefix(head) else {
                return false;
            };
            (0..=tail.len())
                .filter(|&i| tail.is_char_boundary(i))
                .any(|i| glob(rest, &tail[i..]))
        }
    }
}

/// `path` made absolute with its existing part resolved (symlinks, `..`), for comparisons.
fn resolved(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    };
    let mut existing = abs.as_path();
    let mut rest = vec![];
    loop {
        if let Ok(c) = existing.canonicalize() {
            return rest.iter().rev().fold(c, |p, n| p.join(n));
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                existing = parent;
            }
            _ => return abs,
        }
    }
}

/// Refuses `out` when it is, holds or lies inside one of `inputs`.
pub fn check_not_input(out: &Path, inputs: &[&Path]) -> Result<()> {
    let o = resolved(out);
    for input in inputs {
        let i = resolved(input);
        if o.starts_with(&i) || i.starts_with(&o) {
            return Err(Error::invalid(
                "--out",
                format!(
                    "{} is or overlaps the input {}; write the output somewhere else",
                    out.display(),
                    input.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Checks `out` before a command writes `owned` into it: it must be new or empty, or hold the
/// command's own earlier output (then only with `overwrite`); a folder holding files the command
/// does not write, and no output of it, is refused.
pub fn check_out(out: &Path, owned: &Owned, overwrite: bool, inputs: &[&Path]) -> Result<()> {
    check_not_input(out, inputs)?;
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(Error::invalid(
            "--out",
            format!("{} exists and is not a folder", out.display()),
        ));
    }
    let mut own = false;
    let mut foreign = vec![];
    for e in std::fs::read_dir(out).map_err(|e| Error::io(out, e))? {
        let name = e.map_err(|e| Error::io(out, e))?.file_name();
        let name = name.to_string_lossy();
        if owned.owns(&name) {
            own = true;
        } else if !is_lock(&name) {
            foreign.push(name.into_owned());
        }
    }
    let has_marker = out.join(owned.marker).exists();
    if !foreign.is_empty() && !has_marker {
        foreign.sort();
        let shown: Vec<&str> = foreign.iter().take(3).map(String::as_str).collect();
        return Err(Error::invalid(
            "--out",
            format!(
                "{} holds files this command did not write ({}{}); choose a new or empty folder",
                out.display(),
                shown.join(", "),
                if foreign.len() > 3 { ", …" } else { "" }
            ),
        ));
    }
    if (own || has_marker) && !overwrite {
        return Err(Error::invalid(
            "--out",
            format!(
                "{} already holds {} ({}); pass --overwrite to replace it",
                out.display(),
                owned.what,
                owned.marker
            ),
        ));
    }
    Ok(())
}

/// A fresh partial folder beside `out` (`.NAME.partial-PID`) holding the subfolder `sub`;
/// partial folders of `out` left by processes that are gone (killed mid-write) are removed.
pub fn partial_dir(out: &Path, sub: &str) -> Result<PathBuf> {
    let parent = parent_of(out);
    std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    remove_stale_partials(parent, &name_of(out));
    let tmp = parent.join(format!(".{}.partial-{}", name_of(out), std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    }
    let dir = tmp.join(sub);
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    Ok(tmp)
}

/// Removes `.NAME.partial-PID` folders in `parent` whose process no longer runs (only where
/// `/proc` tells; a live process's folder, or one of a reused pid, stays).
fn remove_stale_partials(parent: &Path, name: &str) {
    let prefix = format!(".{name}.partial-");
    for e in left_by_gone_processes(parent, |f| f.strip_prefix(&prefix)?.parse().ok()) {
        let _ = std::fs::remove_dir_all(e.path());
    }
}

/// Removes the temporary files `.NAME.tmpPID` of [`crate::error::write_atomic`] in `dir` whose
/// process no longer runs (a write killed before its rename); a live process's file stays.
pub fn remove_stale_temps(dir: &Path) {
    let pid = |f: &str| f.strip_prefix('.')?.rsplit_once(".tmp")?.1.parse().ok();
    for e in left_by_gone_processes(dir, pid) {
        if e.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// The entries of `dir` whose name `pid_of` gives a process id that no longer runs (none where
/// `/proc` does not tell).
fn left_by_gone_processes(
    dir: &Path,
    pid_of: impl Fn(&str) -> Option<u32>,
) -> Vec<std::fs::DirEntry> {
    if !Path::new("/proc/self").exists() {
        return vec![];
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return vec![];
    };
    entries
        .flatten()
        .filter(|e| {
            pid_of(&e.file_name().to_string_lossy())
                .is_some_and(|p| p != std::process::id() && start_time(p).is_none())
        })
        .collect()
}

/// Moves the finished partial folder `tmp` to `out`: renamed whole when `out` does not exist,
/// else the command's own entries in `out` are replaced and everything else there stays.
pub fn move_into_place(tmp: &Path, out: &Path, owned: &Owned) -> Result<()> {
    if !out.exists() {
        return std::fs::rename(tmp, out).map_err(|e| Error::io(out, e));
    }
    remove_own(out, owned)?;
    for e in std::fs::read_dir(tmp).map_err(|e| Error::io(tmp, e))? {
        let e = e.map_err(|e| Error::io(tmp, e))?;
        let to = out.join(e.file_name());
        std::fs::rename(e.path(), &to).map_err(|e| Error::io(&to, e))?;
    }
    std::fs::remove_dir(tmp).map_err(|e| Error::io(tmp, e))
}

/// Moves the finished partial folder `tmp` into `out` without removing anything there: renamed
/// whole when `out` does not exist, else each entry renamed in (replacing one of the same name)
/// and the entry `last` (e.g. an index listing the others) renamed last.
pub fn add_into_place(tmp: &Path, out: &Path, last: &str) -> Result<()> {
    if !out.exists() {
        return std::fs::rename(tmp, out).map_err(|e| Error::io(out, e));
    }
    let mut names: Vec<_> = std::fs::read_dir(tmp)
        .map_err(|e| Error::io(tmp, e))?
        .map(|e| e.map(|e| e.file_name()).map_err(|e| Error::io(tmp, e)))
        .collect::<Result<_>>()?;
    names.sort_by_key(|n| n == last);
    for name in names {
        let to = out.join(&name);
        std::fs::rename(tmp.join(&name), &to).map_err(|e| Error::io(&to, e))?;
    }
    std::fs::remove_dir(tmp).map_err(|e| Error::io(tmp, e))
}

/// Removes the command's own entries from `out` (an earlier output it replaces), nothing else.
pub fn remove_own(out: &Path, owned: &Owned) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    for e in std::fs::read_dir(out).map_err(|e| Error::io(out, e))? {
        let e = e.map_err(|e| Error::io(out, e))?;
        if owned.owns(&e.file_name().to_string_lossy()) {
            remove_entry(&e.path())?;
        }
    }
    Ok(())
}

/// Removes a partial folder after a failed write (it holds only what this process wrote).
pub fn discard_partial(tmp: &Path) {
    let _ = std::fs::remove_dir_all(tmp);
}

fn remove_entry(p: &Path) -> Result<()> {
    let r = if p.is_dir() {
        std::fs::remove_dir_all(p)
    } else {
        std::fs::remove_file(p)
    };
    r.map_err(|e| Error::io(p, e))
}

fn parent_of(p: &Path) -> &Path {
    p.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into())
}

fn is_lock(name: &str) -> bool {
    name.starts_with('.') && name.ends_with(".lock")
}

/// An advisory lock on an output folder or file, held while a run writes it: the file
/// `.NAME.lock` beside it, holding the holder's pid, its start time and its command.
#[derive(Debug)]
pub struct OutLock {
    path: PathBuf,
}

/// A process's start time (clock ticks after boot), which tells a live holder from a reused pid.
fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Field 22; the command name (field 2) may hold spaces, so count from its closing paren.
    let after = &stat[stat.rfind(')')? + 1..];
    after.split_whitespace().nth(19)?.parse().ok()
}

impl OutLock {
    /// Locks `out` for `command`; refused while another live process holds it, a stale lock
    /// (its process gone) is taken over.
    pub fn acquire(out: &Path, command: &str) -> Result<OutLock> {
        let parent = parent_of(out);
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        let path = resolved(parent).join(format!(".{}.lock", name_of(out)));
        let pid = std::process::id();
        let text = format!(
            "{pid} {} {command}\n",
            start_time(pid).map_or("-".to_string(), |t| t.to_string())
        );
        for _ in 0..3 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    use std::io::Write;
                    f.write_all(text.as_bytes())
                        .map_err(|e| Error::io(&path, e))?;
                    return Ok(OutLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let held = std::fs::read_to_string(&path).unwrap_or_default();
                    if holder_alive(&held) {
                        return Err(Error::invalid(
                            "--out",
                            format!(
                                "{} is in use by another run (pid {}); wait for it, or remove {} if no such run exists",
                                out.display(),
                                held.split_whitespace().next().unwrap_or("?"),
                                path.display()
                            ),
                        ));
                    }
                    // Stale: its holder is gone.
                    let _ = std::fs::remove_file(&path);
                }
                Err(e) => return Err(Error::io(&path, e)),
            }
        }
        Err(Error::invalid(
            "--out",
            format!(
                "{}: could not take the lock {}",
                out.display(),
                path.display()
            ),
        ))
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Whether the process named in a lock file's text still runs (the same process: same start).
fn holder_alive(text: &str) -> bool {
    let mut f = text.split_whitespace();
    let Some(pid) = f.next().and_then(|p| p.parse::<u32>().ok()) else {
        // Half-written by a process killed while writing it: nobody holds it.
        return false;
    };
    if !Path::new("/proc/self").exists() {
        // No way to tell here: treat it as held (the message says how to clear it).
        return true;
    }
    match (
        start_time(pid),
        f.next().and_then(|t| t.parse::<u64>().ok()),
    ) {
        (None, _) => false,
        (Some(now), Some(then)) => now == then,
        (Some(_), None) => true,
    }
}

impl Drop for OutLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAPTURE: Owned = Owned {
        marker: "camera.json",
        what: "a capture",
        entries: &["camera.json", "depth_*.png", "meshes"],
    };

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ssgrasp-outputs-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn globs_match_whole_names() {
        assert!(glob("depth_*.png", "depth_000.png"));
        assert!(glob("*.ply", "a.ply"));
        assert!(!glob("depth_*.png", "depth_000.png.bak"));
        assert!(!glob("camera.json", "camera.json~"));
        assert!(CAPTURE.owns(".camera.json.tmp123"));
        assert!(!CAPTURE.owns("notes.txt"));
    }

    #[test]
    fn only_temporary_files_of_gone_processes_are_removed() {
        let d = tmp("temps");
        std::fs::create_dir_all(&d).unwrap();
        // A pid above the kernel's largest (2^22) runs nowhere.
        let gone = ".results.json.tmp4999999";
        let mine = format!(".results.json.tmp{}", std::process::id());
        for f in [
            gone,
            mine.as_str(),
            "results.json",
            ".notes.tmpx",
            "a.tmp12",
        ] {
            std::fs::write(d.join(f), "x").unwrap();
        }
        remove_stale_temps(&d);
        assert!(!d.join(gone).exists());
        for f in [mine.as_str(), "results.json", ".notes.tmpx", "a.tmp12"] {
            assert!(d.join(f).exists(), "{f} removed");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_folder_of_other_files_is_refused_and_kept() {
        let d = tmp("foreign");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("thesis.tex"), "x").unwrap();
        for overwrite in [false, true] {
            let e = check_out(&d, &CAPTURE, overwrite, &[])
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("thesis.tex") && e.contains("new or empty"),
                "{e}"
            );
        }
        assert!(d.join("thesis.tex").exists());
        // Empty and missing folders are fine.
        std::fs::remove_file(d.join("thesis.tex")).unwrap();
        check_out(&d, &CAPTURE, false, &[]).unwrap();
        check_out(&d.join("new"), &CAPTURE, false, &[]).unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_earlier_output_is_replaced_only_with_overwrite_and_only_its_own_files() {
        let d = tmp("own");
        std::fs::create_dir_all(&d).unwrap();
        for f in ["camera.json", "depth_000.png", "depth_001.png", "notes.txt"] {
            std::fs::write(d.join(f), "old").unwrap();
        }
        let e = check_out(&d, &CAPTURE, false, &[]).unwrap_err().to_string();
        assert!(e.contains("--overwrite"), "{e}");
        check_out(&d, &CAPTURE, true, &[]).unwrap();
        let t = partial_dir(&d, "meshes").unwrap();
        std::fs::write(t.join("camera.json"), "new").unwrap();
        std::fs::write(t.join("depth_000.png"), "new").unwrap();
        move_into_place(&t, &d, &CAPTURE).unwrap();
        assert_eq!(
            std::fs::read_to_string(d.join("camera.json")).unwrap(),
            "new"
        );
        assert!(
            !d.join("depth_001.png").exists(),
            "the old capture's frame stays"
        );
        assert_eq!(std::fs::read_to_string(d.join("notes.txt")).unwrap(), "old");
        assert!(d.join("meshes").is_dir() && !t.exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn partial_folders_of_dead_runs_are_removed_and_live_ones_kept() {
        let d = tmp("stale");
        let out = d.join("data");
        // pid 4294967 runs nowhere; pid 1 always runs.
        for pid in [4_294_967u32, 1] {
            std::fs::create_dir_all(d.join(format!(".data.partial-{pid}/sub"))).unwrap();
        }
        std::fs::create_dir_all(d.join(".other.partial-4294967")).unwrap();
        let t = partial_dir(&out, "").unwrap();
        assert!(t.is_dir());
        assert!(
            !d.join(".data.partial-4294967").exists(),
            "a dead run's partial folder stays"
        );
        assert!(
            d.join(".data.partial-1").exists(),
            "a live run's partial folder is removed"
        );
        assert!(
            d.join(".other.partial-4294967").exists(),
            "another output's is touched"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_input_is_never_the_output() {
        let d = tmp("input");
        std::fs::create_dir_all(d.join("caps")).unwrap();
        for out in [
            d.join("caps"),
            d.join("caps/sub"),
            d.clone(),
            d.join("caps/../caps"),
        ] {
            let e = check_out(&out, &CAPTURE, true, &[&d.join("caps")]).unwrap_err();
            assert!(e.to_string().contains("overlaps the input"), "{e}");
        }
        check_out(&d.join("recon"), &CAPTURE, true, &[&d.join("caps")]).unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_lock_is_exclusive_until_dropped_and_a_stale_one_is_taken_over() {
        let d = tmp("lock");
        let out = d.join("data");
        let lock = OutLock::acquire(&out, "collect").unwrap();
        let e = OutLock::acquire(&out, "collect").unwrap_err().to_string();
        assert!(
            e.contains("in use by another run") && e.contains(&std::process::id().to_string()),
            "{e}"
        );
        let path = lock.path().to_path_buf();
        drop(lock);
        assert!(!path.exists());
        // A lock left by a process that is gone (a pid no process has, or a torn file).
        for stale in ["4294967 1 collect\n", ""] {
            std::fs::write(&path, stale).unwrap();
            let l = OutLock::acquire(&out, "collect").unwrap();
            drop(l);
        }
        // The same pid with another start time is a reused pid: stale too.
        let me = std::process::id();
        std::fs::write(&path, format!("{me} 1 collect\n")).unwrap();
        drop(OutLock::acquire(&out, "collect").unwrap());
        let _ = std::fs::remove_dir_all(&d);
    }
}
