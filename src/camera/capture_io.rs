//! Capture directories: depth PNG16 files (uint16, `depth_scale` units per metre, 0 = no
//! return) plus `camera.json` with the intrinsics and each frame's pose, time and joints.
//!
//! ```json
//! { "width": 640, "height": 480, "fx": 540, "fy": 540, "cx": 319.5, "cy": 239.5,
//!   "depth_scale": 1000,
//!   "frames": [ { "file": "depth_000000.png", "timestamp": 0.0,
//!                 "T_world_cam": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "joints": [] } ] }
//! ```
//! `T_world_cam` is row-major, in the optical convention (x right, y down, z forward).

use super::{DepthFrame, Intrinsics};
use crate::error::{write_atomic, Error, Result};
use crate::math::{iso_from_rows, iso_to_rows};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Name of the index file in a capture directory.
pub const CAMERA_JSON: &str = "camera.json";
/// Depth PNG units per metre written by this crate (millimetres, Open3D's default).
pub const DEPTH_SCALE: f32 = 1000.0;
/// A median depth above this many metres means the depth_scale is almost surely wrong.
const MEDIAN_MAX_M: f32 = 20.0;
/// A median depth below this many metres means the depth_scale is almost surely wrong.
const MEDIAN_MIN_M: f32 = 0.01;

/// The content of `camera.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x in pixels.
    pub fx: f32,
    /// Focal length along y in pixels.
    pub fy: f32,
    /// Principal point x in pixels.
    pub cx: f32,
    /// Principal point y in pixels.
    pub cy: f32,
    /// PNG units per metre (1000 = millimetres).
    pub depth_scale: f32,
    /// One record per depth image.
    pub frames: Vec<FrameRecord>,
}

/// One frame of `camera.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameRecord {
    /// Depth PNG path, relative to the capture directory.
    pub file: String,
    /// Capture time in seconds.
    pub timestamp: f64,
    /// Camera pose in the world frame, row-major 4×4.
    #[serde(rename = "T_world_cam")]
    pub t_world_cam: [[f32; 4]; 4],
    /// Arm joint positions at capture, radians.
    #[serde(default)]
    pub joints: Vec<f32>,
}

impl CameraFile {
    /// An index with these intrinsics (depth_scale 1000) and frames.
    pub fn new(k: &Intrinsics, frames: Vec<FrameRecord>) -> Self {
        CameraFile {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            depth_scale: DEPTH_SCALE,
            frames,
        }
    }

    /// The intrinsics part.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        }
    }

    /// Writes the index as pretty JSON to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self).expect("camera.json serialises");
        write_atomic(path, json.as_bytes())
    }
}

impl FrameRecord {
    /// The record of `frame` stored in `file` (relative to the capture directory).
    pub fn new(file: &str, frame: &DepthFrame) -> Self {
        FrameRecord {
            file: file.to_string(),
            timestamp: frame.timestamp,
            t_world_cam: iso_to_rows(&frame.t_world_cam),
            joints: frame.joints.clone(),
        }
    }
}

/// Encodes depth in metres as a 16-bit grayscale PNG of millimetres (rounded to nearest).
pub fn encode_depth_png(width: u32, height: u32, depth: &[f32]) -> Result<Vec<u8>> {
    if depth.len() != width as usize * height as usize {
        return Err(Error::invalid(
            "depth image",
            format!("{} values for {width}×{height} pixels", depth.len()),
        ));
    }
    let mut raw = Vec::with_capacity(depth.len() * 2);
    for (i, &z) in depth.iter().enumerate() {
        let mm = (z * DEPTH_SCALE).round();
        if !(0.0..=65535.0).contains(&mm) {
            let (u, v) = (i % width as usize, i / width as usize);
            return Err(Error::invalid(
                "depth image",
                format!(
                    "pixel ({u}, {v}) = {z} m does not fit a PNG16 of millimetres (0 to 65.535 m)"
                ),
            ));
        }
        raw.extend_from_slice(&(mm as u16).to_be_bytes());
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let png_err =
        |e: png::EncodingError| Error::invalid("depth image", format!("PNG encoding failed: {e}"));
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(&raw).map_err(png_err)?;
    writer.finish().map_err(png_err)?;
    Ok(out)
}

/// Writes the frame's depth to `path` as a PNG16 of millimetres, atomically.
pub fn write_depth_png(path: &Path, frame: &DepthFrame) -> Result<()> {
    let k = &frame.intrinsics;
    let bytes = encode_depth_png(k.width, k.height, &frame.depth)
        .map_err(|e| Error::parse(path, e.to_string()))?;
    write_atomic(path, &bytes)
}

/// Reads a 16-bit grayscale depth PNG; returns width, height and depth in metres
/// (raw value / `depth_scale`, 0 = no return).
pub fn read_depth_png(path: &Path, depth_scale: f32) -> Result<(u32, u32, Vec<f32>)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let bad = |msg: String| Error::parse(path, msg);
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| bad(format!("not a readable PNG: {e}")))?;
    let (color, bits) = (reader.info().color_type, reader.info().bit_depth);
    if color != png::ColorType::Grayscale || bits != png::BitDepth::Sixteen {
        return Err(bad(format!(
            "depth PNG must be 16-bit grayscale, found {bits:?}-bit {color:?}"
        )));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| bad("image too large".into()))?;
    // Deflate packs at most 1032 bytes into one: a header asking for more is not this file's.
    let have = std::fs::metadata(path).map_or(0, |m| m.len()) as usize;
    if size > have.saturating_mul(1032).max(1 << 16) {
        let (w, h) = (reader.info().width, reader.info().height);
        return Err(bad(format!(
            "the header's {w}×{h} image needs {size} bytes, more than the file's {have} bytes can hold"
        )));
    }
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(format!("PNG data is corrupt: {e}")))?;
    let (w, h) = (info.width, info.height);
    let depth = buf[..w as usize * h as usize * 2]
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]) as f32 / depth_scale)
        .collect();
    Ok((w, h, depth))
}

/// Writes a capture directory frame by frame; `camera.json` is rewritten (atomically) after
/// each frame, so an interrupted run leaves a readable directory.
#[derive(Debug)]
pub struct CaptureWriter {
    dir: PathBuf,
    index: CameraFile,
}

impl CaptureWriter {
    /// Starts a capture in `dir` (created if needed) with these intrinsics.
    pub fn new(dir: impl Into<PathBuf>, intrinsics: &Intrinsics) -> Result<Self> {
        intrinsics
            .validate()
            .map_err(|m| Error::invalid("intrinsics", m))?;
        Ok(CaptureWriter {
            dir: dir.into(),
            index: CameraFile::new(intrinsics, vec![]),
        })
    }

    /// Number of frames written.
    pub fn len(&self) -> usize {
        self.index.frames.len()
    }

    /// True before the first frame.
    pub fn is_empty(&self) -> bool {
        self.index.frames.is_empty()
    }

    /// Writes `frame` as the next `depth_NNNNNN.png` and updates `camera.json`; returns the
    /// PNG's path.
    pub fn push(&mut self, frame: &DepthFrame) -> Result<PathBuf> {
        let k = self.index.intrinsics();
        if frame.intrinsics != k {
            return Err(Error::invalid(
                "capture frame",
                format!(
                    "intrinsics {:?} differ from the capture's {k:?}",
                    frame.intrinsics
                ),
            ));
        }
        let name = format!("depth_{:06}.png", self.index.frames.len());
        let path = self.dir.join(&name);
        write_depth_png(&path, frame)?;
        self.index.frames.push(FrameRecord::new(&name, frame));
        self.index.write(&self.dir.join(CAMERA_JSON))?;
        Ok(path)
    }
}

/// Writes `frames` (all with the same intrinsics) as a capture directory.
pub fn write_captures(dir: &Path, frames: &[DepthFrame]) -> Result<()> {
    let k = frames.first().map(|f| f.intrinsics).unwrap_or_default();
    let mut w = CaptureWriter::new(dir, &k)?;
    if frames.is_empty() {
        return w.index.write(&dir.join(CAMERA_JSON));
    }
    for f in frames {
        w.push(f)?;
    }
    Ok(())
}

/// A capture directory loaded and validated.
#[derive(Clone, Debug)]
pub struct Captures {
    /// The directory it was read from.
    pub dir: PathBuf,
    /// Intrinsics shared by all frames.
    pub intrinsics: Intrinsics,
    /// PNG units per metre from `camera.json`.
    pub depth_scale: f32,
    /// The frames in file order, depth in metres.
    pub frames: Vec<DepthFrame>,
}

impl Captures {
    /// Loads `dir/camera.json` and every depth PNG it lists, validating intrinsics, poses,
    /// joints, image sizes and the plausibility of the depth unit.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref();
        let json_path = dir.join(CAMERA_JSON);
        let text = std::fs::read_to_string(&json_path).map_err(|e| Error::io(&json_path, e))?;
        let index = parse_camera_json(&json_path, &text)?;
        let k = index.intrinsics();
        let mut frames = Vec::with_capacity(index.frames.len());
        for (i, rec) in index.frames.iter().enumerate() {
            let field = |name: &str, msg: String| {
                Error::parse(&json_path, format!("frames[{i}].{name}: {msg}"))
            };
            let t_world_cam =
                iso_from_rows(&rec.t_world_cam).map_err(|m| field("T_world_cam", m))?;
            let t = t_world_cam.translation.vector;
            if t.norm() > 100.0 {
                return Err(field(
                    "T_world_cam",
                    format!(
                        "translation {:?} is {:.0} m from the origin; is it in millimetres?",
                        t.as_slice(),
                        t.norm()
                    ),
                ));
            }
            if !rec.timestamp.is_finite() {
                return Err(field(
                    "timestamp",
                    format!("{} is not finite", rec.timestamp),
                ));
            }
            if let Some(j) = rec.joints.iter().position(|q| !q.is_finite()) {
                return Err(field(
                    &format!("joints[{j}]"),
                    format!("{} is not finite", rec.joints[j]),
                ));
            }
            let png_path = dir.join(&rec.file);
            let (w, h, depth) =
                read_depth_png(&png_path, index.depth_scale).map_err(|e| match e {
                    Error::Io { path, source } => {
                        field("file", format!("{}: {source}", path.display()))
                    }
                    other => other,
                })?;
            if (w, h) != (k.width, k.height) {
                return Err(Error::parse(
                    &png_path,
                    format!(
                        "image is {w}×{h} but {CAMERA_JSON} (frames[{i}]) says {}×{}",
                        k.width, k.height
                    ),
                ));
            }
            check_depth_unit(&png_path, &depth, index.depth_scale)?;
            frames.push(DepthFrame {
                intrinsics: k,
                depth,
                t_world_cam,
                timestamp: rec.timestamp,
                joints: rec.joints.clone(),
            });
        }
        Ok(Captures {
            dir: dir.to_path_buf(),
            intrinsics: k,
            depth_scale: index.depth_scale,
            frames,
        })
    }
}

/// Parses and checks `camera.json` apart from the frame files.
fn parse_camera_json(path: &Path, text: &str) -> Result<CameraFile> {
    let index: CameraFile = serde_json::from_str(text).map_err(|e| {
        let hint = if ["NaN", "Infinity"].iter().any(|s| text.contains(s)) {
            " (the file contains NaN or Infinity, which JSON cannot hold; a NaN pose or value was written)"
        } else {
            ""
        };
        Error::parse(path, format!("{}{hint}", crate::json::message(text.as_bytes(), &e)))
    })?;
    let k = index.intrinsics();
    k.validate()
        .map_err(|m| Error::parse(path, format!("intrinsics: {m}")))?;
    for (name, c, n) in [("cx", k.cx, k.width), ("cy", k.cy, k.height)] {
        if !(-0.5..=n as f32 - 0.5).contains(&c) {
            return Err(Error::parse(
                path,
                format!("{name} = {c} lies outside the image (0 to {n} pixels)"),
            ));
        }
    }
    if !(index.depth_scale.is_finite() && index.depth_scale > 0.0) {
        return Err(Error::parse(
            path,
            format!(
                "depth_scale = {} must be a positive number (1000 = millimetres)",
                index.depth_scale
            ),
        ));
    }
    Ok(index)
}

/// Rejects depth whose median return is implausible for a tabletop camera, with a hint at
/// the depth_scale that would fix it.
fn check_depth_unit(path: &Path, depth: &[f32], depth_scale: f32) -> Result<()> {
    let mut valid: Vec<f32> = depth.iter().copied().filter(|&z| z > 0.0).collect();
    if valid.is_empty() {
        return Ok(());
    }
    let mid = valid.len() / 2;
    let median = *valid.select_nth_unstable_by(mid, f32::total_cmp).1;
    if (MEDIAN_MIN_M..=MEDIAN_MAX_M).contains(&median) {
        return Ok(());
    }
    let suggest = depth_scale * 10f32.powf((median / 0.5).log10().round());
    Err(Error::parse(
        path,
        format!(
            "median depth {median:.4} m (with depth_scale {depth_scale}) is implausible; the depth unit looks wrong \
             (depth_scale {suggest} would give {:.3} m; this crate writes millimetres, depth_scale 1000)",
            median * depth_scale / suggest
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Iso3, Vec3};

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ssgrasp-capture-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn frames() -> Vec<DepthFrame> {
        let k = Intrinsics {
            width: 64,
            height: 48,
            fx: 54.0,
            fy: 54.0,
            cx: 31.5,
            cy: 23.5,
        };
        (0..3)
            .map(|f| DepthFrame {
                intrinsics: k,
                depth: (0..k.pixels())
                    .map(|i| {
                        if i % 5 == 0 {
                            0.0
                        } else {
                            0.3 + 0.0001 * (i + 37 * f) as f32
                        }
                    })
                    .collect(),
                t_world_cam: Iso3::new(
                    Vec3::new(0.1 * f as f32, 0.2, 0.5),
                    Vec3::new(2.9, 0.1, f as f32 * 0.3),
                ),
                timestamp: f as f64 * 0.25,
                joints: vec![0.1, -0.5, f as f32],
            })
            .collect()
    }

    #[test]
    fn png_round_trip() {
        let d = tmp("png");
        let depth = vec![0.0, 0.0004, 0.0006, 0.5, 1.23449, 65.535];
        let p = d.join("x.png");
        let k = Intrinsics {
            width: 3,
            height: 2,
            fx: 3.0,
            fy: 3.0,
            cx: 1.0,
            cy: 0.5,
        };
        let frame = |depth: Vec<f32>| DepthFrame {
            intrinsics: k,
            depth,
            t_world_cam: Iso3::identity(),
            timestamp: 0.0,
            joints: vec![],
        };
        write_depth_png(&p, &frame(depth.clone())).unwrap();
        let (w, h, back) = read_depth_png(&p, 1000.0).unwrap();
        assert_eq!((w, h), (3, 2));
        assert_eq!(back[0], 0.0);
        assert_eq!(back[1], 0.0, "below half a millimetre rounds to no return");
        for (a, b) in depth.iter().zip(&back) {
            assert!((a - b).abs() <= 0.0005 + 1e-6, "{a} vs {b}");
        }
        let err = write_depth_png(&p, &frame(vec![0.0, 0.0, 0.0, 0.0, 0.0, 65.6]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("65.535") && err.contains("(2, 1)"), "{err}");
        assert!(encode_depth_png(3, 2, &[f32::NAN; 6]).is_err());
        assert!(encode_depth_png(3, 2, &[-1.0; 6]).is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn capture_round_trip() {
        let d = tmp("round");
        let fs = frames();
        write_captures(&d, &fs).unwrap();
        let c = Captures::load(&d).unwrap();
        assert_eq!(c.intrinsics, fs[0].intrinsics);
        assert_eq!(c.depth_scale, 1000.0);
        assert_eq!(c.frames.len(), 3);
        for (a, b) in fs.iter().zip(&c.frames) {
            assert_eq!(a.timestamp, b.timestamp);
            assert_eq!(a.joints, b.joints);
            assert!(
                (a.t_world_cam.translation.vector - b.t_world_cam.translation.vector).norm() < 1e-6
            );
            assert!(a.t_world_cam.rotation.angle_to(&b.t_world_cam.rotation) < 1e-5);
            assert!(a
                .depth
                .iter()
                .zip(&b.depth)
                .all(|(x, y)| (x - y).abs() <= 0.0005 + 1e-6));
            assert!(a
                .depth
                .iter()
                .zip(&b.depth)
                .all(|(x, y)| (*x == 0.0) == (*y == 0.0)));
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// Writes a good capture, lets `edit` spoil it, and returns the load error.
    fn spoiled(name: &str, edit: impl FnOnce(&Path, &mut serde_json::Value)) -> String {
        let d = tmp(name);
        write_captures(&d, &frames()).unwrap();
        let jp = d.join(CAMERA_JSON);
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&jp).unwrap()).unwrap();
        edit(&d, &mut v);
        std::fs::write(&jp, serde_json::to_string(&v).unwrap()).unwrap();
        let err = Captures::load(&d).unwrap_err().to_string();
        std::fs::remove_dir_all(&d).unwrap();
        err
    }

    #[test]
    fn bad_inputs_name_file_and_field() {
        let e = spoiled("missing", |d, _| {
            std::fs::remove_file(d.join("depth_000001.png")).unwrap()
        });
        assert!(
            e.contains("camera.json")
                && e.contains("frames[1].file")
                && e.contains("depth_000001.png"),
            "{e}"
        );

        let e = spoiled("pose", |_, v| {
            v["frames"][2]["T_world_cam"][0][0] = 2.0.into()
        });
        assert!(
            e.contains("frames[2].T_world_cam") && e.contains("orthonormal"),
            "{e}"
        );

        let e = spoiled("mm", |_, v| {
            v["frames"][0]["T_world_cam"][2][3] = 500.0.into()
        });
        assert!(
            e.contains("frames[0].T_world_cam") && e.contains("millimetres"),
            "{e}"
        );

        let e = spoiled("fx", |_, v| v["fx"] = 0.0.into());
        assert!(e.contains("camera.json") && e.contains("fx"), "{e}");

        let e = spoiled("cx", |_, v| v["cx"] = 640.0.into());
        assert!(e.contains("cx") && e.contains("outside"), "{e}");

        let e = spoiled("scale0", |_, v| v["depth_scale"] = 0.0.into());
        assert!(e.contains("depth_scale"), "{e}");

        let e = spoiled("unit", |_, v| v["depth_scale"] = 1.0.into());
        assert!(
            e.contains("depth_000000.png") && e.contains("depth_scale 1000 would give"),
            "{e}"
        );

        let e = spoiled("size", |_, v| {
            v["width"] = 32.into();
            v["cx"] = 15.5.into();
        });
        assert!(
            e.contains("depth_000000.png") && e.contains("64×48") && e.contains("32×48"),
            "{e}"
        );

        let e = spoiled("unknown", |_, v| {
            v["distortion"] = serde_json::json!([0.1, 0.0])
        });
        assert!(e.contains("camera.json") && e.contains("distortion"), "{e}");

        let e = spoiled("missing_field", |_, v| {
            v["frames"][0]
                .as_object_mut()
                .unwrap()
                .remove("T_world_cam");
        });
        assert!(e.contains("T_world_cam"), "{e}");

        let e = spoiled("eight_bit", |d, _| {
            let mut out = Vec::new();
            let mut enc = png::Encoder::new(&mut out, 64, 48);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[0u8; 64 * 48]).unwrap();
            w.finish().unwrap();
            std::fs::write(d.join("depth_000002.png"), out).unwrap();
        });
        assert!(
            e.contains("depth_000002.png") && e.contains("16-bit"),
            "{e}"
        );
    }

    #[test]
    fn nan_in_json_is_explained() {
        let d = tmp("nan");
        write_captures(&d, &frames()).unwrap();
        let jp = d.join(CAMERA_JSON);
        let text = std::fs::read_to_string(&jp)
            .unwrap()
            .replacen("0.25", "NaN", 1);
        std::fs::write(&jp, text).unwrap();
        let e = Captures::load(&d).unwrap_err().to_string();
        assert!(
            e.contains("camera.json") && e.contains("NaN") && e.contains("line"),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
