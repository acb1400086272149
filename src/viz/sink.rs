//! The rerun backend: turns [`Item`]s into rerun archetypes on a file-backed recording stream.

use std::path::{Path, PathBuf};

use rerun::components::FillMode;
use rerun::{RecordingStream, TimeCell, TimelineName};

use super::{rerun_error, Item, DEPTH_CHILD};
use crate::Result;

/// A recording stream writing to one `.rrd` file.
#[derive(Clone)]
pub(super) struct Sink {
    rec: RecordingStream,
    path: PathBuf,
}

/// Distance of the drawn image plane from the camera centre, metres (the frustum's depth).
const IMAGE_PLANE_DISTANCE: f32 = 0.1;

impl Sink {
    /// Creates (truncates) the file, and its folder if missing, and starts the writer.
    pub(super) fn open(path: &Path) -> Result<Sink> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
        }
        let rec = rerun::RecordingStreamBuilder::new("ssgrasp")
            .save(path)
            .map_err(|e| rerun_error(path, "creating the recording", e))?;
        Ok(Sink {
            rec,
            path: path.to_path_buf(),
        })
    }

    /// The file written.
    pub(super) fn path(&self) -> &Path {
        &self.path
    }

    /// Sets a duration timeline in seconds.
    pub(super) fn set_time(&self, timeline: &str, seconds: f64) {
        let nanos = (seconds * 1e9).round();
        let nanos = if nanos.is_finite() { nanos as i64 } else { 0 };
        if let Ok(name) = TimelineName::try_new(timeline) {
            self.rec
                .set_time(name, TimeCell::from_duration_nanos(nanos));
        }
    }

    /// Sets a sequence timeline (ignored for an empty name, which rerun rejects).
    pub(super) fn set_step(&self, timeline: &str, i: i64) {
        if let Ok(name) = TimelineName::try_new(timeline) {
            self.rec.set_time_sequence(name, i);
        }
    }

    /// Flushes, closes the file (footer) and checks it is there.
    pub(super) fn finish(self) -> Result<()> {
        self.rec
            .flush_blocking()
            .map_err(|e| rerun_error(&self.path, "flushing", e))?;
        // Swapping the file sink out drops it, which joins its writer and writes the footer.
        self.rec.disconnect();
        let meta = std::fs::metadata(&self.path).map_err(|e| crate::Error::io(&self.path, e))?;
        if meta.len() == 0 {
            return Err(rerun_error(
                &self.path,
                "finishing",
                "the file is empty after the flush",
            ));
        }
        Ok(())
    }

    /// Logs one item at `entity`.
    pub(super) fn log(&self, entity: &str, item: Item<'_>, is_static: bool) -> Result<()> {
        use rerun::archetypes as a;
        let r = &self.rec;
        let res = match item {
            Item::ViewZUp => {
                r.log_with_static(entity, is_static, &a::ViewCoordinates::RIGHT_HAND_Z_UP())
            }
            Item::Transform {
                translation,
                rotation_xyzw,
            } => r.log_with_static(
                entity,
                is_static,
                &a::Transform3D::from_translation_rotation(translation, quat(rotation_xyzw)),
            ),
            Item::Mesh {
                vertices,
                normals,
                triangles,
                colour,
            } => r.log_with_static(
                entity,
                is_static,
                &a::Mesh3D::new(vertices.iter().copied())
                    .with_triangle_indices(triangles.iter().copied())
                    .with_vertex_normals(normals)
                    .with_albedo_factor(colour),
            ),
            Item::Boxes {
                centres,
                half_sizes,
                rotations_xyzw,
                colours,
                labels,
            } => {
                let mut b = a::Boxes3D::from_centers_and_half_sizes(
                    centres.iter().copied(),
                    half_sizes.iter().copied(),
                )
                .with_fill_mode(FillMode::Solid);
                if let Some(q) = rotations_xyzw {
                    b = b.with_quaternions(q.into_iter().map(quat));
                }
                if !colours.is_empty() {
                    b = b.with_colors(colours.iter().copied());
                }
                if !labels.is_empty() {
                    b = b.with_labels(labels);
                }
                r.log_with_static(entity, is_static, &b)
            }
            Item::Points {
                points,
                colours,
                radius,
            } => {
                let mut p = a::Points3D::new(points.iter().copied()).with_radii([radius]);
                if !colours.is_empty() {
                    p = p.with_colors(colours.iter().copied());
                }
                r.log_with_static(entity, is_static, &p)
            }
            Item::Arrows {
                origins,
                vectors,
                colour,
            } => r.log_with_static(
                entity,
                is_static,
                &a::Arrows3D::from_vectors(vectors.iter().copied())
                    .with_origins(origins.iter().copied())
                    .with_colors([colour]),
            ),
            Item::LineStrips { strips, colour } => r.log_with_static(
                entity,
                is_static,
                &a::LineStrips3D::new(strips.iter().map(|s| s.iter().copied()))
                    .with_colors([colour]),
            ),
            Item::Camera {
                translation,
                rotation_xyzw,
                projection,
                resolution,
                depth,
            } => r
                .log_with_static(
                    entity,
                    is_static,
                    &a::Transform3D::from_translation_rotation(translation, quat(rotation_xyzw)),
                )
                .and_then(|()| {
                    r.log_with_static(
                        entity,
                        is_static,
                        &a::Pinhole::new(projection)
                            .with_resolution([resolution[0] as f32, resolution[1] as f32])
                            .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
                            .with_image_plane_distance(IMAGE_PLANE_DISTANCE),
                    )
                })
                .and_then(|()| {
                    let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
                    let image = a::DepthImage::from_data_type_and_bytes(
                        bytes,
                        resolution,
                        rerun::ChannelDatatype::F32,
                    )
                    .with_meter(1.0);
                    r.log_with_static(format!("{entity}/{DEPTH_CHILD}"), is_static, &image)
                }),
            Item::Text(message) => r.log_with_static(
                entity,
                is_static,
                &a::TextLog::new(message).with_level(rerun::components::TextLogLevel::INFO),
            ),
            Item::Scalar(value) => r.log_with_static(entity, is_static, &a::Scalars::single(value)),
            Item::Clear => r.log_with_static(entity, is_static, &a::Clear::recursive()),
        };
        res.map_err(|e| rerun_error(&self.path, &format!("logging {entity}"), e))
    }
}

fn quat(xyzw: [f32; 4]) -> rerun::Quaternion {
    rerun::Quaternion::from_xyzw(xyzw)
}
