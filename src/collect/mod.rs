//! The self-supervised collection loop: capture, fuse, label, push, repeat.

pub mod capture;
pub mod cell;
pub mod config;
pub mod live;
pub mod log;
pub mod push;
pub mod records;
pub mod resume;
pub mod run;
pub mod sim_cell;
