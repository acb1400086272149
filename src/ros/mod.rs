//! ROS 2 formats: bags in MCAP storage (lz4, zstd chunks) and in SQLite storage (.db3, zstd
//! file or message compression), CDR, the messages the harness reads and writes, and bag import
//! into the captures format. Pure data, no middleware.

pub mod bag;
pub mod cdr;
pub mod db3;
pub mod lz4;
pub mod mcap;
pub mod msgs;
pub mod rosbag2;
pub mod session;
pub mod tf_buffer;
pub mod time_match;
pub mod zstd;
