//! A small reader of MCAP files (the default storage of ROS 2 bags): a linear scan of the
//! records after the magic, into chunks, collecting schemas, channels and messages. Chunk
//! compression `""` (none), `lz4` (LZ4 frames, `lz4_flex`) and `zstd` (ruzstd, the default of
//! `ros2 bag record --storage mcap`) are read; any other is an error naming it. Chunk CRCs are checked when the writer set them. Summary, index,
//! attachment and metadata records are skipped. A file that ends without a footer (an
//! interrupted recording) is read up to its last complete record and flagged as truncated.
//!
//! Hand-written rather than the `mcap` crate (issue 19): with the features that read compressed
//! chunks it brings the C `lz4-sys` and `zstd-sys` into the `--no-default-features` build, and
//! without them it cannot read lz4 or zstd bags. Its speed edge was mostly its CRC; this reader
//! uses the same `crc32fast` and `lz4_flex`.

use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The 8 bytes at the start and end of every MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A schema record: the message type of a channel.
#[derive(Clone, Debug, PartialEq)]
pub struct Schema {
    /// Schema id.
    pub id: u16,
    /// Type name, e.g. `sensor_msgs/msg/Image`.
    pub name: String,
    /// Encoding of `data`, e.g. `ros2msg`.
    pub encoding: String,
    /// The definition text.
    pub data: Vec<u8>,
}

/// A channel record: a topic with its message encoding and schema.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// Channel id.
    pub id: u16,
    /// Schema id (0 = none).
    pub schema_id: u16,
    /// Topic name.
    pub topic: String,
    /// Message encoding, e.g. `cdr`.
    pub message_encoding: String,
}

/// One message record.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    /// Channel id.
    pub channel_id: u16,
    /// Publisher's sequence number.
    pub sequence: u32,
    /// Time the recorder logged it, nanoseconds.
    pub log_time: u64,
    /// Time it was published, nanoseconds.
    pub publish_time: u64,
    /// Serialised message.
    pub data: Vec<u8>,
}

/// Everything a linear scan of an MCAP file found.
#[derive(Clone, Debug, Default)]
pub struct McapFile {
    /// The header's profile (`ros2` for ROS 2 bags).
    pub profile: String,
    /// The header's library string.
    pub library: String,
    /// Schemas by id.
    pub schemas: BTreeMap<u16, Schema>,
    /// Channels by id.
    pub channels: BTreeMap<u16, Channel>,
    /// Messages in file order (not necessarily time order).
    pub messages: Vec<Message>,
    /// Chunks read, by compression (`""` = none).
    pub chunks: BTreeMap<String, usize>,
    /// The file ended without a footer (its last complete record was read).
    pub truncated: bool,
}

impl McapFile {
    /// The channel a message was sent on.
    pub fn channel(&self, id: u16) -> Option<&Channel> {
        self.channels.get(&id)
    }

    /// The schema name of a channel (`""` when it has none).
    pub fn schema_name(&self, channel: &Channel) -> &str {
        self.schemas
            .get(&channel.schema_id)
            .map(|s| s.name.as_str())
            .unwrap_or("")
    }
}

/// Reads and scans an MCAP file.
pub fn read_mcap(path: impl AsRef<Path>) -> Result<McapFile> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_mcap(&bytes, path)
}

/// Scans MCAP bytes; errors name `path`.
pub fn parse_mcap(bytes: &[u8], path: &Path) -> Result<McapFile> {
    let path = path.to_path_buf();
    if bytes.len() < MAGIC.len() || &bytes[..8] != MAGIC {
        let hint = if bytes.starts_with(b"SQLite format 3") {
            " (this is a SQLite .db3 bag; convert it with `ros2 bag convert` to the mcap storage)"
        } else {
            ""
        };
        return Err(Error::parse(
            &path,
            format!("not an MCAP file: it does not start with the MCAP magic{hint}"),
        ));
    }
    let mut out = McapFile::default();
    let mut pos = 8;
    let mut footer = false;
    while pos < bytes.len() {
        if bytes.len() - pos == 8 && &bytes[pos..] == MAGIC {
            break;
        }
        let Some((op, body, next)) = record_at(bytes, pos) else {
            out.truncated = true;
            break;
        };
        let ctx = Ctx {
            path: &path,
            offset: pos,
        };
        match op {
            0x01 => {
                let mut r = Reader::new(body, ctx);
                out.profile = r.string()?;
                out.library = r.string()?;
            }
            0x02 => {
                footer = true;
                pos = next;
                break;
            }
            0x06 => read_chunk(body, ctx, &mut out)?,
            _ => read_record(op, body, ctx, &mut out)?,
        }
        pos = next;
    }
    if !footer {
        out.truncated = true;
    }
    let _ = pos;
    Ok(out)
}

/// Opcode, body and next offset of the record at `pos`, or `None` if it is cut off.
fn record_at(bytes: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let head = bytes.get(pos..pos + 9)?;
    let len = u64::from_le_bytes(head[1..9].try_into().ok()?);
    let start = pos + 9;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    Some((head[0], bytes.get(start..end)?, end))
}

/// Where a record is, for error messages.
#[derive(Clone, Copy)]
struct Ctx<'a> {
    path: &'a PathBuf,
    offset: usize,
}

impl Ctx<'_> {
    fn err(&self, msg: impl std::fmt::Display) -> Error {
        Error::parse(self.path, format!("record at byte {}: {msg}", self.offset))
    }
}

/// Little-endian field reader over one record body.
struct Reader<'a> {
    b: &'a [u8],
    p: usize,
    ctx: Ctx<'a>,
}

impl<'a> Reader<'a> {
    fn new(b: &'a [u8], ctx: Ctx<'a>) -> Self {
        Reader { b, p: 0, ctx }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self
            .p
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| {
                self.ctx
                    .err(format!("field of {n} bytes runs past the record"))
            })?;
        let s = &self.b[self.p..end];
        self.p = end;
        Ok(s)
    }
    fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn string(&mut self) -> Result<String> {
        let n = self.u32()? as usize;
        let s = self.take(n)?;
        String::from_utf8(s.to_vec()).map_err(|_| self.ctx.err("string is not UTF-8"))
    }
    fn rest(&mut self) -> &'a [u8] {
        let s = &self.b[self.p..];
        self.p = self.b.len();
        s
    }
}

/// Schema, channel and message records (inside or outside chunks); others are skipped.
fn read_record(op: u8, body: &[u8], ctx: Ctx, out: &mut McapFile) -> Result<()> {
    let mut r = Reader::new(body, ctx);
    match op {
        0x03 => {
            let id = r.u16()?;
            let name = r.string()?;
            let encoding = r.string()?;
            let n = r.u32()? as usize;
            let data = r.take(n)?.to_vec();
            out.schemas.insert(
                id,
                Schema {
                    id,
                    name,
                    encoding,
                    data,
                },
            );
        }
        0x04 => {
            let id = r.u16()?;
            let schema_id = r.u16()?;
            let topic = r.string()?;
            let message_encoding = r.string()?;
            out.channels.insert(
                id,
                Channel {
                    id,
                    schema_id,
                    topic,
                    message_encoding,
                },
            );
        }
        0x05 => {
            let channel_id = r.u16()?;
            let sequence = r.u32()?;
            let log_time = r.u64()?;
            let publish_time = r.u64()?;
            out.messages.push(Message {
                channel_id,
                sequence,
                log_time,
                publish_time,
                data: r.rest().to_vec(),
            });
        }
        _ => {}
    }
    Ok(())
}

/// A chunk: decompress, check the CRC, read the records inside.
fn read_chunk(body: &[u8], ctx: Ctx, out: &mut McapFile) -> Result<()> {
    let mut r = Reader::new(body, ctx);
    let _start = r.u64()?;
    let _end = r.u64()?;
    let size = r.u64()?;
    let crc = r.u32()?;
    let compression = r.string()?;
    let n = r.u64()?;
    let data = r.take(usize::try_from(n).unwrap_or(usize::MAX))?;
    let size = usize::try_from(size).map_err(|_| ctx.err("chunk size does not fit in memory"))?;
    let raw = match compression.as_str() {
        "" => data.to_vec(),
        "lz4" => super::lz4::decompress_frame(data, size)
            .map_err(|m| ctx.err(format!("lz4 chunk: {m}")))?,
        "zstd" => super::zstd::decompress(data, size)
            .map_err(|m| ctx.err(format!("zstd chunk: {m}")))?,
        other => {
            return Err(ctx.err(format!(
                "chunk compression `{other}` is not supported by this build (supported: none, lz4, zstd); \
                 decompress the bag first, e.g. `mcap decompress IN.mcap -o OUT.mcap` (the mcap CLI)"
            )))
        }
    };
    if raw.len() != size {
        return Err(ctx.err(format!(
            "chunk holds {} bytes after decompression, its header says {size}",
            raw.len()
        )));
    }
    if crc != 0 {
        let got = crc32(&raw);
        if got != crc {
            return Err(ctx.err(format!(
                "chunk CRC mismatch (stored {crc:08x}, computed {got:08x}): the file is corrupt"
            )));
        }
    }
    *out.chunks.entry(compression).or_default() += 1;
    let mut pos = 0;
    while pos < raw.len() {
        let inner = Ctx {
            path: ctx.path,
            offset: ctx.offset,
        };
        let (op, rec, next) = record_at(&raw, pos)
            .ok_or_else(|| inner.err(format!("record at chunk byte {pos} runs past the chunk")))?;
        read_record(op, rec, inner, out)?;
        pos = next;
    }
    Ok(())
}

/// CRC-32 (IEEE, as zlib and MCAP use): `crc32fast` (SIMD, ~10× the table CRC this was;
/// issue 19).
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn rejects_other_files_and_flags_truncation() {
        let p = Path::new("x.mcap");
        let e = parse_mcap(b"SQLite format 3\0....", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.mcap") && e.contains("db3"), "{e}");
        // Magic, a header record, then a record cut off.
        let mut b = MAGIC.to_vec();
        b.push(0x01);
        b.extend_from_slice(&8u64.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.push(0x05);
        b.extend_from_slice(&100u64.to_le_bytes());
        let f = parse_mcap(&b, p).unwrap();
        assert!(f.truncated && f.messages.is_empty());
    }

    /// Record bodies (and whole files) with the offsets of their size fields.
    #[derive(Default)]
    struct Buf {
        b: Vec<u8>,
        fields: Vec<(usize, usize)>,
    }

    impl Buf {
        fn u16(&mut self, v: u16) -> &mut Self {
            self.b.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn u32(&mut self, v: u32) -> &mut Self {
            self.b.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn u64(&mut self, v: u64) -> &mut Self {
            self.b.extend_from_slice(&v.to_le_bytes());
            self
        }
        /// A u32-length-prefixed string or byte field.
        fn str(&mut self, v: &[u8]) -> &mut Self {
            self.fields.push((self.b.len(), 4));
            self.u32(v.len() as u32);
            self.b.extend_from_slice(v);
            self
        }
        /// A record: opcode, u64 length, `body` (its fields kept, shifted).
        fn record(&mut self, op: u8, body: &Buf) -> &mut Self {
            self.b.push(op);
            self.fields.push((self.b.len(), 8));
            self.u64(body.b.len() as u64);
            let at = self.b.len();
            self.fields
                .extend(body.fields.iter().map(|&(o, w)| (at + o, w)));
            self.b.extend_from_slice(&body.b);
            self
        }
    }

    fn message(channel: u16, seq: u32, data: &[u8]) -> Buf {
        let mut m = Buf::default();
        m.u16(channel)
            .u32(seq)
            .u64(1_000 + seq as u64)
            .u64(2_000 + seq as u64);
        m.b.extend_from_slice(data);
        m
    }

    /// A chunk of `records` compressed with `compression` (lz4 and zstd: one stored/raw block),
    /// with the CRC or 0; the fields inside are kept for an uncompressed chunk only.
    fn chunk(records: &Buf, compression: &str, with_crc: bool) -> Buf {
        let raw = &records.b;
        let data = match compression {
            "" => raw.clone(),
            "lz4" => {
                let mut f = FRAME_LZ4.to_vec();
                f.extend_from_slice(&(0x8000_0000u32 | raw.len() as u32).to_le_bytes());
                f.extend_from_slice(raw);
                f.extend_from_slice(&0u32.to_le_bytes());
                f
            }
            _ => {
                assert!(raw.len() < 256);
                let mut f = vec![0x28, 0xB5, 0x2F, 0xFD, 0x20, raw.len() as u8];
                f.extend_from_slice(&((raw.len() as u32) << 3 | 1).to_le_bytes()[..3]);
                f.extend_from_slice(raw);
                f
            }
        };
        let mut c = Buf::default();
        c.u64(1_000).u64(2_000);
        c.fields.push((c.b.len(), 8));
        c.u64(raw.len() as u64)
            .u32(if with_crc { crc32(raw) } else { 0 })
            .str(compression.as_bytes());
        c.fields.push((c.b.len(), 8));
        c.u64(data.len() as u64);
        if compression.is_empty() {
            let at = c.b.len();
            c.fields
                .extend(records.fields.iter().map(|&(o, w)| (at + o, w)));
        }
        c.b.extend_from_slice(&data);
        c
    }

    /// An LZ4 frame header: magic, FLG (version 1), BD, HC (the descriptor's checksum, which
    /// `lz4_flex` checks).
    const FRAME_LZ4: [u8; 7] = [0x04, 0x22, 0x4D, 0x18, 0x40, 0x40, 0xC0];

    /// A small valid MCAP: header, schema and channel in a chunk, messages in plain (with and
    /// without CRC), lz4 and zstd chunks and outside them, data end, footer; with its size fields.
    fn small_mcap() -> Buf {
        let mut f = Buf::default();
        f.b.extend_from_slice(MAGIC);
        let mut h = Buf::default();
        h.str(b"ros2").str(b"ssgrasp test");
        f.record(0x01, &h);
        let mut sc = Buf::default();
        sc.u16(1)
            .str(b"sensor_msgs/msg/JointState")
            .str(b"ros2msg")
            .str(b"float64[] position");
        let mut ch = Buf::default();
        ch.u16(3).u16(1).str(b"/joint_states").str(b"cdr").u32(0);
        let mut first = Buf::default();
        first
            .record(0x03, &sc)
            .record(0x04, &ch)
            .record(0x05, &message(3, 0, b"\0\x01\0\0abcd"));
        f.record(0x06, &chunk(&first, "", false));
        for (k, (compression, crc)) in [("", true), ("lz4", false), ("zstd", false)]
            .into_iter()
            .enumerate()
        {
            let mut r = Buf::default();
            r.record(0x05, &message(3, 1 + k as u32, b"\0\x01\0\0wxyz"));
            f.record(0x06, &chunk(&r, compression, crc));
        }
        f.record(0x05, &message(3, 9, b"\0\x01\0\0outside"));
        let mut end = Buf::default();
        end.u32(0);
        f.record(0x0F, &end);
        let mut footer = Buf::default();
        footer.u64(0).u64(0).u32(0);
        f.record(0x02, &footer);
        f.b.extend_from_slice(MAGIC);
        f
    }

    /// Seeded corruptions of a small MCAP built here (every record, string, chunk and inner
    /// record length set to 0, 2^31, 2^32−1, 2^64−1 and random mixes of truncations, bit
    /// flips and aligned words) and, fewer, of the lz4 and zstd fixtures: every scan is Ok or
    /// an Err naming the file.
    #[test]
    fn mutated_files_are_errors_naming_the_file() {
        use crate::rng::mutate::mutants;
        let valid = small_mcap();
        let p = Path::new("bags/crafted.mcap");
        let f = parse_mcap(&valid.b, p).unwrap();
        assert!(!f.truncated);
        assert_eq!(f.messages.len(), 5);
        assert_eq!(f.chunks.values().sum::<usize>(), 4);
        assert_eq!(
            f.schema_name(f.channel(3).unwrap()),
            "sensor_msgs/msg/JointState"
        );
        let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let lz4 = std::fs::read(fixtures.join("session_lz4.mcap")).unwrap();
        let zstd = std::fs::read(fixtures.join("session_zstd.mcap")).unwrap();
        let (mut tried, mut errors) = (0, 0);
        let none = vec![];
        let inputs = [
            (&valid.b, &valid.fields, 10_000),
            (&lz4, &none, 300),
            (&zstd, &none, 300),
        ];
        for (k, (bytes, fields, n)) in inputs.into_iter().enumerate() {
            for m in mutants(bytes, fields, 41 + k as u64, n) {
                tried += 1;
                if let Err(e) = parse_mcap(&m, p) {
                    errors += 1;
                    let e = e.to_string();
                    assert!(e.contains("crafted.mcap"), "{e}");
                }
            }
        }
        eprintln!("mcap: {tried} malformed inputs, {errors} errors, 0 panics");
    }

    #[test]
    fn chunks_declaring_huge_sizes_are_errors() {
        for compression in ["", "lz4", "zstd"] {
            let mut r = Buf::default();
            r.record(0x05, &message(1, 0, b"data"));
            let mut c = chunk(&r, compression, false);
            c.b[16..24].copy_from_slice(&(1u64 << 40).to_le_bytes());
            let mut f = Buf::default();
            f.b.extend_from_slice(MAGIC);
            f.record(0x06, &c);
            let e = parse_mcap(&f.b, Path::new("big.mcap"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("big.mcap") && e.contains("chunk"),
                "{compression}: {e}"
            );
        }
    }
}
