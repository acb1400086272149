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
    let mut at = 12usize;
    let mut take = |n: usize, what: &str| -> Result<&[u8]> {
        if bytes.len() < at + n {
            return Err(bad(format!("truncated in the {what}")));
        }
        at += n;
        Ok(&bytes[at - n..at])
    };
    let hlen = u64::from_le_bytes(take(8, "header length")?.try_into().unwrap()) as usize;
    let header: Header =
        serde_json::from_slice(take(hlen, "header")?).map_err(|e| bad(format!("header: {e}")))?;
    let count = u32::from_le_bytes(take(4, "blob count")?.try_into().unwrap()) as usize;
    let mut blobs = Vec::with_capacity(count);
    for i in 0..count {
        let len = u64::from_le_bytes(take(8, "blob length")?.try_into().unwrap()) as usize;
        blobs.push(take(len, &format!("blob {i}"))?.to_vec());
    }
    Ok((header, blobs))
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

/// Reads a model (or the network of a checkpoint): its spec, the network on `device` (in
/// validation mode) and the header's info.
pub fn load_model(path: &Path, device: &Device) -> Result<(ModelSpec, Net, serde_json::Value)> {
    let (header, mut blobs) = read_container(path)?;
    if blobs.is_empty() {
        return Err(Error::parse(path, "holds no weights"));
    }
    let net = net_from_bytes(path, &header.spec, blobs.swap_remove(0), device)?;
    Ok((header.spec, net.valid(), header.info))
}
