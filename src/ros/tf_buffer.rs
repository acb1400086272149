//! The TF buffer: the transforms of `/tf` and `/tf_static` messages, and a frame's pose in
//! another frame at a time, chained up the tree (dynamic edges matched in time, interpolated by
//! translation lerp and rotation slerp).

use super::bag::MatchMode;
use super::msgs::{decode_tf, TransformStamped};
use super::time_match::{match_time, sort_stamped, stamp, Matched, Stamped};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use std::collections::HashMap;

/// A rigid transform in double precision.
pub(super) type Iso64 = Isometry3<f64>;

/// Whether a TF topic holds static transforms.
pub(super) fn is_static_topic(topic: &str) -> bool {
    topic.ends_with("tf_static")
}

/// The transform of a `TransformStamped`, or why it is not rigid.
fn iso64(t: &TransformStamped) -> Result<Iso64, String> {
    let [x, y, z] = t.translation;
    let [qx, qy, qz, qw] = t.rotation;
    let q = Quaternion::new(qw, qx, qy, qz);
    let n = q.norm();
    if !(n.is_finite() && (n - 1.0).abs() < 1e-3 && [x, y, z].iter().all(|v| v.is_finite())) {
        return Err(format!(
            "transform {} → {} is not rigid (|q| = {n})",
            t.header.frame_id, t.child_frame_id
        ));
    }
    Ok(Iso64::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// The TF tree: per child frame, its parent and its static transform or time series.
#[derive(Default)]
pub(super) struct TfBuffer {
    statics: HashMap<String, (String, Iso64)>,
    dynamic: HashMap<String, (String, Vec<Stamped<Iso64>>)>,
}

impl TfBuffer {
    /// Adds the transforms of one `tf2_msgs/msg/TFMessage`; returns how many.
    pub(super) fn add_message(
        &mut self,
        data: &[u8],
        log_time: u64,
        is_static: bool,
    ) -> Result<usize, String> {
        let ts = decode_tf(data).map_err(|m| format!("bad TFMessage: {m}"))?;
        for t in &ts {
            self.add(t, stamp(t.header.stamp_ns(), log_time), is_static)?;
        }
        Ok(ts.len())
    }

    /// Adds one transform at time `t_ns`.
    fn add(&mut self, t: &TransformStamped, t_ns: i64, is_static: bool) -> Result<(), String> {
        let iso = iso64(t)?;
        let parent = t.header.frame_id.trim_start_matches('/').to_string();
        let child = t.child_frame_id.trim_start_matches('/').to_string();
        if is_static {
            self.statics.insert(child, (parent, iso));
        } else {
            let e = self
                .dynamic
                .entry(child)
                .or_insert_with(|| (parent, vec![]));
            e.1.push(Stamped { t_ns, msg: iso });
        }
        Ok(())
    }

    /// Sorts every time series by stamp; returns the child frames whose transforms were stored
    /// out of time order, with how many.
    pub(super) fn sort(&mut self) -> Vec<(String, usize)> {
        let mut out_of_order = vec![];
        for (child, (_, v)) in self.dynamic.iter_mut() {
            let back = sort_stamped(v);
            if back > 0 {
                out_of_order.push((child.clone(), back));
            }
        }
        out_of_order
    }

    /// `T_world_frame` at `t`, and whether any edge was interpolated.
    pub(super) fn lookup(
        &self,
        world: &str,
        frame: &str,
        t: i64,
        tol_ns: i64,
        mode: MatchMode,
    ) -> Result<(Iso64, bool), String> {
        let mut pose = Iso64::identity();
        let mut cur = frame.to_string();
        let mut interpolated = false;
        for _ in 0..64 {
            if cur == world {
                return Ok((pose, interpolated));
            }
            let (parent, edge) = if let Some((p, iso)) = self.statics.get(&cur) {
                (p.clone(), *iso)
            } else if let Some((p, v)) = self.dynamic.get(&cur) {
                let edge = match match_time(v, t, tol_ns, mode) {
                    Ok(Matched::Nearest(i)) => v[i].msg,
                    Ok(Matched::Between(a, b, w)) => {
                        interpolated = true;
                        v[a].msg.lerp_slerp(&v[b].msg, w)
                    }
                    Err(gap) => {
                        return Err(match gap {
                            Some(g) => format!(
                                "no transform {p} → {cur} within the tolerance (nearest {g:.1} ms away)"
                            ),
                            None => format!("no transform {p} → {cur}"),
                        })
                    }
                };
                (p.clone(), edge)
            } else {
                return Err(format!(
                    "the TF tree has no parent of frame `{cur}` on the way from `{frame}` to `{world}`"
                ));
            };
            pose = edge * pose;
            cur = parent;
        }
        Err(format!(
            "TF chain from `{frame}` to `{world}` is longer than 64 frames (a loop?)"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::msgs::Header;

    fn tf(parent: &str, child: &str, x: f64, qw: f64) -> TransformStamped {
        TransformStamped {
            header: Header {
                frame_id: parent.into(),
                ..Default::default()
            },
            child_frame_id: child.into(),
            translation: [x, 0.0, 0.0],
            rotation: [0.0, 0.0, 0.0, qw],
        }
    }

    #[test]
    fn lookup_chains_static_and_interpolated_edges() {
        let mut b = TfBuffer::default();
        b.add(&tf("world", "base", 1.0, 1.0), 0, true).unwrap();
        b.add(&tf("/base", "/cam", 0.0, 1.0), 100, false).unwrap();
        b.add(&tf("base", "cam", 2.0, 1.0), 0, false).unwrap();
        assert_eq!(b.sort(), vec![("cam".to_string(), 1)]);
        let i = MatchMode::Interpolate;
        let (pose, interpolated) = b.lookup("world", "cam", 50, 60, i).unwrap();
        assert!(interpolated);
        assert!((pose.translation.vector.x - 2.0).abs() < 1e-12);
        let (pose, interpolated) = b
            .lookup("world", "cam", 50, 60, MatchMode::Nearest)
            .unwrap();
        assert!(!interpolated);
        assert!((pose.translation.vector.x - 3.0).abs() < 1e-12);
        let e = b.lookup("world", "cam", 500, 60, i).unwrap_err();
        assert!(
            e.starts_with("no transform base → cam within the tolerance"),
            "{e}"
        );
        let e = b.lookup("world", "tool", 50, 60, i).unwrap_err();
        assert!(e.contains("no parent of frame `tool`"), "{e}");
        let e = b.add(&tf("base", "bad", 0.0, 2.0), 0, true).unwrap_err();
        assert!(e.contains("is not rigid"), "{e}");
    }
}
