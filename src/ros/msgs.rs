//! The ROS 2 messages the harness reads from bags and exchanges with a live robot, defined once:
//! serde types whose fields follow the `.msg` files of ROS 2 Humble and later in order (the CDR
//! layout ros2-client serialises), each with a hand CDR `decode` for bag reading.
//!
//! Nested messages whose fields are all fixed-size (`geometry_msgs/Transform`,
//! `std_msgs/MultiArrayLayout`) are flattened into their parent: plain CDR has no framing or
//! alignment of its own for a nested struct, so the bytes are the same.

use super::cdr::Cdr;
use serde::{Deserialize, Serialize};

/// Schema name of `sensor_msgs/msg/Image`.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// Schema name of `sensor_msgs/msg/CameraInfo`.
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// Schema name of `sensor_msgs/msg/JointState`.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
/// Schema name of `tf2_msgs/msg/TFMessage`.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";

/// `builtin_interfaces/msg/Time` (also the layout of `builtin_interfaces/msg/Duration`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

impl Time {
    /// From seconds (non-negative).
    pub fn from_secs(s: f64) -> Self {
        let sec = s.floor();
        Time {
            sec: sec as i32,
            nanosec: (((s - sec) * 1e9).round() as u32).min(999_999_999),
        }
    }

    /// In seconds.
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// In nanoseconds (sec · 10⁹ + nanosec).
    pub fn nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }

    fn read(c: &mut Cdr) -> Result<Self, String> {
        Ok(Time {
            sec: c.i32()?,
            nanosec: c.u32()?,
        })
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Stamp (acquisition time of the data).
    pub stamp: Time,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

impl Header {
    /// The stamp in nanoseconds (sec · 10⁹ + nanosec).
    pub fn stamp_ns(&self) -> i64 {
        self.stamp.nanos()
    }

    fn read(c: &mut Cdr) -> Result<Self, String> {
        Ok(Header {
            stamp: Time::read(c)?,
            frame_id: c.string()?,
        })
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Header (stamp = acquisition time, frame_id = optical frame).
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding, e.g. `16UC1` or `32FC1`.
    pub encoding: String,
    /// Whether multi-byte pixels are big endian (a `uint8`: 0 = little endian).
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// Pixel bytes.
    pub data: Vec<u8>,
}

impl Image {
    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<Self, String> {
        let mut c = Cdr::new(data)?;
        Ok(Image {
            header: Header::read(&mut c)?,
            height: c.u32()?,
            width: c.u32()?,
            encoding: c.string()?,
            is_bigendian: c.u8()?,
            step: c.u32()?,
            data: c.bytes()?.to_vec(),
        })
    }

    /// Depth in metres, row-major, 0 = no return: `16UC1` / `mono16` are millimetres (0 = no
    /// return), `32FC1` metres (NaN, ±∞ and values ≤ 0 = no return).
    pub fn depth_m(&self) -> Result<Vec<f32>, String> {
        let (w, h) = (self.width as usize, self.height as usize);
        let bpp = match self.encoding.as_str() {
            "16UC1" | "mono16" => 2,
            "32FC1" => 4,
            other => {
                return Err(format!(
                    "depth encoding `{other}` is not supported (16UC1 millimetres or 32FC1 metres)"
                ))
            }
        };
        if w == 0 || h == 0 {
            return Ok(vec![]);
        }
        let step = self.step as usize;
        // The sizes come from the message: the bytes they need, checked, before any allocation.
        let need = step
            .checked_mul(h - 1)
            .and_then(|n| n.checked_add(w.checked_mul(bpp)?));
        if step < w.saturating_mul(bpp) || need.is_none_or(|n| self.data.len() < n) {
            return Err(format!(
                "{}×{} {} image with step {} holds only {} bytes",
                w,
                h,
                self.encoding,
                step,
                self.data.len()
            ));
        }
        let mut out = Vec::with_capacity(w * h);
        for r in 0..h {
            let row = &self.data[r * step..r * step + w * bpp];
            for px in row.chunks_exact(bpp) {
                let z = if bpp == 2 {
                    let b = [px[0], px[1]];
                    let v = if self.is_bigendian != 0 {
                        u16::from_be_bytes(b)
                    } else {
                        u16::from_le_bytes(b)
                    };
                    v as f32 / 1000.0
                } else {
                    let b = [px[0], px[1], px[2], px[3]];
                    let v = if self.is_bigendian != 0 {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    if v.is_finite() && v > 0.0 {
                        v
                    } else {
                        0.0
                    }
                };
                out.push(z);
            }
        }
        Ok(out)
    }
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost column of the region.
    pub x_offset: u32,
    /// Topmost row of the region.
    pub y_offset: u32,
    /// Rows (0 = the full image).
    pub height: u32,
    /// Columns (0 = the full image).
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Header.
    pub header: Header,
    /// Rows of the calibrated image.
    pub height: u32,
    /// Columns of the calibrated image.
    pub width: u32,
    /// Distortion model name.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major 3×3.
    pub k: [f64; 9],
    /// Rectification rotation, row-major 3×3.
    pub r: [f64; 9],
    /// Projection matrix, row-major 3×4.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest (the bag import ignores it).
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<Self, String> {
        let mut c = Cdr::new(data)?;
        Ok(CameraInfo {
            header: Header::read(&mut c)?,
            height: c.u32()?,
            width: c.u32()?,
            distortion_model: c.string()?,
            d: c.f64s()?,
            k: c.f64_array()?,
            r: c.f64_array()?,
            p: c.f64_array()?,
            binning_x: c.u32()?,
            binning_y: c.u32()?,
            roi: RegionOfInterest {
                x_offset: c.u32()?,
                y_offset: c.u32()?,
                height: c.u32()?,
                width: c.u32()?,
                do_rectify: c.bool()?,
            },
        })
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointStateMsg {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities (may be empty).
    pub velocity: Vec<f64>,
    /// Efforts (may be empty).
    pub effort: Vec<f64>,
}

impl JointStateMsg {
    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<Self, String> {
        let mut c = Cdr::new(data)?;
        Ok(JointStateMsg {
            header: Header::read(&mut c)?,
            name: c.strings()?,
            position: c.f64s()?,
            velocity: c.f64s()?,
            effort: c.f64s()?,
        })
    }
}

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id` in `header.frame_id` coordinates
/// (`transform` flattened into `translation` and `rotation`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header (frame_id = parent frame).
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// `transform.translation` (x, y, z) in metres.
    pub translation: [f64; 3],
    /// `transform.rotation`, a quaternion (x, y, z, w).
    pub rotation: [f64; 4],
}

/// Decodes a `tf2_msgs/msg/TFMessage` into its transforms.
pub fn decode_tf(data: &[u8]) -> Result<Vec<TransformStamped>, String> {
    let mut c = Cdr::new(data)?;
    let n = c.seq_len(16)?;
    (0..n)
        .map(|_| {
            Ok(TransformStamped {
                header: Header::read(&mut c)?,
                child_frame_id: c.string()?,
                translation: c.f64_array()?,
                rotation: c.f64_array()?,
            })
        })
        .collect()
}

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryPoint {
    /// Positions (rad or m).
    pub positions: Vec<f64>,
    /// Velocities (may be empty).
    pub velocities: Vec<f64>,
    /// Accelerations (may be empty).
    pub accelerations: Vec<f64>,
    /// Efforts (may be empty).
    pub effort: Vec<f64>,
    /// Time from the trajectory's start (`builtin_interfaces/msg/Duration`).
    pub time_from_start: Time,
}

/// `trajectory_msgs/msg/JointTrajectory`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectoryMsg {
    /// Header (stamp 0 = start now).
    pub header: Header,
    /// Joint names.
    pub joint_names: Vec<String>,
    /// Points (none = stop and hold).
    pub points: Vec<TrajectoryPoint>,
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// Name of the dimension.
    pub label: String,
    /// Elements along the dimension.
    pub size: u32,
    /// Elements spanned by one step along the dimension and those below it.
    pub stride: u32,
}

/// `std_msgs/msg/Float64MultiArray` (`layout` flattened into `dim` and `data_offset`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// `layout.dim`.
    pub dim: Vec<MultiArrayDimension>,
    /// `layout.data_offset`.
    pub data_offset: u32,
    /// Data.
    pub data: Vec<f64>,
}

#[cfg(test)]
#[path = "msgs_tests.rs"]
mod tests;

#[cfg(test)]
mod robustness {
    use super::*;
    use crate::rng::mutate::mutants;

    /// A little-endian plain-CDR writer that keeps the offsets of its size fields.
    struct W {
        b: Vec<u8>,
        fields: Vec<(usize, usize)>,
    }

    impl W {
        fn new() -> W {
            W {
                b: vec![0, 1, 0, 0],
                fields: vec![],
            }
        }
        fn align(&mut self, n: usize) {
            while !(self.b.len() - 4).is_multiple_of(n) {
                self.b.push(0);
            }
        }
        fn u8(&mut self, v: u8) {
            self.b.push(v);
        }
        fn u32(&mut self, v: u32) {
            self.align(4);
            self.b.extend_from_slice(&v.to_le_bytes());
        }
        /// A u32 that is a length, count or image size.
        fn size(&mut self, v: u32) {
            self.align(4);
            self.fields.push((self.b.len(), 4));
            self.u32(v);
        }
        fn f64(&mut self, v: f64) {
            self.align(8);
            self.b.extend_from_slice(&v.to_le_bytes());
        }
        fn f64s(&mut self, v: &[f64]) {
            self.size(v.len() as u32);
            v.iter().for_each(|&x| self.f64(x));
        }
        fn string(&mut self, s: &str) {
            self.size(s.len() as u32 + 1);
            self.b.extend_from_slice(s.as_bytes());
            self.b.push(0);
        }
        fn header(&mut self, frame: &str) {
            self.u32(12);
            self.u32(345);
            self.string(frame);
        }
    }

    fn image(encoding: &str, bpp: u32) -> W {
        let mut w = W::new();
        w.header("camera_optical");
        w.size(3);
        w.size(4);
        w.string(encoding);
        w.u8(0);
        w.size(4 * bpp);
        w.size(12 * bpp);
        w.b.extend((0..12 * bpp).map(|i| (i * 37 % 251) as u8));
        w
    }

    fn camera_info() -> W {
        let mut w = W::new();
        w.header("camera_optical");
        w.size(3);
        w.size(4);
        w.string("plumb_bob");
        w.f64s(&[0.1, -0.2, 0.0, 0.0, 0.01]);
        for n in [9, 9, 12] {
            (0..n).for_each(|i| w.f64(i as f64));
        }
        w.u32(1);
        w.u32(1);
        (0..4).for_each(|_| w.u32(0));
        w.u8(0);
        w
    }

    fn joint_state() -> W {
        let mut w = W::new();
        w.header("");
        w.size(2);
        w.string("joint_1");
        w.string("joint_2");
        w.f64s(&[0.5, -1.0]);
        w.f64s(&[0.0, 0.0]);
        w.f64s(&[]);
        w
    }

    fn tf() -> W {
        let mut w = W::new();
        w.size(2);
        for child in ["link_1", "camera"] {
            w.header("base");
            w.string(child);
            [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]
                .iter()
                .for_each(|&x| w.f64(x));
        }
        w
    }

    /// Seeded corruptions of each message the bag import decodes (truncations, bit flips,
    /// every string length, sequence count and image size and random aligned words set to 0,
    /// 2^31, 2^32−1, 2^64−1): every decode, and the depth conversion of every image that
    /// decodes, is Ok or Err, none panics or allocates what the bytes do not hold.
    #[test]
    fn mutated_messages_are_errors_not_panics() {
        type Decode = fn(&[u8]) -> Result<(), String>;
        let cases: [(&str, W, Decode); 5] = [
            ("Image 16UC1", image("16UC1", 2), |b| {
                Image::decode(b)?.depth_m().map(drop)
            }),
            ("Image 32FC1", image("32FC1", 4), |b| {
                Image::decode(b)?.depth_m().map(drop)
            }),
            ("CameraInfo", camera_info(), |b| {
                CameraInfo::decode(b).map(drop)
            }),
            ("JointState", joint_state(), |b| {
                JointStateMsg::decode(b).map(drop)
            }),
            ("TFMessage", tf(), |b| decode_tf(b).map(drop)),
        ];
        for (k, (name, w, decode)) in cases.into_iter().enumerate() {
            decode(&w.b).unwrap_or_else(|e| panic!("{name}: {e}"));
            let (mut tried, mut errors) = (0, 0);
            for m in mutants(&w.b, &w.fields, 43 + k as u64, 10_000) {
                tried += 1;
                errors += decode(&m).is_err() as usize;
            }
            eprintln!("cdr {name}: {tried} malformed inputs, {errors} errors, 0 panics");
        }
    }

    #[test]
    fn huge_image_sizes_are_errors() {
        for (encoding, bpp) in [("16UC1", 2), ("32FC1", 4)] {
            let mut w = image(encoding, bpp);
            let at: Vec<usize> = w.fields.iter().map(|f| f.0).collect();
            // height, width, step: the fields after the two strings. The first overflows the
            // byte count a 32FC1 image needs.
            for (h, wd, step) in [
                (u32::MAX, u32::MAX, u32::MAX),
                (u32::MAX, 1, 0),
                (1 << 20, 1 << 20, 1 << 21),
            ] {
                for (i, v) in [(1, h), (2, wd), (4, step)] {
                    w.b[at[i]..at[i] + 4].copy_from_slice(&v.to_le_bytes());
                }
                let e = Image::decode(&w.b).unwrap().depth_m().unwrap_err();
                assert!(e.contains("holds only"), "{encoding}: {e}");
            }
        }
    }
}
