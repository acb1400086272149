//! zstd decoding (ruzstd, pure Rust) of MCAP chunks and rosbag2's compressed files and
//! messages, bounded by the size the caller expects.

use ruzstd::decoding::errors::{FrameDecoderError, ReadFrameHeaderError};
use ruzstd::decoding::{BlockDecodingStrategy, FrameDecoder, DEFAULT_MAX_WINDOW_SIZE};
use std::io::Read;

/// Decodes the zstd frames of `data` (skippable frames skipped), failing past `limit` bytes of
/// output. `limit` may come from the file, so nothing is reserved for it: the output grows with
/// what is decoded, and the decoder's window is held to it (above an 8 MiB floor for writers
/// that declare a window larger than their data).
pub fn decompress(data: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    let mut dec = FrameDecoder::new();
    dec.set_max_window_size(DEFAULT_MAX_WINDOW_SIZE.min((limit as u64).max(8 << 20)));
    let mut input = data;
    let mut out = Vec::new();
    let mut buf = vec![0u8; 1 << 16];
    while !input.is_empty() {
        match dec.init(&mut input) {
            Ok(()) => {}
            Err(FrameDecoderError::ReadFrameHeaderError(ReadFrameHeaderError::SkipFrame {
                length,
                ..
            })) => {
                input = input
                    .get(length as usize..)
                    .ok_or("a skippable frame runs past the end")?;
                continue;
            }
            Err(e) => return Err(e.to_string()),
        }
        loop {
            let before = input.len();
            dec.decode_blocks(&mut input, BlockDecodingStrategy::UptoBytes(1 << 20))
                .map_err(|e| e.to_string())?;
            let mut produced = false;
            loop {
                let n = dec.read(&mut buf).map_err(|e| e.to_string())?;
                if n == 0 {
                    break;
                }
                produced = true;
                if out.len() + n > limit {
                    return Err(format!("decodes to more than {limit} bytes"));
                }
                out.extend_from_slice(&buf[..n]);
            }
            if dec.is_finished() {
                break;
            }
            if input.len() == before && !produced {
                return Err("the data ends inside a zstd frame (truncated)".into());
            }
        }
    }
    Ok(out)
}
