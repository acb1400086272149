//! Model and checkpoint files: a small self-describing container around burnpack weights.
//!
//! Layout (little endian): magic `SSGRASPM`, u32 format version, u64 header length, the header
//! as JSON (kind, [`ModelSpec`], free-form info), u32 blob count, then each blob as a u64
//! length and its bytes. A model file holds one blob (the network's burnpack record); a
//! checkpoint holds the network and the optimizer state. The header lets a loader name the
//! architecture and version it found instead of failing deep inside the weights.

use std::path::Path;

use burn::module::Module;
use burn::prelude::Device;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use super::model::{ModelSpec, Net};
use crate::{Error, Result};

/// First bytes of every ssgrasp model or checkpoint file.
pub const MAGIC: &[u8; 8] = b"SSGRASPM";
/// Container format version written by this build (and the only one it reads).
pub const FORMAT_VERSION: u32 = 1;

/// What a file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FileKind {
    /// A trained network (blob 0: weights).
    Model,
    /// A resumable training state (blob 0: weights, blob 1: optimizer).
    Checkpoint,
}

/// The JSON header of a model or checkpoint file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Model or checkpoint.
    pub kind: FileKind,
    /// The network the weights belong to.
    pub spec: ModelSpec,
    /// Free-form information (training summary, checkpoint state).
    pub info: serde_json::Value,
}

/// Writes a container atomically.
pub fn write_container(path: &Path, header: &Header, blobs: &[&[u8]]) -> Result<()> {
    let json = serde_json::to_vec(header).map_err(|e| Error::parse(path, e.to_string()))?;
    let total: usize = blobs.iter().map(|b| b.len() + 8).sum::<usize>() + json.len() + 32;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&(blobs.len() as u32).to_le_bytes());
    for b in blobs {
        out.extend_from_slice(&(b.len() as u64).to_le_bytes());
        out.extend_from_slice(b);
    }
    crate::error::write_atomic(path, &out)
}

/// Reads a container, checking the magic, version and lengths.
pub fn read_container(path: &Path) -> Result<(Header, Vec<Vec<u8>>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_container(&bytes, path)
}

/// Parses container bytes (read from `path`, which errors name).
pub(crate) fn parse_container(bytes: &[u8], path: &Path) -> Result<(Header, Vec<Vec<u8>>)> {
    let bad = |msg: String| Error::parse(path, msg);
    if bytes.len() < 20 || &bytes[..8] != MAGIC {
        let what = if bytes.starts_with(b"BURN") || bytes.starts_with(b"BPK") {
            " (it looks like a bare burn record; ssgrasp model files carry a header)"
        } else {
            ""
        };
        return Err(bad(format!(
            "not an ssgrasp model file: no SSGRASPM magic{what}"
        )));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if version != FORMAT_VERSION {
        return Err(bad(format!(
            "model file format version {version}; this build reads version {FORMAT_VERSION}"
        )));
    }
    let mut r = Fields { b: bytes, at: 12 };
    let hlen = r.u64("header length").map_err(bad)?;
    let text = r.take(hlen, "header").map_err(bad)?;
    let header: Header = serde_json::from_slice(text)
        .map_err(|e| bad(format!("header: {}", crate::json::message(text, &e))))?;
    let count = r.u32("blob count").map_err(bad)?;
    // Each blob needs at least its 8-byte length, so the count is bounded by the bytes left.
    if u64::from(count) > r.left() / 8 {
        return Err(bad(format!(
            "blob count {count} does not fit the {} bytes left",
            r.left()
        )));
    }
    let mut blobs = Vec::with_capacity(count as usize);
    for i in 0..count {
        let len = r.u64("blob length").map_err(bad)?;
        blobs.push(r.take(len, &format!("blob {i}")).map_err(bad)?.to_vec());
    }
    Ok((header, blobs))
}

/// A cursor over the container's fields; every length it is given is checked against the
/// bytes left before anything is sliced or allocated.
struct Fields<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn left(&self) -> u64 {
        (self.b.len() - self.at) as u64
    }

    fn take(&mut self, n: u64, what: &str) -> std::result::Result<&'a [u8], String> {
        if n > self.left() {
            return Err(format!(
                "truncated in the {what}: {n} bytes declared, {} left",
                self.left()
            ));
        }
        let s = &self.b[self.at..self.at + n as usize];
        self.at += n as usize;
        Ok(s)
    }

    fn u32(&mut self, what: &str) -> std::result::Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }

    fn u64(&mut self, what: &str) -> std::result::Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
}

/// The network's weights as burnpack bytes.
pub fn net_bytes(net: &Net) -> Result<Vec<u8>> {
    let bytes = net
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| Error::invalid("model weights", e.to_string()))?;
    Ok(bytes.to_vec())
}

/// A network for `spec` on `device` with the weights of `bytes` (a blob of `path`).
pub fn net_from_bytes(
    path: &Path,
    spec: &ModelSpec,
    bytes: Vec<u8>,
    device: &Device,
) -> Result<Net> {
    spec.check()
        .map_err(|e| Error::parse(path, format!("header: {e}")))?;
    // The network is built from the header before the weights are loaded into it: a header
    // describing more weights than the blob holds (as f32, what this build writes) would make
    // that build allocate what the file cannot justify.
    let weights = spec.min_weights();
    if weights.is_none_or(|w| w > bytes.len() as u64 / 4) {
        return Err(Error::parse(
            path,
            format!(
                "weights do not fit the {} network its header describes: it has {} weights, \
                 the {} bytes of weights hold {} as f32",
                spec.arch(),
                weights.map_or("over 2^64".to_string(), |w| format!("at least {w}")),
                bytes.len(),
                bytes.len() / 4
            ),
        ));
    }
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| Error::parse(path, format!("weights: {e}")))?;
    Net::new(spec, 0, device)
        .try_load_record(record)
        .map_err(|e| {
            Error::parse(
                path,
                format!(
                    "weights do not fit the {} network its header describes: {e}",
                    spec.arch()
                ),
            )
        })
}

/// Writes a trained network with its spec and `info` (e.g. training metrics).
pub fn save_model(path: &Path, spec: &ModelSpec, net: &Net, info: serde_json::Value) -> Result<()> {
    let w = net_bytes(net)?;
    let header = Header {
        kind: FileKind::Model,
        spec: spec.clone(),
        info,
    };
    write_container(path, &header, &[&w])
}

/// Reads a model (a checkpoint is refused): its spec, the network on `device` (in
/// validation mode) and the header's info.
pub fn load_model(path: &Path, device: &Device) -> Result<(ModelSpec, Net, serde_json::Value)> {
    let (header, mut blobs) = read_container(path)?;
    if header.kind != FileKind::Model {
        return Err(Error::parse(
            path,
            "is a training checkpoint (for `train --resume`), not a model; pass the model file \
             that training writes beside it",
        ));
    }
    if blobs.is_empty() {
        return Err(Error::parse(path, "holds no weights"));
    }
    let net = net_from_bytes(path, &header.spec, blobs.swap_remove(0), device)?;
    Ok((header.spec, net.valid(), header.info))
}
