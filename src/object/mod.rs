//! Objects: shapes, meshes (OBJ / STL / URDF files, V-HACD), the object library, scene files and arrangement from a seed.
//! Pure geometry and data, below both the labeller and the simulator.

pub mod arrange;
pub mod folder;
pub mod library;
pub mod mesh;
pub mod mesh_io;
pub mod mesh_object;
mod mesh_shape;
mod piece;
pub mod scene;
pub mod shape;
pub mod spec;
pub mod urdf_object;
pub mod vhacd;

#[cfg(test)]
mod scene_tests;
#[cfg(test)]
mod shape_tests;

pub use arrange::{arrange, PlacedObject};
pub use library::{Category, LibraryObject, ObjectLibrary, ObjectSpec, Split};
pub use mesh::TriMeshData;
pub use scene::{Arrangement, ObjectSelection, Orientation, SceneSpec, TableSpec};
pub use shape::{ObjectShape, SurfacePoint};
pub use spec::{rotation_from_rpy_deg, PartSpec, ShapeSpec};
