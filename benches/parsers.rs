//! Our bag readers beside the crates that parse the same formats, on the same bytes in one run
//! (issue 19): MCAP (ours, `ssgrasp::ros::mcap::parse_mcap`, vs the `mcap` crate's
//! `MessageStream`, which decompresses with the C `lz4` and `zstd` libraries) and LZ4 frames
//! (ours, `ssgrasp::ros::lz4::decompress_frame`, now a bounded wrapper of `lz4_flex`, vs
//! `lz4_flex::frame::FrameDecoder` alone). `mcap` is a dev-dependency only, at the version
//! `rerun` already brings in.
//!
//! Inputs: the committed session fixtures (tests/fixtures/session*.mcap, written by the Python
//! `mcap` package) and a synthetic ~50 MB bag written here with the `mcap` crate's writer: 80
//! 640×480 16UC1 depth images (a tilted plane, boxes, holes, sensor noise) with 10 joint states
//! and 10 TF messages per image, uncompressed, lz4 and zstd. Both readers yield owned message
//! data and touch every message; both check chunk CRCs.
//!
//! `cargo bench --bench parsers -- --warm-up-time 1 --measurement-time 3`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::collections::BTreeMap;
use std::hint::black_box;
use std::io::{Cursor, Read, Write};
use std::path::Path;

const W: usize = 640;
const H: usize = 480;
const IMAGES: usize = 80;

/// xorshift64*: the bench's own deterministic noise.
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

/// One 16UC1 depth image in millimetres: a tilted table plane, a few boxes that move with `k`,
/// a band of zero (no return) pixels, and ±2 mm noise.
fn depth_image(k: usize, noise: &mut Noise) -> Vec<u8> {
    let mut out = Vec::with_capacity(W * H * 2);
    for y in 0..H {
        for x in 0..W {
            let mut d = 700.0 + 0.15 * x as f32 + 0.4 * y as f32;
            for b in 0..4 {
                let cx = 120 + 130 * b + (k * 3) % 40;
                let cy = 200 + 30 * b;
                if x.abs_diff(cx) < 40 && y.abs_diff(cy) < 50 {
                    d -= 30.0 + 10.0 * b as f32;
                }
            }
            let v = if x < 12 || (y > 400 && x > 560) {
                0
            } else {
                (d as i32 + (noise.next() % 5) as i32 - 2) as u16
            };
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// The image payloads, shared by the MCAP and LZ4 benches.
fn images() -> Vec<Vec<u8>> {
    let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
    (0..IMAGES).map(|k| depth_image(k, &mut noise)).collect()
}

/// A synthetic bag, written by the `mcap` crate with the given chunk compression.
fn synthetic_bag(images: &[Vec<u8>], compression: Option<mcap::Compression>) -> Vec<u8> {
    let opts = mcap::WriteOptions::new()
        .compression(compression)
        .profile("ros2");
    let mut w = opts.create(Cursor::new(Vec::new())).unwrap();
    let none = BTreeMap::new();
    let image_schema = w
        .add_schema("sensor_msgs/msg/Image", "ros2msg", b"# synthetic")
        .unwrap();
    let joint_schema = w
        .add_schema("sensor_msgs/msg/JointState", "ros2msg", b"# synthetic")
        .unwrap();
    let tf_schema = w
        .add_schema("tf2_msgs/msg/TFMessage", "ros2msg", b"# synthetic")
        .unwrap();
    let depth = w
        .add_channel(image_schema, "/camera/depth/image_raw", "cdr", &none)
        .unwrap();
    let joints = w
        .add_channel(joint_schema, "/joint_states", "cdr", &none)
        .unwrap();
    let tf = w.add_channel(tf_schema, "/tf", "cdr", &none).unwrap();
    let mut noise = Noise(42);
    let mut seq = 0u32;
    let mut put = |w: &mut mcap::Writer<_>, channel: u16, t: u64, data: &[u8]| {
        seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: seq,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&header, data).unwrap();
    };
    for (k, img) in images.iter().enumerate() {
        let t0 = k as u64 * 33_333_333;
        let mut msg = vec![0u8, 1, 0, 0]; // CDR little-endian encapsulation header
        msg.extend_from_slice(&[0u8; 60]); // stand-in for header, height, width, encoding, step
        msg.extend_from_slice(img);
        put(&mut w, depth, t0, &msg);
        for j in 0..10u64 {
            let t = t0 + j * 3_333_333;
            let joint: Vec<u8> = (0..300).map(|_| noise.next() as u8).collect();
            put(&mut w, joints, t, &joint);
            let tfm: Vec<u8> = (0..120).map(|_| noise.next() as u8).collect();
            put(&mut w, tf, t + 1, &tfm);
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Ours: every message's data, as the importer reads a bag.
fn ours_mcap(bytes: &[u8]) -> (usize, usize) {
    let file = ssgrasp::ros::mcap::parse_mcap(bytes, Path::new("bench.mcap")).unwrap();
    file.messages
        .iter()
        .fold((0, 0), |(n, b), m| (n + 1, b + black_box(&m.data).len()))
}

/// The `mcap` crate: every message's data through `MessageStream` (chunk CRCs checked).
fn crate_mcap(bytes: &[u8]) -> (usize, usize) {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .fold((0, 0), |(n, b), m| {
            (n + 1, b + black_box(&m.unwrap().data).len())
        })
}

fn bench_mcap(c: &mut Criterion) {
    let imgs = images();
    let mut inputs: Vec<(String, Vec<u8>)> = ["session", "session_lz4", "session_zstd"]
        .iter()
        .map(|name| {
            let path = format!("{}/tests/fixtures/{name}.mcap", env!("CARGO_MANIFEST_DIR"));
            (name.to_string(), std::fs::read(path).unwrap())
        })
        .collect();
    for (name, compression) in [
        ("synthetic_none", None),
        ("synthetic_lz4", Some(mcap::Compression::Lz4)),
        ("synthetic_zstd", Some(mcap::Compression::Zstd)),
    ] {
        inputs.push((name.to_string(), synthetic_bag(&imgs, compression)));
    }
    let mut group = c.benchmark_group("mcap");
    for (name, bytes) in &inputs {
        // Same messages from both readers.
        let (n, b) = ours_mcap(bytes);
        assert_eq!((n, b), crate_mcap(bytes), "{name}: readers disagree");
        eprintln!(
            "{name}: {} bytes on disk, {n} messages, {b} message bytes",
            bytes.len()
        );
        if bytes.len() > 4 << 20 {
            group.sample_size(10);
        } else {
            group.sample_size(50);
        }
        group.throughput(Throughput::Bytes(b as u64));
        group.bench_with_input(BenchmarkId::new("ours", name), bytes, |bch, bytes| {
            bch.iter(|| ours_mcap(bytes))
        });
        group.bench_with_input(BenchmarkId::new("mcap_crate", name), bytes, |bch, bytes| {
            bch.iter(|| crate_mcap(bytes))
        });
    }
    group.finish();
}

/// Four depth images (~2.5 MB) as one LZ4 frame, written by `lz4_flex` with the given blocks.
fn lz4_frame(
    raw: &[u8],
    size: lz4_flex::frame::BlockSize,
    mode: lz4_flex::frame::BlockMode,
) -> Vec<u8> {
    let info = lz4_flex::frame::FrameInfo::new()
        .block_size(size)
        .block_mode(mode)
        .content_checksum(true);
    let mut enc = lz4_flex::frame::FrameEncoder::with_frame_info(info, Vec::new());
    enc.write_all(raw).unwrap();
    enc.finish().unwrap()
}

fn bench_lz4(c: &mut Criterion) {
    use lz4_flex::frame::{BlockMode, BlockSize};
    let raw: Vec<u8> = images().into_iter().take(4).flatten().collect();
    let mut group = c.benchmark_group("lz4_frame");
    group.throughput(Throughput::Bytes(raw.len() as u64));
    for (name, size, mode) in [
        ("64k_linked", BlockSize::Max64KB, BlockMode::Linked),
        ("4m_independent", BlockSize::Max4MB, BlockMode::Independent),
    ] {
        let frame = lz4_frame(&raw, size, mode);
        eprintln!("lz4 {name}: {} -> {} bytes", raw.len(), frame.len());
        assert_eq!(
            ssgrasp::ros::lz4::decompress_frame(&frame, raw.len()).unwrap(),
            raw
        );
        let mut theirs = Vec::new();
        lz4_flex::frame::FrameDecoder::new(&frame[..])
            .read_to_end(&mut theirs)
            .unwrap();
        assert_eq!(theirs, raw);
        group.bench_with_input(BenchmarkId::new("ours", name), &frame, |bch, f| {
            bch.iter(|| ssgrasp::ros::lz4::decompress_frame(f, raw.len()).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("lz4_flex", name), &frame, |bch, f| {
            bch.iter(|| {
                let mut out = Vec::with_capacity(raw.len());
                lz4_flex::frame::FrameDecoder::new(&f[..])
                    .read_to_end(&mut out)
                    .unwrap();
                out
            })
        });
    }
    group.finish();
}

/// The CRC-32 of MCAP chunks alone (`ros::mcap::crc32`, over `crc32fast` as the crate's), on
/// the synthetic images, to see its share of an uncompressed or lz4 bag's time.
fn bench_crc(c: &mut Criterion) {
    let raw: Vec<u8> = images().into_iter().take(8).flatten().collect();
    let mut group = c.benchmark_group("crc32");
    group.throughput(Throughput::Bytes(raw.len() as u64));
    group.bench_function("ours", |bch| {
        bch.iter(|| ssgrasp::ros::mcap::crc32(black_box(&raw)))
    });
    group.finish();
}

criterion_group!(benches, bench_mcap, bench_lz4, bench_crc);
criterion_main!(benches);
