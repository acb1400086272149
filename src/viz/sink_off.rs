//! Stand-in backend when the crate is built without the `rerun` feature: no sink can exist.

use std::path::Path;

use super::Item;
use crate::{Error, Result};

/// Uninhabited: without rerun there is never a recording.
#[derive(Clone)]
pub(super) enum Sink {}

impl Sink {
    /// Always an error naming the missing cargo feature.
    pub(super) fn open(path: &Path) -> Result<Sink> {
        Err(Error::invalid(
            format!("rerun recording {}", path.display()),
            "this binary was built without the `rerun` cargo feature; rebuild with default features \
             (e.g. `cargo build --release`) to write .rrd files",
        ))
    }

    pub(super) fn path(&self) -> &Path {
        match *self {}
    }

    pub(super) fn set_time(&self, _timeline: &str, _seconds: f64) {
        match *self {}
    }

    pub(super) fn set_step(&self, _timeline: &str, _i: i64) {
        match *self {}
    }

    pub(super) fn finish(self) -> Result<()> {
        match self {}
    }

    pub(super) fn log(&self, _entity: &str, _item: Item<'_>, _is_static: bool) -> Result<()> {
        match *self {}
    }
}
