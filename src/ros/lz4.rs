//! An LZ4 frame decoder (the format of MCAP's `lz4` chunks): frames of linked or independent
//! blocks, compressed or stored. Checksums inside the frame are skipped; the MCAP chunk's CRC of
//! the decompressed bytes checks the result.
//!
//! Hand-written rather than `lz4_flex`: that crate comes in only with the optional `rerun`
//! feature, and a `--no-default-features` build must read lz4 bags too.

/// Frame magic number.
const FRAME_MAGIC: u32 = 0x184D_2204;

/// Decompresses one or more concatenated LZ4 frames; `expected` is the decompressed size (the
/// output never grows past it).
pub fn decompress_frame(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    // `expected` comes from the file: reserve no more than the input can plausibly expand to
    // at an ordinary ratio; past that the output grows with what is actually decoded.
    let mut out = Vec::with_capacity(expected.min(input.len().saturating_mul(4)));
    let mut p = 0usize;
    let u32_at = |p: usize| -> Result<u32, String> {
        p.checked_add(4)
            .and_then(|end| input.get(p..end))
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
            .ok_or_else(|| format!("frame cut off at byte {p}"))
    };
    while p < input.len() {
        let magic = u32_at(p)?;
        p += 4;
        if magic & 0xFFFF_FFF0 == 0x184D_2A50 {
            // A skippable frame.
            p = p.saturating_add(4).saturating_add(u32_at(p)? as usize);
            if p > input.len() {
                return Err("skippable frame runs past the end".into());
            }
            continue;
        }
        if magic != FRAME_MAGIC {
            return Err(format!("bad frame magic {magic:08x} at byte {}", p - 4));
        }
        let flg = *input.get(p).ok_or("frame header cut off")?;
        if flg >> 6 != 1 {
            return Err(format!("unsupported frame version {}", flg >> 6));
        }
        let (block_checksum, content_size, content_checksum, dict) = (
            flg & 0x10 != 0,
            flg & 0x08 != 0,
            flg & 0x04 != 0,
            flg & 0x01 != 0,
        );
        if dict {
            return Err("frames with a dictionary are not supported".into());
        }
        p += 2 + if content_size { 8 } else { 0 } + 1;
        loop {
            let word = u32_at(p)?;
            p += 4;
            if word == 0 {
                break;
            }
            let n = (word & 0x7FFF_FFFF) as usize;
            let block = p
                .checked_add(n)
                .and_then(|end| input.get(p..end))
                .ok_or_else(|| format!("block of {n} bytes cut off at byte {p}"))?;
            if word & 0x8000_0000 != 0 {
                if out.len() + n > expected {
                    return Err(format!("output exceeds the expected {expected} bytes"));
                }
                out.extend_from_slice(block);
            } else {
                decode_block(block, &mut out, expected)?;
            }
            p += n + if block_checksum { 4 } else { 0 };
        }
        if content_checksum {
            p += 4;
        }
    }
    Ok(out)
}

/// Decodes one LZ4 block, appending to `out` (earlier output is the match window).
fn decode_block(b: &[u8], out: &mut Vec<u8>, expected: usize) -> Result<(), String> {
    let mut p = 0;
    let byte = |p: &mut usize| -> Result<u8, String> {
        let v = *b.get(*p).ok_or("block ends inside a sequence")?;
        *p += 1;
        Ok(v)
    };
    let length = |p: &mut usize, mut n: usize| -> Result<usize, String> {
        if n == 15 {
            loop {
                let v = byte(p)?;
                n += v as usize;
                if v != 255 {
                    break;
                }
            }
        }
        Ok(n)
    };
    while p < b.len() {
        let token = byte(&mut p)?;
        let lit = length(&mut p, (token >> 4) as usize)?;
        let lits = b.get(p..p + lit).ok_or("literals run past the block")?;
        if out.len() + lit > expected {
            return Err(format!("output exceeds the expected {expected} bytes"));
        }
        out.extend_from_slice(lits);
        p += lit;
        if p == b.len() {
            break;
        }
        let offset = byte(&mut p)? as usize | (byte(&mut p)? as usize) << 8;
        if offset == 0 || offset > out.len() {
            return Err(format!(
                "match offset {offset} outside the {} bytes decoded",
                out.len()
            ));
        }
        let len = length(&mut p, (token & 15) as usize)? + 4;
        if out.len() + len > expected {
            return Err(format!("output exceeds the expected {expected} bytes"));
        }
        let start = out.len() - offset;
        for k in 0..len {
            let v = out[start + k];
            out.push(v);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame by hand: one compressed block "abcabcabcabc" + literal tail, then a stored block.
    #[test]
    fn decodes_matches_overlaps_and_stored_blocks() {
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
        assert!(decompress_frame(&f, 10).is_err());
        assert!(decompress_frame(&f[..f.len() - 6], 15).is_err());
    }

    /// A frame of three compressed blocks (extended literal and match lengths, an overlapping
    /// match) and a stored one, with the content-size and block-checksum flags set; its bytes,
    /// its output and the offsets of its size fields.
    fn frame() -> (Vec<u8>, Vec<u8>, Vec<(usize, usize)>) {
        let mut out = Vec::new();
        let mut f = FRAME_MAGIC.to_le_bytes().to_vec();
        // FLG: version 1, block checksums, content size; BD; content size; HC.
        f.extend_from_slice(&[0x58, 0x40]);
        let size_at = f.len();
        f.extend_from_slice(&0u64.to_le_bytes());
        f.push(0);
        let mut fields = vec![(size_at, 8)];
        let mut block = |f: &mut Vec<u8>, word: u32, body: &[u8]| {
            fields.push((f.len(), 4));
            f.extend_from_slice(&word.to_le_bytes());
            f.extend_from_slice(body);
            f.extend_from_slice(&0u32.to_le_bytes());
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
        // A match reaching back into the first block: 1 literal, 8 at offset 70.
        let b3 = [0x14, b'#', 70, 0];
        block(&mut f, b3.len() as u32, &b3);
        out.push(b'#');
        let start = out.len() - 70;
        for k in 0..8 {
            out.push(out[start + k]);
        }
        block(&mut f, 0x8000_0003, b"end");
        out.extend_from_slice(b"end");
        f.extend_from_slice(&0u32.to_le_bytes());
        f[size_at..size_at + 8].copy_from_slice(&(out.len() as u64).to_le_bytes());
        (f, out, fields)
    }

    /// Seeded corruptions of a valid frame (truncations, bit flips, the block sizes, the
    /// content size and random aligned words set to 0, 2^31, 2^32−1, 2^64−1), each decoded
    /// with the true size and with huge declared sizes: every decode is Ok or Err, none panics
    /// or reserves what the input cannot expand to.
    #[test]
    fn mutated_frames_are_errors_not_panics() {
        use crate::rng::mutate::mutants;
        let (valid, want, fields) = frame();
        assert_eq!(decompress_frame(&valid, want.len()).unwrap(), want);
        let (mut tried, mut errors) = (0, 0);
        for m in mutants(&valid, &fields, 37, 10_000) {
            for expected in [want.len(), 1 << 31, u32::MAX as usize, usize::MAX] {
                tried += 1;
                match decompress_frame(&m, expected) {
                    Ok(out) => assert!(out.len() <= expected.min(255 * m.len())),
                    Err(_) => errors += 1,
                }
            }
        }
        eprintln!("lz4: {tried} malformed inputs, {errors} errors, 0 panics");
    }
}
