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
        let step = self.step as usize;
        if step < w * bpp || self.data.len() < step * h.saturating_sub(1) + w * bpp {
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
