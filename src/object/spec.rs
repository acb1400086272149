//! Shapes as written in the object library: primitives and compounds of them.

use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A shape as written in the object library: a table tagged by `type`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// A sphere of `radius` centred on the origin.
    Ball {
        /// Radius in metres.
        radius: f32,
    },
    /// A box of full edge lengths `size` (x, y, z) centred on the origin.
    Cuboid {
        /// Full edge lengths in metres.
        size: [f32; 3],
    },
    /// A cylinder with its axis along z, centred on the origin.
    Cylinder {
        /// Radius in metres.
        radius: f32,
        /// Full height along z in metres.
        height: f32,
    },
    /// A capsule with its axis along z, centred on the origin.
    Capsule {
        /// Radius in metres.
        radius: f32,
        /// Full length tip to tip along z in metres (at least 2 × radius).
        length: f32,
    },
    /// An ellipsoid (semi-axes along x, y, z), as the convex hull of points sampled on it.
    Ellipsoid {
        /// Semi-axes in metres.
        radii: [f32; 3],
    },
    /// The convex hull of the given points (object frame, metres).
    ConvexHull {
        /// At least four non-coplanar points.
        points: Vec<[f32; 3]>,
    },
    /// The convex hull of several spheres, each `[x, y, z, radius]` (e.g. a pear).
    BallHull {
        /// Spheres as `[x, y, z, radius]` in metres.
        balls: Vec<[f32; 4]>,
    },
    /// A star-shaped prism along z (e.g. a carambola), a compound of one convex kite per point.
    StarPrism {
        /// Number of star points (3 to 12).
        points: u32,
        /// Radius of the star's tips in the middle cross-section.
        outer_radius: f32,
        /// Radius of the valleys between tips in the middle cross-section.
        inner_radius: f32,
        /// Full length along z.
        length: f32,
        /// Scale of the end cross-sections relative to the middle (parabolic profile); 1 = prism.
        #[serde(default = "one")]
        taper: f32,
    },
    /// A torus around the z axis (e.g. a coiled cable), a compound of convex tube segments.
    Torus {
        /// Distance from the axis to the tube's centre line.
        major_radius: f32,
        /// Radius of the tube.
        minor_radius: f32,
    },
    /// A mesh file (OBJ or STL): the true surface and what the camera sees. Collision: the
    /// convex groups of `collision` (or of `file`) when it has several `o` / `g` groups, its
    /// hull when it is convex, else a V-HACD decomposition (`[vhacd]`, cached).
    Mesh {
        /// The mesh file; a relative path is relative to the library file.
        file: PathBuf,
        /// A separate collision mesh (e.g. V-HACD output with one group per convex piece).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        collision: Option<PathBuf>,
        /// Uniform scale applied to the file's coordinates (default 1).
        #[serde(default = "one")]
        scale: f32,
    },
    /// A URDF object file (VGN style): its visual and collision meshes with their `scale`,
    /// its mass and `lateral_friction` (the library entry's own values take precedence).
    Urdf {
        /// The URDF file; a relative path is relative to the library file.
        file: PathBuf,
        /// Uniform scale on top of the URDF's own mesh scale (default 1).
        #[serde(default = "one")]
        scale: f32,
    },
    /// A union of other shapes, each placed in the object frame.
    Compound {
        /// The parts; they may overlap.
        parts: Vec<PartSpec>,
    },
}

fn one() -> f32 {
    1.0
}

/// One part of a [`ShapeSpec::Compound`]: a shape and its pose in the object frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// The part's shape in its own frame.
    pub shape: ShapeSpec,
    /// Position of the part's frame in the object frame (metres).
    #[serde(default)]
    pub position: [f32; 3],
    /// Orientation of the part's frame: roll, pitch, yaw about x, y, z in degrees.
    #[serde(default)]
    pub rpy_deg: [f32; 3],
}

/// A rotation from roll, pitch, yaw in degrees (R = Rz(yaw) · Ry(pitch) · Rx(roll)).
pub fn rotation_from_rpy_deg(rpy: [f32; 3]) -> UnitQuaternion<f32> {
    let r = rpy.map(f32::to_radians);
    UnitQuaternion::from_euler_angles(r[0], r[1], r[2])
}
