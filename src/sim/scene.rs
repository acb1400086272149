//! Scene files, the object library and arrangement from a seed.
