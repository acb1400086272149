//! Rerun logging: the one place that talks to rerun.
//!
//! The rest of the crate logs through [`Recorder`]'s small functions, which take the crate's
//! own types (`Iso3`, plain `[f32; 3]` arrays, `[u8; 4]` RGBA colours) and never rerun types.
//! A [`Recorder::disabled`] recorder does nothing, so callers need no `Option`. Without the
//! `rerun` cargo feature every recorder is disabled and [`Recorder::to_file`] is an error.
//!
//! Scene layout (see [`paths`]): everything 3D lives under `world` (z up, logged once as static
//! view coordinates), e.g. `world/table`, `world/objects/03`, `world/robot/link4`,
//! `world/camera` (+ `world/camera/depth`), `world/cloud`, `world/grasps/candidates`; plots
//! and logs live under `plots/...` and `log/...`.
//!
//! Time is per thread (rerun's rule): [`Recorder::set_time`] and [`Recorder::set_step`] apply
//! to what the calling thread logs next.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use crate::camera::DepthFrame;
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::GripperGeometry;
use crate::{Error, Result};

#[cfg(feature = "rerun")]
mod sink;
#[cfg(not(feature = "rerun"))]
#[path = "sink_off.rs"]
mod sink;

pub mod paths;

use sink::Sink;

/// Name of the duration timeline set by [`Recorder::set_time`].
pub const SIM_TIME: &str = "sim_time";

/// Entity path of the depth image logged by [`Recorder::pinhole_depth`] under the camera path.
pub const DEPTH_CHILD: &str = "depth";

/// Handle to a rerun recording (an `.rrd` file) or a no-op; cheap to clone, clones share the file.
#[derive(Clone, Default)]
pub struct Recorder {
    sink: Option<Sink>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.sink {
            Some(s) => write!(f, "Recorder({})", s.path().display()),
            None => write!(f, "Recorder(disabled)"),
        }
    }
}

/// What a [`Sink`] logs: plain data, already validated and converted from the crate's types.
#[cfg_attr(not(feature = "rerun"), allow(dead_code))]
pub(crate) enum Item<'a> {
    /// `ViewCoordinates::RIGHT_HAND_Z_UP` (logged static on `world`).
    ViewZUp,
    /// A rigid transform of the entity relative to its parent entity.
    Transform {
        translation: [f32; 3],
        rotation_xyzw: [f32; 4],
    },
    /// A shaded triangle mesh.
    Mesh {
        vertices: &'a [[f32; 3]],
        normals: Vec<[f32; 3]>,
        triangles: &'a [[u32; 3]],
        colour: [u8; 4],
    },
    /// Solid, optionally rotated boxes.
    Boxes {
        centres: Cow<'a, [[f32; 3]]>,
        half_sizes: Cow<'a, [[f32; 3]]>,
        rotations_xyzw: Option<Vec<[f32; 4]>>,
        colours: Cow<'a, [[u8; 4]]>,
        labels: Vec<String>,
    },
    /// A point cloud; `radius` in metres.
    Points {
        points: &'a [[f32; 3]],
        colours: &'a [[u8; 4]],
        radius: f32,
    },
    /// Arrows from `origins` along `vectors`.
    Arrows {
        origins: &'a [[f32; 3]],
        vectors: &'a [[f32; 3]],
        colour: [u8; 4],
    },
    /// Polylines.
    LineStrips {
        strips: &'a [Vec<[f32; 3]>],
        colour: [u8; 4],
    },
    /// Pinhole camera (RDF) with its pose; the depth image goes to the child [`DEPTH_CHILD`].
    Camera {
        translation: [f32; 3],
        rotation_xyzw: [f32; 4],
        /// Column-major 3×3 `image_from_camera`.
        projection: [[f32; 3]; 3],
        resolution: [u32; 2],
        depth: &'a [f32],
    },
    /// A text log line (INFO).
    Text(&'a str),
    /// One scalar sample of a plot.
    Scalar(f64),
    /// Removes the entity and its children from now on.
    Clear,
}

impl Recorder {
    /// A recording written to the `.rrd` file at `path` (created or truncated).
    ///
    /// Logs `ViewCoordinates::RIGHT_HAND_Z_UP` on `world` (static). Without the `rerun` cargo
    /// feature this is an [`Error::Invalid`].
    pub fn to_file(path: impl AsRef<Path>) -> Result<Recorder> {
        let path = path.as_ref();
        let sink = Sink::open(path)?;
        sink.log(paths::WORLD, Item::ViewZUp, true)?;
        Ok(Recorder { sink: Some(sink) })
    }

    /// A recorder that does nothing (every call returns `Ok` at once).
    pub fn disabled() -> Recorder {
        Recorder { sink: None }
    }

    /// Whether anything is recorded.
    pub fn is_enabled(&self) -> bool {
        self.sink.is_some()
    }

    /// The `.rrd` file written, if enabled.
    pub fn path(&self) -> Option<&Path> {
        self.sink.as_ref().map(|s| s.path())
    }

    /// Flushes everything to disk and closes the file (writes the footer). Errors name the file.
    ///
    /// Clones of this recorder stop writing to the file too.
    pub fn finish(self) -> Result<()> {
        match self.sink {
            Some(s) => s.finish(),
            None => Ok(()),
        }
    }

    /// Sets the `sim_time` timeline (seconds) for what this thread logs next.
    pub fn set_time(&self, seconds: f64) {
        if let Some(s) = &self.sink {
            s.set_time(SIM_TIME, seconds);
        }
    }

    /// Sets the sequence timeline `name` (e.g. `frame`, `attempt`; not empty) for what this thread
    /// logs next.
    pub fn set_step(&self, name: &str, i: i64) {
        if let Some(s) = &self.sink {
            s.set_step(name, i);
        }
    }

    /// Pose of entity `path` in its parent entity's frame (`T_parent_path`).
    pub fn transform(&self, path: &str, pose: &Iso3) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        let (translation, rotation_xyzw) = iso_parts(pose);
        s.log(
            path,
            Item::Transform {
                translation,
                rotation_xyzw,
            },
            false,
        )
    }

    /// A triangle mesh in the entity's frame, shaded with area-weighted vertex normals.
    pub fn mesh(
        &self,
        path: &str,
        vertices: &[[f32; 3]],
        triangles: &[[u32; 3]],
        colour: [u8; 4],
    ) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        if let Some((t, tri)) = triangles
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&i| i as usize >= vertices.len()))
        {
            return Err(Error::invalid(
                format!("mesh {path}"),
                format!(
                    "triangle {t} = {tri:?} indexes past the {} vertices",
                    vertices.len()
                ),
            ));
        }
        let normals = vertex_normals(vertices, triangles);
        s.log(
            path,
            Item::Mesh {
                vertices,
                normals,
                triangles,
                colour,
            },
            false,
        )
    }

    /// Solid boxes: `centres` and `half_sizes` in metres, optional rotations (one per box),
    /// `colours` and `labels` each empty, one for all, or one per box.
    pub fn boxes(
        &self,
        path: &str,
        centres: &[[f32; 3]],
        half_sizes: &[[f32; 3]],
        rotations: Option<&[nalgebra::UnitQuaternion<f32>]>,
        colours: &[[u8; 4]],
        labels: &[&str],
    ) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        let n = centres.len();
        let what = || format!("boxes {path}");
        if half_sizes.len() != n {
            return Err(Error::invalid(
                what(),
                format!("{n} centres but {} half sizes", half_sizes.len()),
            ));
        }
        if let Some(r) = rotations {
            if r.len() != n {
                return Err(Error::invalid(
                    what(),
                    format!("{n} centres but {} rotations", r.len()),
                ));
            }
        }
        check_count(&what(), "colours", colours.len(), n)?;
        check_count(&what(), "labels", labels.len(), n)?;
        let item = Item::Boxes {
            centres: Cow::Borrowed(centres),
            half_sizes: Cow::Borrowed(half_sizes),
            rotations_xyzw: rotations.map(|r| r.iter().map(quat_xyzw).collect()),
            colours: Cow::Borrowed(colours),
            labels: labels.iter().map(|l| l.to_string()).collect(),
        };
        s.log(path, item, false)
    }

    /// A point cloud; `colours` empty, one for all, or one per point; `radius` in metres.
    pub fn points(
        &self,
        path: &str,
        points: &[[f32; 3]],
        colours: &[[u8; 4]],
        radius: f32,
    ) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        check_count(
            &format!("points {path}"),
            "colours",
            colours.len(),
            points.len(),
        )?;
        s.log(
            path,
            Item::Points {
                points,
                colours,
                radius,
            },
            false,
        )
    }

    /// Arrows starting at `origins` along `vectors` (metres), all in one colour.
    pub fn arrows(
        &self,
        path: &str,
        origins: &[[f32; 3]],
        vectors: &[[f32; 3]],
        colour: [u8; 4],
    ) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        if origins.len() != vectors.len() {
            return Err(Error::invalid(
                format!("arrows {path}"),
                format!("{} origins but {} vectors", origins.len(), vectors.len()),
            ));
        }
        s.log(
            path,
            Item::Arrows {
                origins,
                vectors,
                colour,
            },
            false,
        )
    }

    /// Polylines (e.g. a planned path or a trajectory), all in one colour.
    pub fn line_strips(&self, path: &str, strips: &[Vec<[f32; 3]>], colour: [u8; 4]) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        s.log(path, Item::LineStrips { strips, colour }, false)
    }

    /// A depth frame: the camera pose and frustum (pinhole, RDF) at `path` and the depth image
    /// (metres, 0 = no return) at `path/depth`.
    pub fn pinhole_depth(&self, path: &str, frame: &DepthFrame) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        let k = &frame.intrinsics;
        k.validate()
            .map_err(|m| Error::invalid(format!("depth frame {path}"), m))?;
        if frame.depth.len() != k.pixels() {
            return Err(Error::invalid(
                format!("depth frame {path}"),
                format!(
                    "{} depth values for a {}×{} image",
                    frame.depth.len(),
                    k.width,
                    k.height
                ),
            ));
        }
        let (translation, rotation_xyzw) = iso_parts(&frame.t_world_cam);
        let item = Item::Camera {
            translation,
            rotation_xyzw,
            projection: [[k.fx, 0.0, 0.0], [0.0, k.fy, 0.0], [k.cx, k.cy, 1.0]],
            resolution: [k.width, k.height],
            depth: &frame.depth,
        };
        s.log(path, item, false)
    }

    /// A line in a text log view (level INFO).
    pub fn text(&self, path: &str, message: &str) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        s.log(path, Item::Text(message), false)
    }

    /// One sample of a time-series plot at the current time.
    pub fn scalar(&self, path: &str, value: f64) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        s.log(path, Item::Scalar(value), false)
    }

    /// Removes entity `path` and everything below it from the current time on.
    pub fn clear(&self, path: &str) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        s.log(path, Item::Clear, false)
    }

    /// One gripper (two fingers and the palm as boxes) at grasp `pose` in world coordinates,
    /// opened to `width`.
    pub fn grasp(
        &self,
        path: &str,
        pose: &Iso3,
        width: f32,
        gripper: &GripperGeometry,
        colour: [u8; 4],
    ) -> Result<()> {
        self.grasps(
            path,
            std::slice::from_ref(pose),
            &[width],
            gripper,
            &[colour],
        )
    }

    /// Many grippers in one entity (e.g. candidates coloured by [`score_colour`]); `widths` and
    /// `colours` each one for all or one per grasp.
    pub fn grasps(
        &self,
        path: &str,
        poses: &[Iso3],
        widths: &[f32],
        gripper: &GripperGeometry,
        colours: &[[u8; 4]],
    ) -> Result<()> {
        let Some(s) = &self.sink else { return Ok(()) };
        let what = format!("grasps {path}");
        check_count(&what, "widths", widths.len(), poses.len())?;
        check_count(&what, "colours", colours.len(), poses.len())?;
        if widths.is_empty() && !poses.is_empty() {
            return Err(Error::invalid(what, "no width given"));
        }
        let n = poses.len() * 3;
        let (mut centres, mut half_sizes, mut rotations, mut box_colours) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for (i, pose) in poses.iter().enumerate() {
            let width = widths[i.min(widths.len() - 1)];
            for (c, h) in gripper_boxes(pose, width, gripper) {
                centres.push(c);
                half_sizes.push(h);
                rotations.push(quat_xyzw(&pose.rotation));
                if let Some(c) = colours.get(i.min(colours.len().saturating_sub(1))) {
                    box_colours.push(*c);
                }
            }
        }
        let item = Item::Boxes {
            centres: Cow::Owned(centres),
            half_sizes: Cow::Owned(half_sizes),
            rotations_xyzw: Some(rotations),
            colours: Cow::Owned(box_colours),
            labels: Vec::new(),
        };
        s.log(path, item, false)
    }
}

/// The three boxes of a gripper at `pose`: world centre and half extents (axes along the pose's
/// rotation), fingers first (−y finger, +y finger), then the palm.
pub fn gripper_boxes(
    pose: &Iso3,
    width: f32,
    gripper: &GripperGeometry,
) -> [([f32; 3], [f32; 3]); 3] {
    let [f0, f1] = gripper.fingers(width);
    [f0, f1, gripper.palm()].map(|b| (pt(&(pose * b.center())), vec(&b.half_extents())))
}

/// Area-weighted vertex normals of a triangle mesh (unit length; +z for unused vertices).
pub fn vertex_normals(vertices: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut acc = vec![Vec3::zeros(); vertices.len()];
    let v = |i: u32| Vec3::from(vertices[i as usize]);
    for t in triangles {
        let n = (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0])));
        for &i in t {
            acc[i as usize] += n;
        }
    }
    acc.iter()
        .map(|n| n.try_normalize(1e-20).map_or([0.0, 0.0, 1.0], |n| vec(&n)))
        .collect()
}

/// Points as plain arrays, for [`Recorder::points`] and friends.
pub fn pts(points: &[Pt3]) -> Vec<[f32; 3]> {
    points.iter().map(pt).collect()
}

/// A point as a plain array.
pub fn pt(p: &Pt3) -> [f32; 3] {
    [p.x, p.y, p.z]
}

/// A vector as a plain array.
pub fn vec(v: &Vec3) -> [f32; 3] {
    [v.x, v.y, v.z]
}

/// Red (score 0) through yellow to green (score 1), opaque; scores are clamped to 0..1.
pub fn score_colour(score: f32) -> [u8; 4] {
    let s = if score.is_nan() {
        0.0
    } else {
        score.clamp(0.0, 1.0)
    };
    let r = (2.0 * (1.0 - s)).min(1.0);
    let g = (2.0 * s).min(1.0);
    [
        (r * 255.0).round() as u8,
        (g * 220.0).round() as u8,
        40,
        255,
    ]
}

/// A distinct colour for object or class `i` (a 10-colour palette, repeating).
pub fn palette(i: usize) -> [u8; 4] {
    const P: [[u8; 4]; 10] = [
        [31, 119, 180, 255],
        [255, 127, 14, 255],
        [44, 160, 44, 255],
        [214, 39, 40, 255],
        [148, 103, 189, 255],
        [140, 86, 75, 255],
        [227, 119, 194, 255],
        [188, 189, 34, 255],
        [23, 190, 207, 255],
        [127, 127, 127, 255],
    ];
    P[i % P.len()]
}

fn iso_parts(t: &Iso3) -> ([f32; 3], [f32; 4]) {
    (vec(&t.translation.vector), quat_xyzw(&t.rotation))
}

fn quat_xyzw(q: &nalgebra::UnitQuaternion<f32>) -> [f32; 4] {
    let c = q.coords;
    [c.x, c.y, c.z, c.w]
}

/// Checks an optional per-instance batch: empty, one for all, or one per instance.
fn check_count(what: &str, field: &str, got: usize, n: usize) -> Result<()> {
    if got <= 1 || got == n {
        Ok(())
    } else {
        Err(Error::invalid(
            what,
            format!("{got} {field} for {n} instances (give 0, 1 or {n})"),
        ))
    }
}

/// The error for a rerun failure on the recording at `path`.
#[cfg_attr(not(feature = "rerun"), allow(dead_code))]
fn rerun_error(path: &Path, doing: &str, e: impl std::fmt::Display) -> Error {
    Error::io(
        PathBuf::from(path),
        std::io::Error::other(format!("rerun: {doing}: {e}")),
    )
}

#[cfg(test)]
mod tests;
