//! Dataset shards (.npz + manifest.json): writer, reader, splits.
