//! Tests of the message types: stamps, depth conversion, and (with the `ros2` feature) that the
//! hand decoders read exactly what ros2-client's serde CDR writes for the same structs.

use super::*;

#[test]
fn stamps_in_seconds_and_nanoseconds() {
    let t = Time::from_secs(12.25);
    assert_eq!(
        t,
        Time {
            sec: 12,
            nanosec: 250_000_000
        }
    );
    assert_eq!(t.secs(), 12.25);
    let h = Header {
        stamp: Time { sec: 3, nanosec: 7 },
        frame_id: "cam".into(),
    };
    assert_eq!(h.stamp_ns(), 3_000_000_007);
    assert_eq!(Time::from_secs(0.999_999_999_9).nanosec, 999_999_999);
}

#[test]
fn depth_in_metres_from_both_encodings_and_byte_orders() {
    let mm = Image {
        height: 1,
        width: 2,
        encoding: "16UC1".into(),
        is_bigendian: 1,
        step: 4,
        data: [1500u16.to_be_bytes(), 0u16.to_be_bytes()].concat(),
        ..Default::default()
    };
    assert_eq!(mm.depth_m().unwrap(), vec![1.5, 0.0]);
    let m = Image {
        height: 1,
        width: 3,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: 12,
        data: [0.75f32, f32::NAN, -1.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect(),
        ..Default::default()
    };
    assert_eq!(m.depth_m().unwrap(), vec![0.75, 0.0, 0.0]);
    let short = Image {
        data: vec![0; 11],
        ..m.clone()
    };
    assert!(short.depth_m().is_err());
    let rgb = Image {
        encoding: "rgb8".into(),
        ..m
    };
    assert!(rgb.depth_m().unwrap_err().contains("not supported"));
}

/// ros2-client's CDR (RustDDS, serde over these structs) in both byte orders, with the 4-byte
/// encapsulation header a bag stores in front of it. Serialisation only: no DDS participant.
#[cfg(feature = "ros2")]
mod serde_cdr {
    use super::*;
    use ros2_client::dds::rustdds::serialization::{
        deserialize_from_cdr_with_rep_id, to_writer_with_rep_id,
    };
    use ros2_client::dds::rustdds::RepresentationIdentifier as Rep;

    fn encodings() -> [(Rep, [u8; 4]); 2] {
        [(Rep::CDR_LE, [0, 1, 0, 0]), (Rep::CDR_BE, [0, 0, 0, 0])]
    }

    fn encode<T: Serialize>(m: &T, rep: Rep, head: [u8; 4]) -> Vec<u8> {
        let mut out = head.to_vec();
        to_writer_with_rep_id(&mut out, m, rep).unwrap();
        out
    }

    /// `m` serialised by serde reads back through serde and through `decode` unchanged.
    fn check<T>(m: &T, decode: impl Fn(&[u8]) -> Result<T, String>)
    where
        T: Serialize + for<'de> Deserialize<'de> + PartialEq + std::fmt::Debug,
    {
        for (rep, head) in encodings() {
            let bytes = encode(m, rep, head);
            let (back, n): (T, usize) = deserialize_from_cdr_with_rep_id(&bytes[4..], rep).unwrap();
            assert_eq!(&back, m, "serde round trip ({rep:?})");
            assert_eq!(n, bytes.len() - 4, "serde read every byte ({rep:?})");
            assert_eq!(&decode(&bytes).unwrap(), m, "hand decoder ({rep:?})");
        }
    }

    /// Odd-length strings everywhere, so every field after one needs padding.
    fn header(frame: &str) -> Header {
        Header {
            stamp: Time {
                sec: 1_700_000_123,
                nanosec: 456_789_012,
            },
            frame_id: frame.into(),
        }
    }

    #[test]
    fn hand_decoders_read_what_serde_writes() {
        check(
            &Image {
                header: header("camera_depth_optical_frame_"),
                height: 2,
                width: 3,
                encoding: "16UC1".into(),
                is_bigendian: 1,
                step: 6,
                data: (0..12).collect(),
            },
            Image::decode,
        );
        let mut k = [0.0; 9];
        (k[0], k[2], k[4], k[5], k[8]) = (540.5, 319.5, 541.0, 239.5, 1.0);
        check(
            &CameraInfo {
                header: header("cam"),
                height: 480,
                width: 640,
                distortion_model: "plumb_bob".into(),
                d: vec![0.1, -0.2, 0.0, 0.001, 0.05],
                k,
                r: std::array::from_fn(|i| i as f64 * 0.5),
                p: std::array::from_fn(|i| i as f64 - 6.0),
                binning_x: 1,
                binning_y: 2,
                roi: RegionOfInterest {
                    x_offset: 4,
                    y_offset: 5,
                    height: 6,
                    width: 7,
                    do_rectify: true,
                },
            },
            CameraInfo::decode,
        );
        check(
            &JointStateMsg {
                header: header("j"),
                name: vec!["joint_1".into(), "finger_left".into()],
                position: vec![0.25, -1.5],
                velocity: vec![],
                effort: vec![3.0],
            },
            JointStateMsg::decode,
        );
        // TFMessage is a sequence of TransformStamped.
        check(
            &vec![
                TransformStamped {
                    header: header("world"),
                    child_frame_id: "base_link".into(),
                    translation: [0.5, -0.25, 1.0],
                    rotation: [0.0, 0.0, 0.6, 0.8],
                },
                TransformStamped {
                    header: header("base"),
                    child_frame_id: "tool0".into(),
                    translation: [0.0, 0.0, 0.125],
                    rotation: [0.0, 0.0, 0.0, 1.0],
                },
            ],
            decode_tf,
        );
    }

    #[test]
    fn command_messages_round_trip_in_the_ros_layout() {
        let traj = JointTrajectoryMsg {
            header: header("x"),
            joint_names: vec!["a".into(), "bc".into()],
            points: vec![TrajectoryPoint {
                positions: vec![0.1, 0.2],
                velocities: vec![0.0, 0.0],
                time_from_start: Time::from_secs(1.5),
                ..Default::default()
            }],
        };
        let arr = Float64MultiArray {
            dim: vec![MultiArrayDimension {
                label: "fingers".into(),
                size: 2,
                stride: 2,
            }],
            data_offset: 0,
            data: vec![0.04, 0.04],
        };
        for (rep, head) in encodings() {
            let b = encode(&traj, rep, head);
            let back: JointTrajectoryMsg =
                deserialize_from_cdr_with_rep_id(&b[4..], rep).unwrap().0;
            assert_eq!(back, traj);
            let b = encode(&arr, rep, head);
            let back: Float64MultiArray = deserialize_from_cdr_with_rep_id(&b[4..], rep).unwrap().0;
            assert_eq!(back, arr);
        }
        // std_msgs/Float64MultiArray, little endian: layout.dim (1 × label, size, stride),
        // layout.data_offset, data (its f64s at offset 32 of the body, already aligned).
        let b = encode(&arr, Rep::CDR_LE, [0, 1, 0, 0]);
        let mut want = vec![0, 1, 0, 0];
        want.extend(1u32.to_le_bytes());
        want.extend(8u32.to_le_bytes());
        want.extend(b"fingers\0");
        want.extend(2u32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend(0u32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend(0.04f64.to_le_bytes());
        want.extend(0.04f64.to_le_bytes());
        assert_eq!(b, want);
    }
}
