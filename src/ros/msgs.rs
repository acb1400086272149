//! The ROS 2 messages a recorded grasp session holds, decoded from CDR: `sensor_msgs/msg/Image`,
//! `sensor_msgs/msg/CameraInfo`, `sensor_msgs/msg/JointState` and `tf2_msgs/msg/TFMessage`
//! (fields in the order of the `.msg` files of ROS 2 Humble and later).

use super::cdr::Cdr;

/// Schema name of `sensor_msgs/msg/Image`.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// Schema name of `sensor_msgs/msg/CameraInfo`.
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// Schema name of `sensor_msgs/msg/JointState`.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
/// Schema name of `tf2_msgs/msg/TFMessage`.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// `stamp` in nanoseconds (sec · 10⁹ + nanosec).
    pub stamp_ns: i64,
    /// `frame_id`.
    pub frame_id: String,
}

impl Header {
    fn read(c: &mut Cdr) -> Result<Self, String> {
        let sec = c.i32()? as i64;
        let nanosec = c.u32()? as i64;
        Ok(Header {
            stamp_ns: sec * 1_000_000_000 + nanosec,
            frame_id: c.string()?,
        })
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Header (stamp = acquisition time, frame_id = optical frame).
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding, e.g. `16UC1` or `32FC1`.
    pub encoding: String,
    /// Whether multi-byte pixels are big endian.
    pub is_bigendian: bool,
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
            is_bigendian: c.u8()? != 0,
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
                    let v = if self.is_bigendian {
                        u16::from_be_bytes(b)
                    } else {
                        u16::from_le_bytes(b)
                    };
                    v as f32 / 1000.0
                } else {
                    let b = [px[0], px[1], px[2], px[3]];
                    let v = if self.is_bigendian {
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

/// `sensor_msgs/msg/CameraInfo` (the region of interest is read and ignored).
#[derive(Clone, Debug, PartialEq)]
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
}

impl CameraInfo {
    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<Self, String> {
        let mut c = Cdr::new(data)?;
        let info = CameraInfo {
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
        };
        // roi: x_offset, y_offset, height, width, do_rectify.
        for _ in 0..4 {
            c.u32()?;
        }
        c.bool()?;
        Ok(info)
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, PartialEq)]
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

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id` in `header.frame_id` coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformStamped {
    /// Header (frame_id = parent frame).
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// Translation (x, y, z) in metres.
    pub translation: [f64; 3],
    /// Rotation quaternion (x, y, z, w).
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

#[cfg(test)]
mod tests {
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
