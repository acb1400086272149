//! The self-supervised collection loop: capture, fuse, label, push, repeat.

pub mod capture;
pub mod live;
pub mod push;
pub mod run;
