//! LZ4 frames, the format of MCAP's `lz4` chunks: decoded by `lz4_flex` (pure Rust, already in
//! the tree through `rerun`, 2.3–3.1× faster than the decoder this module held before; issue
//! 19), within the bounds a chunk needs: the output is exactly the chunk's declared size, and
//! neither the output nor its reservation ever grows past it, whatever the file says.
//! Concatenated and skippable frames are read as the format allows; block and content
//! checksums, where a frame carries them, are checked by `lz4_flex`. A frame cut off right after
//! a whole block (`lz4_flex` reads it as ended) is caught by the size check and the chunk CRC.

use lz4_flex::frame::{Error as FrameError, FrameDecoder};
use std::io::BufRead;

/// The output reserved up front, as a multiple of the input (an ordinary ratio; past that the
/// output grows, by doubling up to `expected`, with what is actually decoded).
const INITIAL_RATIO: usize = 8;

/// Decompresses one or more concatenated LZ4 frames (skippable frames are skipped); `expected`
/// is the decompressed size: the output is exactly that long or this is an error, and it never
/// grows past it (decoding stops at the first block that would take it further).
pub fn decompress_frame(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(expected.min(input.len().saturating_mul(INITIAL_RATIO)));
    let mut rest = input;
    while !rest.is_empty() {
        let at = input.len() - rest.len();
        let u32_at = |p: usize| {
            rest.get(p..p + 4)
                .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
                .ok_or_else(|| format!("frame cut off at byte {}", at + p))
        };
        if u32_at(0)? & 0xFFFF_FFF0 == 0x184D_2A50 {
            let n = u32_at(4)? as usize;
            rest = rest
                .get(8usize.saturating_add(n)..)
                .ok_or("skippable frame runs past the end")?;
            continue;
        }
        // One frame, block by block from the decoder's own buffer (at most 4 MiB, the format's
        // largest block) into `out`.
        let mut dec = FrameDecoder::new(rest);
        loop {
            let block = match dec.fill_buf() {
                Ok(b) => b,
                Err(e) => return Err(describe(&e, at, input.len() - dec.get_ref().len())),
            };
            let n = block.len();
            if n == 0 {
                break;
            }
            if n > expected - out.len() {
                return Err(format!("output exceeds the expected {expected} bytes"));
            }
            if n > out.capacity() - out.len() {
                let grown = out.capacity().saturating_mul(2).max(out.len() + n);
                out.reserve_exact(grown.min(expected) - out.len());
            }
            out.extend_from_slice(block);
            dec.consume(n);
        }
        let left = *dec.get_ref();
        if left.len() == rest.len() {
            return Err(format!("frame at byte {at} decodes nothing"));
        }
        rest = left;
    }
    if out.len() != expected {
        return Err(format!(
            "decodes to {} bytes, not the expected {expected} (the frame is cut off or corrupt)",
            out.len()
        ));
    }
    Ok(out)
}

/// An `lz4_flex` error in words, with where it happened: the frame's start and how far into the
/// input the decoder had read.
fn describe(e: &std::io::Error, frame_at: usize, read_to: usize) -> String {
    let what = match e.get_ref().and_then(|i| i.downcast_ref::<FrameError>()) {
        Some(FrameError::WrongMagicNumber) => "bad frame magic".to_string(),
        Some(FrameError::UnsupportedVersion(v)) => format!("unsupported frame version {v}"),
        Some(FrameError::UnsupportedBlocksize(b)) => format!("unsupported block size code {b}"),
        Some(FrameError::ReservedBitsSet) => "reserved bits set in the frame header".to_string(),
        Some(FrameError::InvalidBlockInfo) => "malformed block header".to_string(),
        Some(FrameError::BlockTooBig) => "a block larger than the frame's block size".to_string(),
        Some(FrameError::HeaderChecksumError) => "frame header checksum mismatch".to_string(),
        Some(FrameError::BlockChecksumError) => "block checksum mismatch".to_string(),
        Some(FrameError::ContentChecksumError) => "content checksum mismatch".to_string(),
        Some(FrameError::DictionaryNotSupported) => {
            "frames with a dictionary are not supported".to_string()
        }
        Some(FrameError::ContentLengthError { expected, actual }) => {
            format!("frame decodes to {actual} bytes, its header says {expected}")
        }
        Some(FrameError::DecompressionError(d)) => format!("corrupt block ({d})"),
        Some(other) => format!("{other}"),
        None if e.kind() == std::io::ErrorKind::UnexpectedEof => "frame cut off".to_string(),
        None => e.to_string(),
    };
    format!("{what} (frame at byte {frame_at}, read to byte {read_to})")
}

#[cfg(test)]
mod tests {
    use super::*;
    use lz4_flex::frame::{BlockMode, BlockSize, FrameEncoder, FrameInfo};
    use std::io::Write;

    /// Frame magic number.
    const FRAME_MAGIC: u32 = 0x184D_2204;

    /// XXH32 (seed 0) of fewer than 16 bytes: a frame descriptor's header checksum is its
    /// second byte.
    fn header_checksum(d: &[u8]) -> u8 {
        const P: [u32; 5] = [
            2_654_435_761,
            2_246_822_519,
            3_266_489_917,
            668_265_263,
            374_761_393,
        ];
        assert!(d.len() < 16);
        let mut h = P[4].wrapping_add(d.len() as u32);
        let mut words = d.chunks_exact(4);
        for w in &mut words {
            h = h.wrapping_add(u32::from_le_bytes(w.try_into().unwrap()).wrapping_mul(P[2]));
            h = h.rotate_left(17).wrapping_mul(P[3]);
        }
        for &b in words.remainder() {
            h = h.wrapping_add((b as u32).wrapping_mul(P[4]));
            h = h.rotate_left(11).wrapping_mul(P[0]);
        }
        h ^= h >> 15;
        h = h.wrapping_mul(P[1]);
        h ^= h >> 13;
        h = h.wrapping_mul(P[2]);
        h ^= h >> 16;
        (h >> 8) as u8
    }

    /// A frame by hand: one compressed block "abcabcabcabc" + literal tail, then a stored block.
    #[test]
    fn decodes_matches_overlaps_and_stored_blocks() {
        assert_eq!(header_checksum(&[0x60, 0x40]), 0x82);
        // token: 3 literals, match length 4 + 5 = 9 (offset 3), then a final 1-literal sequence.
        let block = [0x35, b'a', b'b', b'c', 3, 0, 0x10, b'!'];
        let mut f = FRAME_MAGIC.to_le_bytes().to_vec();
        f.extend_from_slice(&[0x60, 0x40, 0x82]);
        f.extend_from_slice(&(block.len() as u32).to_le_bytes());
        f.extend_from_slice(&block);
        f.extend_from_slice(&(0x8000_0002u32).to_le_bytes());
        f.extend_from_slice(b"xy");
        f.extend_from_slice(&0u32.to_le_bytes());
        let out = decompress_frame(&f, 15).unwrap();
        assert_eq!(out, b"abcabcabcabc!xy");
        let e = decompress_frame(&f, 10).unwrap_err();
        assert!(e.contains("exceeds the expected 10"), "{e}");
        let e = decompress_frame(&f, 16).unwrap_err();
        assert!(
            e.contains("decodes to 15 bytes, not the expected 16"),
            "{e}"
        );
        assert!(decompress_frame(&f[..f.len() - 6], 15).is_err());
        // Cut off at a block boundary (no end mark): short output, an error.
        assert!(decompress_frame(&f[..f.len() - 4], 15).is_ok());
        assert!(decompress_frame(&f[..f.len() - 10], 15).is_err());
        // A skippable frame and a second frame after the first.
        let mut two = f.clone();
        two.extend_from_slice(&0x184D_2A53u32.to_le_bytes());
        two.extend_from_slice(&3u32.to_le_bytes());
        two.extend_from_slice(b"???");
        two.extend_from_slice(&f);
        assert_eq!(
            decompress_frame(&two, 30).unwrap(),
            b"abcabcabcabc!xyabcabcabcabc!xy"
        );
        let e = decompress_frame(&two[..two.len() - 6], 30).unwrap_err();
        assert!(
            e.contains("frame cut off") || e.contains("not the expected"),
            "{e}"
        );
        let e = decompress_frame(b"\x04\x22\x4d\x17\x60\x40\x82", 1).unwrap_err();
        assert!(e.contains("bad frame magic"), "{e}");
    }

    /// A frame of three compressed blocks (extended literal and match lengths, an overlapping
    /// match) and a stored one, with the content-size flag set; its bytes, its output and the
    /// offsets of its size fields.
    fn frame() -> (Vec<u8>, Vec<u8>, Vec<(usize, usize)>) {
        let mut out = Vec::new();
        let mut f = FRAME_MAGIC.to_le_bytes().to_vec();
        // FLG: version 1, linked blocks, content size; BD; content size; HC.
        f.extend_from_slice(&[0x48, 0x40]);
        let size_at = f.len();
        f.extend_from_slice(&0u64.to_le_bytes());
        f.push(0);
        let mut fields = vec![(size_at, 8)];
        let mut block = |f: &mut Vec<u8>, word: u32, body: &[u8]| {
            fields.push((f.len(), 4));
            f.extend_from_slice(&word.to_le_bytes());
            f.extend_from_slice(body);
        };
        // 3 literals, match of 9 at offset 3, one literal.
        let b1 = [0x35, b'a', b'b', b'c', 3, 0, 0x10, b'!'];
        block(&mut f, b1.len() as u32, &b1);
        out.extend_from_slice(b"abcabcabcabc!");
        // 20 literals (15 + 5), match of 4 + 15 + 30 = 49 at offset 20, 2 literals.
        let mut b2 = vec![0xFF, 5];
        b2.extend((0..20u8).map(|i| b'A' + i));
        b2.extend_from_slice(&[20, 0, 30, 0x20, b'y', b'z']);
        block(&mut f, b2.len() as u32, &b2);
        let lits: Vec<u8> = (0..20u8).map(|i| b'A' + i).collect();
        out.extend_from_slice(&lits);
        for k in 0..49 {
            out.push(lits[k % 20]);
        }
        out.extend_from_slice(b"yz");
        // A match reaching back into the first block: 1 literal, 8 at offset 70, 1 literal (a
        // block ends with literals).
        let b3 = [0x14, b'#', 70, 0, 0x10, b'.'];
        block(&mut f, b3.len() as u32, &b3);
        out.push(b'#');
        let start = out.len() - 70;
        for k in 0..8 {
            out.push(out[start + k]);
        }
        out.push(b'.');
        block(&mut f, 0x8000_0003, b"end");
        out.extend_from_slice(b"end");
        f.extend_from_slice(&0u32.to_le_bytes());
        f[size_at..size_at + 8].copy_from_slice(&(out.len() as u64).to_le_bytes());
        f[size_at + 8] = header_checksum(&f[4..size_at + 8]);
        (f, out, fields)
    }

    /// A frame written by `lz4_flex` (64 KiB linked blocks, block and content checksums) of
    /// ~150 KB of compressible bytes; its bytes, its output and the offsets of its block words.
    fn encoded_frame() -> (Vec<u8>, Vec<u8>, Vec<(usize, usize)>) {
        let raw: Vec<u8> = (0..150_000u32)
            .map(|i| (i / 7 % 251) as u8 ^ (i.wrapping_mul(2_654_435_761) >> 29) as u8)
            .collect();
        let info = FrameInfo::new()
            .block_size(BlockSize::Max64KB)
            .block_mode(BlockMode::Linked)
            .block_checksums(true)
            .content_checksum(true);
        let mut enc = FrameEncoder::with_frame_info(info, Vec::new());
        enc.write_all(&raw).unwrap();
        let f = enc.finish().unwrap();
        // Magic, FLG, BD, HC; then blocks of word + body + checksum until the end mark.
        let (mut p, mut fields) = (7, Vec::new());
        loop {
            fields.push((p, 4));
            let word = u32::from_le_bytes(f[p..p + 4].try_into().unwrap());
            if word == 0 {
                break;
            }
            p += 4 + (word & 0x7FFF_FFFF) as usize + 4;
        }
        (f, raw, fields)
    }

    #[test]
    fn reads_what_lz4_flex_writes_and_checks_its_checksums() {
        let (f, raw, fields) = encoded_frame();
        assert!(fields.len() > 3);
        assert_eq!(decompress_frame(&f, raw.len()).unwrap(), raw);
        let mut bad = f.clone();
        bad[fields[1].0 + 10] ^= 1;
        let e = decompress_frame(&bad, raw.len()).unwrap_err();
        assert!(
            e.contains("checksum mismatch") || e.contains("corrupt block"),
            "{e}"
        );
        let mut bad = f.clone();
        let n = bad.len();
        bad[n - 1] ^= 1;
        let e = decompress_frame(&bad, raw.len()).unwrap_err();
        assert!(e.contains("content checksum mismatch"), "{e}");
        // The output never passes `expected`.
        let e = decompress_frame(&f, raw.len() - 1).unwrap_err();
        assert!(e.contains("exceeds the expected"), "{e}");
    }

    /// Seeded corruptions of valid frames (truncations, bit flips, the block sizes, the
    /// content size and random aligned words set to 0, 2^31, 2^32−1, 2^64−1), each decoded
    /// with the true size and with huge declared sizes: every decode is Ok or Err, none panics
    /// or reserves what the input cannot expand to.
    #[test]
    fn mutated_frames_are_errors_not_panics() {
        use crate::rng::mutate::mutants;
        for (name, (valid, want, fields), count) in [
            ("hand-made", frame(), 10_000),
            ("lz4_flex", encoded_frame(), 1_000),
        ] {
            assert_eq!(decompress_frame(&valid, want.len()).unwrap(), want);
            let (mut tried, mut errors) = (0, 0);
            for m in mutants(&valid, &fields, 37, count) {
                for expected in [want.len(), 1 << 31, u32::MAX as usize, usize::MAX] {
                    tried += 1;
                    match decompress_frame(&m, expected) {
                        Ok(out) => assert!(out.len() == expected && out.len() <= 255 * m.len()),
                        Err(_) => errors += 1,
                    }
                }
            }
            eprintln!("lz4 ({name}): {tried} malformed inputs, {errors} errors, 0 panics");
        }
    }
}
