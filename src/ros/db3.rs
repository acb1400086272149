//! A reader of rosbag2's SQLite storage (`.db3`, the default of ROS 2 Humble): the tables
//! `topics` (id, name, type, serialization_format, …) and `messages` (id, topic_id, timestamp,
//! data) into the same [`McapFile`] the MCAP reader gives, so that the import matches and
//! reports both storages alike. Humble's schema (version 3) and Jazzy's (version 4: a
//! `type_description_hash` column and a `message_definitions` table) both load; only the columns
//! named above are read.
//!
//! A db3 bag holds no message schemas: each topic's `type` (e.g. `sensor_msgs/msg/Image`)
//! becomes the name of its channel's schema, as an MCAP bag written by rosbag2 names it.
//! Messages are kept in storage order (`messages.id`), so the import counts what was stored out
//! of time order as it does for MCAP; `timestamp` (the recorder's receive time) is the log time.
//!
//! Compression as rosbag2 writes it: `compression_mode: FILE` (the whole database zstd-compressed,
//! `*.db3.zstd`: decompressed into memory and opened there) and `MESSAGE` (each blob a zstd frame).
//! A file cut short of the size its SQLite header gives, a corrupt or locked database, missing
//! tables or columns, a message of an unknown topic and bad zstd are errors naming the file.

use super::mcap::{Channel, McapFile, Message, Schema};
use crate::error::{Error, Result};
use rusqlite::{Connection, ErrorCode, OpenFlags};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The 16 bytes at the start of every SQLite database.
pub const SQLITE_MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// The 4 bytes at the start of every zstd frame.
pub const ZSTD_MAGIC: [u8; 4] = [0x28, 0xb5, 0x2f, 0xfd];

/// Largest decompressed size of one message blob (`compression_mode: MESSAGE`).
pub const MAX_MESSAGE: usize = 1 << 30;

/// Largest decompressed size of one database (`compression_mode: FILE`).
pub const MAX_DATABASE: usize = 1 << 36;

/// How the message blobs of a database are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blobs {
    /// Each blob one zstd frame (rosbag2's `compression_mode: MESSAGE`).
    Zstd,
    /// A blob starting with the zstd magic is decompressed, others are taken as they are
    /// (serialised CDR starts with its encapsulation header, never with that magic), as for a
    /// .db3 given without its metadata.yaml.
    Sniff,
}

/// What a database held besides its messages.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Db3Info {
    /// The `schema` table's `schema_version` (none before Humble).
    pub schema_version: Option<i64>,
    /// Blobs that were zstd frames.
    pub compressed_messages: usize,
}

/// Reads the rosbag2 database at `path`.
pub fn read_db3(path: &Path, blobs: Blobs) -> Result<(McapFile, Db3Info)> {
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    let mut head = [0u8; 100];
    let n = {
        use std::io::Read;
        let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut n = 0;
        while n < head.len() {
            match f.read(&mut head[n..]).map_err(|e| Error::io(path, e))? {
                0 => break,
                k => n += k,
            }
        }
        n
    };
    check_header(&head[..n], len, path)?;
    let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    let conn = Connection::open_with_flags(path, flags).map_err(|e| sql_err(path, "open", e))?;
    conn.busy_timeout(std::time::Duration::from_secs(1))
        .map_err(|e| sql_err(path, "open", e))?;
    load(&conn, path, blobs)
}

/// Reads a rosbag2 database held in memory (a decompressed `*.db3.zstd`); errors name `path`.
pub fn parse_db3(mut bytes: Vec<u8>, path: &Path, blobs: Blobs) -> Result<(McapFile, Db3Info)> {
    check_header(&bytes, bytes.len() as u64, path)?;
    // A database last written in WAL mode opens from memory only as a rollback-journal one.
    if bytes[18] == 2 && bytes[19] == 2 {
        bytes[18] = 1;
        bytes[19] = 1;
    }
    let mut conn = Connection::open_in_memory().map_err(|e| sql_err(path, "open", e))?;
    let len = bytes.len();
    conn.deserialize_read_exact(rusqlite::MAIN_DB, &bytes[..], len, true)
        .map_err(|e| sql_err(path, "open", e))?;
    drop(bytes);
    load(&conn, path, blobs)
}

/// Checks the SQLite header `head` (the file's first bytes) of a file of `len` bytes: the
/// magic, and that the file is as long as the pages the header counts.
fn check_header(head: &[u8], len: u64, path: &Path) -> Result<()> {
    if !head.starts_with(SQLITE_MAGIC) {
        let what = if head.is_empty() {
            "the file is empty".to_string()
        } else if SQLITE_MAGIC.starts_with(head) {
            format!("truncated: {len} bytes, within SQLite's header")
        } else {
            "it does not start with the SQLite magic".to_string()
        };
        return Err(Error::parse(
            path,
            format!("not a SQLite database ({what})"),
        ));
    }
    if head.len() < 100 {
        return Err(Error::parse(
            path,
            format!("truncated SQLite database: {len} bytes, shorter than its 100-byte header"),
        ));
    }
    let page = match u16::from_be_bytes([head[16], head[17]]) {
        1 => 65536,
        p => p as u64,
    };
    if !(512..=65536).contains(&page) || !page.is_power_of_two() {
        return Err(Error::parse(
            path,
            format!("corrupt SQLite database: page size {page} in its header"),
        ));
    }
    let be = |at: usize| u32::from_be_bytes([head[at], head[at + 1], head[at + 2], head[at + 3]]);
    let pages = be(28) as u64;
    // The header's page count holds when its change counter equals its version-valid-for.
    let counted = pages > 0 && be(24) == be(92);
    if (counted && pages * page > len) || (!counted && !len.is_multiple_of(page)) {
        let want = if counted {
            format!(
                "its header counts {pages} pages of {page} bytes ({} bytes)",
                pages * page
            )
        } else {
            format!("not a whole number of {page}-byte pages")
        };
        return Err(Error::parse(
            path,
            format!("truncated SQLite database: {len} bytes, {want} (an interrupted copy or recording?)"),
        ));
    }
    Ok(())
}

/// An SQLite error while doing `what` in the database at `path`, said in the bag's terms.
fn sql_err(path: &Path, what: &str, e: rusqlite::Error) -> Error {
    let why = match e.sqlite_error_code() {
        Some(ErrorCode::NotADatabase) => "not a SQLite database".to_string(),
        Some(ErrorCode::DatabaseCorrupt) => {
            "the database is corrupt or truncated (an interrupted copy or recording?)".to_string()
        }
        Some(ErrorCode::DatabaseBusy | ErrorCode::DatabaseLocked) => {
            "the database is locked by another process (is a recording still writing it?)"
                .to_string()
        }
        Some(ErrorCode::CannotOpen) => "the database cannot be opened".to_string(),
        _ => return Error::parse(path, format!("SQLite ({what}): {e}")),
    };
    Error::parse(path, format!("{why} (SQLite, {what}: {e})"))
}

/// The names of the tables in the database.
fn tables(conn: &Connection, path: &Path) -> Result<BTreeSet<String>> {
    let err = |e| sql_err(path, "reading its tables", e);
    let mut st = conn
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
        .map_err(err)?;
    let names = st
        .query_map([], |r| r.get::<_, String>(0))
        .map_err(err)?
        .collect::<rusqlite::Result<_>>()
        .map_err(err)?;
    Ok(names)
}

/// The column names of `table`.
fn columns(conn: &Connection, path: &Path, table: &str) -> Result<BTreeSet<String>> {
    let err = |e| sql_err(path, &format!("reading the columns of `{table}`"), e);
    let mut st = conn
        .prepare(&format!("PRAGMA table_info({table})"))
        .map_err(err)?;
    let names = st
        .query_map([], |r| r.get::<_, String>(1))
        .map_err(err)?
        .collect::<rusqlite::Result<_>>()
        .map_err(err)?;
    Ok(names)
}

/// Fails unless `table` has every column of `need`.
fn require_columns(conn: &Connection, path: &Path, table: &str, need: &[&str]) -> Result<()> {
    let have = columns(conn, path, table)?;
    let missing: Vec<&str> = need
        .iter()
        .copied()
        .filter(|c| !have.contains(*c))
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    Err(Error::parse(
        path,
        format!("not a rosbag2 database: its `{table}` table has no column {missing:?} (its columns: {have:?})"),
    ))
}

/// Reads the topics and messages of an open rosbag2 database.
fn load(conn: &Connection, path: &Path, blobs: Blobs) -> Result<(McapFile, Db3Info)> {
    let tables = tables(conn, path)?;
    for t in ["topics", "messages"] {
        if !tables.contains(t) {
            return Err(Error::parse(
                path,
                format!("not a rosbag2 database: it has no `{t}` table (its tables: {tables:?})"),
            ));
        }
    }
    require_columns(
        conn,
        path,
        "topics",
        &["id", "name", "type", "serialization_format"],
    )?;
    require_columns(
        conn,
        path,
        "messages",
        &["id", "topic_id", "timestamp", "data"],
    )?;
    let mut info = Db3Info::default();
    if tables.contains("schema") {
        // Informational only: a schema table without the version is not an error.
        info.schema_version = conn
            .query_row("SELECT max(schema_version) FROM schema", [], |r| {
                r.get::<_, Option<i64>>(0)
            })
            .ok()
            .flatten();
    }
    let mut out = McapFile {
        profile: "ros2".into(),
        library: "rosbag2 sqlite3".into(),
        ..McapFile::default()
    };
    read_topics(conn, path, &mut out)?;
    read_messages(conn, path, blobs, &mut out, &mut info)?;
    Ok((out, info))
}

/// The `topics` table as channels, with a schema per message type.
fn read_topics(conn: &Connection, path: &Path, out: &mut McapFile) -> Result<()> {
    let err = |e| sql_err(path, "reading the topics table", e);
    let mut st = conn
        .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
        .map_err(err)?;
    let rows = st
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, String>(3)?,
            ))
        })
        .map_err(err)?;
    let mut schema_ids: BTreeMap<String, u16> = BTreeMap::new();
    for row in rows {
        let (id, topic, kind, format) = row.map_err(err)?;
        let id = u16::try_from(id).map_err(|_| {
            Error::parse(
                path,
                format!("topic `{topic}`: id {id} is out of range (0–65535)"),
            )
        })?;
        let next = schema_ids.len() + 1;
        let schema_id = match schema_ids.get(&kind) {
            Some(&s) => s,
            None => {
                let s = u16::try_from(next)
                    .map_err(|_| Error::parse(path, "more than 65535 message types"))?;
                schema_ids.insert(kind.clone(), s);
                out.schemas.insert(
                    s,
                    Schema {
                        id: s,
                        name: kind,
                        encoding: String::new(),
                        data: vec![],
                    },
                );
                s
            }
        };
        out.channels.insert(
            id,
            Channel {
                id,
                schema_id,
                topic,
                message_encoding: format,
            },
        );
    }
    Ok(())
}

/// The `messages` table in storage order, each blob decompressed as `blobs` says.
fn read_messages(
    conn: &Connection,
    path: &Path,
    blobs: Blobs,
    out: &mut McapFile,
    info: &mut Db3Info,
) -> Result<()> {
    let err = |e| sql_err(path, "reading the messages table", e);
    let mut st = conn
        .prepare("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id")
        .map_err(err)?;
    let mut rows = st.query([]).map_err(err)?;
    while let Some(r) = rows.next().map_err(err)? {
        let id: i64 = r.get(0).map_err(err)?;
        let at = |what: String| Error::parse(path, format!("message {id}: {what}"));
        let topic_id: i64 = r.get(1).map_err(|e| at(format!("topic_id: {e}")))?;
        let channel_id = u16::try_from(topic_id)
            .ok()
            .filter(|c| out.channels.contains_key(c))
            .ok_or_else(|| {
                at(format!(
                    "topic_id {topic_id} is not in the topics table (its ids: {:?})",
                    out.channels.keys().collect::<Vec<_>>()
                ))
            })?;
        let topic = &out.channels[&channel_id].topic;
        let t: i64 = r
            .get(2)
            .map_err(|e| at(format!("{topic}: timestamp: {e}")))?;
        let log_time =
            u64::try_from(t).map_err(|_| at(format!("{topic}: negative timestamp {t}")))?;
        let mut data: Vec<u8> = r.get(3).map_err(|e| at(format!("{topic}: data: {e}")))?;
        let zstd = blobs == Blobs::Zstd || data.starts_with(&ZSTD_MAGIC);
        if zstd {
            data = zstd_decompress(&data, MAX_MESSAGE).map_err(|m| {
                at(format!(
                    "{topic}: bad zstd message (compression_mode MESSAGE): {m}"
                ))
            })?;
            info.compressed_messages += 1;
        }
        out.messages.push(Message {
            channel_id,
            sequence: 0,
            log_time,
            publish_time: log_time,
            data,
        });
    }
    Ok(())
}

/// Decodes the zstd frames of `data`, which must start with a zstd frame, failing past
/// `limit` bytes of output.
pub fn zstd_decompress(data: &[u8], limit: usize) -> std::result::Result<Vec<u8>, String> {
    if !data.starts_with(&ZSTD_MAGIC) {
        return Err("not zstd: it does not start with a zstd frame's magic".into());
    }
    super::zstd::decompress(data, limit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_name_what_is_wrong() {
        let p = Path::new("x.db3");
        let e = |h: &[u8], len: u64| check_header(h, len, p).unwrap_err().to_string();
        assert!(e(b"", 0).contains("empty"));
        assert!(e(b"SQLite fo", 9).contains("within SQLite's header"));
        assert!(e(b"\x89MCAP0\r\n", 8).contains("SQLite magic"));
        assert!(e(SQLITE_MAGIC, 16).contains("100-byte header"));
        let mut h = [0u8; 100];
        h[..16].copy_from_slice(SQLITE_MAGIC);
        h[16..18].copy_from_slice(&4096u16.to_be_bytes());
        h[28..32].copy_from_slice(&10u32.to_be_bytes());
        assert!(check_header(&h, 40960, p).is_ok());
        let m = e(&h, 8192);
        assert!(m.contains("truncated") && m.contains("10 pages"), "{m}");
        assert!(check_header(&h, 40961, p).is_ok());
        h[92] = 1; // the page count no longer holds: whole pages are all that is checked
        assert!(check_header(&h, 8192, p).is_ok());
        assert!(e(&h, 40961).contains("whole number"));
        h[16..18].copy_from_slice(&1000u16.to_be_bytes());
        assert!(e(&h, 40960).contains("page size 1000"));
    }

    #[test]
    fn zstd_errors_are_named_not_panics() {
        assert!(zstd_decompress(b"", 10).unwrap_err().contains("not zstd"));
        assert!(zstd_decompress(b"abcd", 10)
            .unwrap_err()
            .contains("not zstd"));
        let mut rng = crate::rng::Rng::new(5);
        for _ in 0..200 {
            let n = (rng.next_u64() % 64) as usize;
            let mut d = ZSTD_MAGIC.to_vec();
            d.extend((0..n).map(|_| rng.next_u64() as u8));
            let _ = zstd_decompress(&d, 1 << 20);
        }
    }
}
