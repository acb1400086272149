//! ROS 2 formats: MCAP bags (lz4, zstd chunks), CDR, the messages the harness reads and writes,
//! and bag import into the captures format. Pure data, no middleware.

pub mod bag;
pub mod cdr;
pub mod lz4;
pub mod mcap;
pub mod msgs;
pub mod session;
pub mod tf_buffer;
pub mod time_match;
