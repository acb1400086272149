//! A ROS 2 bag as the import reads it: one storage file given directly, or a rosbag2 directory
//! whose `metadata.yaml` names the storage (`mcap`, Jazzy's default, or `sqlite3`, Humble's),
//! the files in order and rosbag2's compression; each file read into an [`McapFile`]
//! ([`super::mcap`] or [`super::db3`]), whatever its storage.
//!
//! - **Which storage**: by the file's first bytes (the MCAP or SQLite magic); a file starting
//!   with a zstd frame, or named `*.zstd`, is decompressed whole first (`compression_mode:
//!   FILE`, which rosbag2 writes as `*.db3.zstd` / `*.mcap.zstd`).
//! - **Which files**: `relative_file_paths` of `metadata.yaml` in its order; without one, every
//!   `.mcap`, `.db3` (and their `.zstd`) in the directory, in natural order (`_2` before `_10`).
//! - **metadata.yaml** is read only for the keys above (`storage_identifier`,
//!   `relative_file_paths`, `compression_format`, `compression_mode`), in rosbag2's block style
//!   or with flow lists; other keys are not looked at.

use super::db3::{self, Blobs, Db3Info, MAX_DATABASE, SQLITE_MAGIC, ZSTD_MAGIC};
use super::mcap::{self, McapFile, MAGIC as MCAP_MAGIC};
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The name of a rosbag2 directory's metadata file.
pub const METADATA_YAML: &str = "metadata.yaml";

/// What the import reads of a `metadata.yaml` (empty strings for absent keys).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Metadata {
    /// `storage_identifier`: `sqlite3` or `mcap`.
    pub storage_identifier: String,
    /// `relative_file_paths`, in order.
    pub relative_file_paths: Vec<String>,
    /// `compression_format`: `zstd` or empty.
    pub compression_format: String,
    /// `compression_mode`: `FILE`, `MESSAGE` or empty (any case).
    pub compression_mode: String,
}

/// rosbag2's compression of a bag.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// None (MCAP chunks may still be compressed).
    None,
    /// Every file zstd-compressed whole.
    File,
    /// Every message zstd-compressed.
    Message,
}

impl Metadata {
    /// The compression named by `compression_mode` and `compression_format`; `path` names the
    /// file in errors.
    pub fn compression(&self, path: &Path) -> Result<Compression> {
        let mode = match self.compression_mode.to_ascii_lowercase().as_str() {
            "" | "none" => return Ok(Compression::None),
            "file" => Compression::File,
            "message" => Compression::Message,
            other => {
                return Err(Error::parse(
                    path,
                    format!("compression_mode `{other}`: expected FILE, MESSAGE or none"),
                ))
            }
        };
        match self.compression_format.to_ascii_lowercase().as_str() {
            "zstd" => Ok(mode),
            f => Err(Error::parse(
                path,
                format!("compression_format `{f}` is not supported (rosbag2 compresses with zstd)"),
            )),
        }
    }
}

/// A scalar of YAML: quotes removed (and `""` escapes read), a plain one trimmed of a comment.
fn scalar(raw: &str) -> String {
    let s = raw.trim();
    if let Some(inner) = s.strip_prefix('"').and_then(|x| x.strip_suffix('"')) {
        let mut out = String::new();
        let mut chars = inner.chars();
        while let Some(c) = chars.next() {
            match (c, c == '\\') {
                (_, true) => match chars.next() {
                    Some('n') => out.push('\n'),
                    Some('t') => out.push('\t'),
                    Some(o) => out.push(o),
                    None => {}
                },
                (c, false) => out.push(c),
            }
        }
        return out;
    }
    if let Some(inner) = s.strip_prefix('\'').and_then(|x| x.strip_suffix('\'')) {
        return inner.replace("''", "'");
    }
    let s = s.split(" #").next().unwrap_or("").trim();
    if matches!(s, "~" | "null" | "Null" | "NULL") {
        String::new()
    } else {
        s.to_string()
    }
}

/// The items of a flow sequence `[a, b]` (no commas inside items).
fn flow_list(s: &str, key: &str, path: &Path) -> Result<Vec<String>> {
    let inner = s
        .trim()
        .strip_prefix('[')
        .and_then(|x| x.strip_suffix(']'))
        .ok_or_else(|| Error::parse(path, format!("`{key}`: expected a list, found `{s}`")))?;
    Ok(inner
        .split(',')
        .map(scalar)
        .filter(|x| !x.is_empty())
        .collect())
}

/// The indentation of a line and the line without it.
fn indented(line: &str) -> (usize, &str) {
    let t = line.trim_start_matches(' ');
    (line.len() - t.len(), t.trim_end())
}

/// Reads the keys the import needs from the text of a `metadata.yaml` at `path`.
pub fn parse_metadata(text: &str, path: &Path) -> Result<Metadata> {
    let lines: Vec<(usize, &str)> = text
        .lines()
        .map(indented)
        .filter(|(_, t)| !t.is_empty() && !t.starts_with('#') && *t != "---")
        .collect();
    const ROOT: &str = "rosbag2_bagfile_information:";
    let root = lines
        .iter()
        .position(|&(i, t)| i == 0 && t.starts_with(ROOT))
        .ok_or_else(|| Error::parse(path, format!("no `{ROOT}` at the start of a line")))?;
    let mut meta = Metadata::default();
    let rest = lines[root].1[ROOT.len()..].trim();
    if !rest.is_empty() {
        if rest.replace(' ', "") == "{}" {
            return Ok(meta);
        }
        return Err(Error::parse(
            path,
            format!("`{ROOT}` is written inline (`{rest}`); expected a block mapping as rosbag2 writes it"),
        ));
    }
    let body: Vec<(usize, &str)> = lines[root + 1..]
        .iter()
        .copied()
        .take_while(|&(i, _)| i > 0)
        .collect();
    let Some(&(child, _)) = body.first() else {
        return Ok(meta);
    };
    let mut k = 0;
    while k < body.len() {
        let (i, t) = body[k];
        k += 1;
        if i != child || t.starts_with("- ") || t == "-" {
            continue;
        }
        let Some((key, value)) = t.split_once(':') else {
            return Err(Error::parse(path, format!("`{t}`: expected `key: value`")));
        };
        let slot = match key.trim() {
            "storage_identifier" => &mut meta.storage_identifier,
            "compression_format" => &mut meta.compression_format,
            "compression_mode" => &mut meta.compression_mode,
            "relative_file_paths" if !value.trim().is_empty() => {
                meta.relative_file_paths = flow_list(value, "relative_file_paths", path)?;
                continue;
            }
            "relative_file_paths" => {
                // Block items: deeper than the key, or at its indentation with `- `.
                let items: Vec<(usize, &str)> = body[k..]
                    .iter()
                    .copied()
                    .take_while(|&(j, u)| j > child || (j == child && u.starts_with("- ")))
                    .collect();
                k += items.len();
                let at = items.first().map_or(0, |x| x.0);
                for (j, u) in items {
                    if j == at {
                        let v = u.strip_prefix("- ").ok_or_else(|| {
                            Error::parse(
                                path,
                                format!("relative_file_paths: `{u}` is not a list item"),
                            )
                        })?;
                        meta.relative_file_paths.push(scalar(v));
                    }
                }
                continue;
            }
            _ => continue,
        };
        *slot = scalar(value);
    }
    Ok(meta)
}

/// The `metadata.yaml` of the rosbag2 directory `dir`, if it has one.
pub fn read_metadata(dir: &Path) -> Result<Option<Metadata>> {
    let path = dir.join(METADATA_YAML);
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    parse_metadata(&text, &path).map(Some)
}

/// Whether a file name is that of a storage file (`.mcap`, `.db3`, or one of them `.zstd`).
fn is_storage_file(name: &str) -> bool {
    let name = name.strip_suffix(".zstd").unwrap_or(name);
    name.ends_with(".mcap") || name.ends_with(".db3")
}

/// A sort key putting `bag_2.db3` before `bag_10.db3`.
fn natural_key(name: &str) -> Vec<(String, u128)> {
    let mut out = vec![];
    let mut text = String::new();
    let mut digits = String::new();
    for c in name.chars().chain(std::iter::once('\0')) {
        if c.is_ascii_digit() {
            digits.push(c);
            continue;
        }
        if !digits.is_empty() {
            out.push((
                std::mem::take(&mut text),
                digits.parse().unwrap_or(u128::MAX),
            ));
            digits.clear();
        }
        text.push(c);
    }
    out.push((text, 0));
    out
}

/// The bag's files: the file itself, or the files of a rosbag2 directory (those its
/// `metadata.yaml` lists, else every `.mcap` / `.db3` in it, in natural order).
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let listed = read_metadata(path)?
        .map(|m| m.relative_file_paths)
        .unwrap_or_default();
    if !listed.is_empty() {
        let files: Vec<PathBuf> = listed.iter().map(|f| path.join(f)).collect();
        if let Some(missing) = files.iter().find(|f| !f.is_file()) {
            return Err(Error::parse(
                path.join(METADATA_YAML),
                format!(
                    "relative_file_paths names {}, which is not in the directory",
                    missing.display()
                ),
            ));
        }
        return Ok(files);
    }
    let mut files: Vec<(Vec<(String, u128)>, PathBuf)> = std::fs::read_dir(path)
        .map_err(|e| Error::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter_map(|p| {
            let name = p.file_name()?.to_str()?.to_string();
            is_storage_file(&name).then(|| (natural_key(&name), p))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::invalid(
            "bag",
            format!(
                "{}: no .mcap or .db3 file in this directory (nor a {METADATA_YAML} naming one)",
                path.display()
            ),
        ));
    }
    let kinds = |ext: &str| files.iter().any(|(_, p)| p.to_string_lossy().contains(ext));
    if kinds(".mcap") && kinds(".db3") {
        return Err(Error::invalid(
            "bag",
            format!(
                "{}: both .mcap and .db3 files, and no {METADATA_YAML} saying which are the bag",
                path.display()
            ),
        ));
    }
    Ok(files.into_iter().map(|(_, p)| p).collect())
}

/// A bag's files read, with how they were stored.
#[derive(Clone, Debug, Default)]
pub struct Bag {
    /// The storage files in order.
    pub paths: Vec<PathBuf>,
    /// Each file's schemas, channels and messages.
    pub files: Vec<McapFile>,
    /// `mcap` or `sqlite3` (both, comma-separated, if the files differ).
    pub storage: String,
    /// rosbag2's compression: `zstd file`, `zstd message`, or empty.
    pub compression: String,
}

/// Reads the bag at `path`: a storage file or a rosbag2 directory.
pub fn read_bag(path: &Path) -> Result<Bag> {
    let paths = bag_files(path)?;
    let meta = if path.is_dir() {
        read_metadata(path)?.unwrap_or_default()
    } else {
        Metadata::default()
    };
    let compression = meta.compression(&path.join(METADATA_YAML))?;
    let mut bag = Bag::default();
    let mut storages: Vec<&str> = vec![];
    let (mut file_z, mut message_z) = (false, compression == Compression::Message);
    for p in &paths {
        let (f, storage, whole, info) = read_file(p, &meta, compression)?;
        if !storages.contains(&storage) {
            storages.push(storage);
        }
        file_z |= whole;
        message_z |= info.compressed_messages > 0;
        bag.files.push(f);
    }
    bag.paths = paths;
    bag.storage = storages.join(", ");
    bag.compression = match (file_z, message_z) {
        (true, true) => "zstd file, zstd message",
        (true, false) => "zstd file",
        (false, true) => "zstd message",
        (false, false) => "",
    }
    .into();
    Ok(bag)
}

/// The first `n` bytes of a file (fewer if it is shorter).
fn head(path: &Path, n: usize) -> Result<Vec<u8>> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut out = vec![];
    f.take(n as u64)
        .read_to_end(&mut out)
        .map_err(|e| Error::io(path, e))?;
    Ok(out)
}

/// Reads one storage file: its content, its storage, whether it was compressed whole, and
/// what a database held.
fn read_file(
    path: &Path,
    meta: &Metadata,
    compression: Compression,
) -> Result<(McapFile, &'static str, bool, Db3Info)> {
    let blobs = if compression == Compression::Message {
        Blobs::Zstd
    } else {
        Blobs::Sniff
    };
    let start = head(path, 16)?;
    let named_zstd = path.extension().is_some_and(|x| x == "zstd");
    // A file still open when a FILE-mode recording stopped was never compressed.
    let plain = start.starts_with(SQLITE_MAGIC) || start.starts_with(MCAP_MAGIC);
    if start.starts_with(&ZSTD_MAGIC)
        || (!plain && (named_zstd || compression == Compression::File))
    {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let bytes = db3::zstd_decompress(&bytes, MAX_DATABASE).map_err(|m| {
            Error::parse(path, format!("bad zstd file (compression_mode FILE): {m}"))
        })?;
        if bytes.starts_with(SQLITE_MAGIC) {
            let (f, info) = db3::parse_db3(bytes, path, blobs)?;
            return Ok((f, "sqlite3", true, info));
        }
        if bytes.starts_with(MCAP_MAGIC) {
            let f = message_zstd(mcap::parse_mcap(&bytes, path)?, path, compression)?;
            return Ok((f, "mcap", true, Db3Info::default()));
        }
        return Err(Error::parse(
            path,
            "decompressed, it is neither a SQLite database (.db3) nor an MCAP file",
        ));
    }
    let db3_named = path.extension().is_some_and(|x| x == "db3");
    if start.starts_with(SQLITE_MAGIC)
        || (!start.starts_with(MCAP_MAGIC) && (db3_named || meta.storage_identifier == "sqlite3"))
    {
        let (f, info) = db3::read_db3(path, blobs)?;
        return Ok((f, "sqlite3", false, info));
    }
    let f = message_zstd(mcap::read_mcap(path)?, path, compression)?;
    Ok((f, "mcap", false, Db3Info::default()))
}

/// An MCAP file's messages, decompressed when rosbag2 compressed each one.
fn message_zstd(mut f: McapFile, path: &Path, compression: Compression) -> Result<McapFile> {
    if compression != Compression::Message {
        return Ok(f);
    }
    for (k, m) in f.messages.iter_mut().enumerate() {
        m.data = db3::zstd_decompress(&m.data, db3::MAX_MESSAGE).map_err(|e| {
            Error::parse(
                path,
                format!("message {k}: bad zstd message (compression_mode MESSAGE): {e}"),
            )
        })?;
    }
    Ok(f)
}

#[cfg(test)]
#[path = "rosbag2_tests.rs"]
mod tests;
