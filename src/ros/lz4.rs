//! An LZ4 frame decoder (the format of MCAP's `lz4` chunks): frames of linked or independent
//! blocks, compressed or stored. Checksums inside the frame are skipped; the MCAP chunk's CRC of
//! the decompressed bytes checks the result.

/// Frame magic number.
const FRAME_MAGIC: u32 = 0x184D_2204;

/// Decompresses one or more concatenated LZ4 frames; `expected` is the decompressed size (the
/// output never grows past it).
pub fn decompress_frame(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(expected.min(1 << 30));
    let mut p = 0;
    let u32_at = |p: usize| -> Result<u32, String> {
        input
            .get(p..p + 4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
            .ok_or_else(|| format!("frame cut off at byte {p}"))
    };
    while p < input.len() {
        let magic = u32_at(p)?;
        p += 4;
        if magic & 0xFFFF_FFF0 == 0x184D_2A50 {
            // A skippable frame.
            p += 4 + u32_at(p)? as usize;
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
            let block = input
                .get(p..p + n)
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
}
